"""The meshcat pages in a real headless chromium (Debian's, driven by Playwright): what is drawn, and where.

No skip: without chromium these tests fail with the reason.
"""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

import taskqp as tq
from taskqp.viz import MeshcatView, record_animation, subsample_indices
from taskqp.viz import browser as br

LWR_Q = np.array([0.4, -0.5, 0.3, 1.3, -0.2, -0.9, 0.5])   # rad, a non-trivial configuration


@pytest.fixture(scope="module")
def chromium():
    try:
        br.find_chromium()
    except tq.TaskqpError as exc:
        pytest.fail(str(exc), pytrace=False)
    with br.launch_chromium() as context:
        yield context


@pytest.fixture(scope="module")
def live(chromium):
    """A live view of the lwr near a ball, and a page showing it."""
    robot = tq.load_robot("lwr")
    scene = tq.Scene([tq.Sphere(0.08, [0.55, 0.25, 0.5], name="ball")])
    state = tq.State(robot, LWR_Q, scene)
    with MeshcatView(robot, scene) as view:
        view.update(state, target=[0.5, 0.0, 0.45])
        view.flush()
        page = br.open_page(chromium, view.url(), wait_for="/taskqp/robot/ee")
        yield view, state, page
        page.close()


def _pixels(png) -> np.ndarray:
    return np.asarray(Image.open(png).convert("RGB"), dtype=float)


def test_live_page_draws_the_robot(live, tmp_path):
    view, _, page = live
    with_robot = _pixels(br.screenshot_page(page, tmp_path / "robot.png"))
    view.vis["/taskqp"].set_property("visible", False)
    page.wait_for_function("() => !viewer.scene_tree.children['taskqp'].object.visible")
    empty = _pixels(br.screenshot_page(page, tmp_path / "empty.png"))
    view.vis["/taskqp"].set_property("visible", True)
    assert with_robot.shape == empty.shape == (720, 960, 3)
    changed = np.abs(with_robot - empty).max(axis=2) > 40
    assert changed.mean() > 0.02, f"only {changed.mean():.2%} of the pixels show the robot"
    saturation = with_robot.max(axis=2) - with_robot.min(axis=2)
    assert (saturation > 80).mean() > 0.01                  # coloured links on a grey background
    assert (empty.max(axis=2) - empty.min(axis=2) > 80).mean() < 0.001


def test_tool_object_sits_at_the_forward_kinematics(live):
    _, state, page = live
    expected = state.frame_position("ee")
    position = br.wait_for_position(page, "/taskqp/robot/ee", expected, tol=1e-3)
    assert np.linalg.norm(position - expected) < 1e-3
    pose = br.object_matrix(page, "/taskqp/robot/ee")
    np.testing.assert_allclose(pose[:3, :3], state.frame_pose("ee").rotation, atol=1e-5)
    for joint in range(1, state.robot.model.njoints):
        node = f"/taskqp/robot/links/{state.robot.model.names[joint]}"
        np.testing.assert_allclose(br.object_position(page, node), state.data.oMi[joint].translation, atol=1e-5)


def test_obstacle_moved_in_python_moves_in_the_page(live):
    view, state, page = live
    ball = state.scene["ball"]
    before = br.object_position(page, "/taskqp/obstacles/ball")
    np.testing.assert_allclose(before, ball.position, atol=1e-5)
    ball.position = ball.position + np.array([0.0, -0.2, 0.1])
    view.update(state.update(LWR_Q))
    after = br.wait_for_position(page, "/taskqp/obstacles/ball", ball.position, tol=1e-5)
    np.testing.assert_allclose(after - before, [0.0, -0.2, 0.1], atol=1e-5)


def test_added_and_removed_obstacles_appear_and_vanish(live):
    view, state, page = live
    state.scene.add(tq.Box([0.1, 0.2, 0.3], [0.3, -0.5, 0.15], name="crate"))
    view.update(state.update(LWR_Q))
    br.wait_for_object(page, "/taskqp/obstacles/crate", timeout=5)
    np.testing.assert_allclose(br.object_position(page, "/taskqp/obstacles/crate"), [0.3, -0.5, 0.15], atol=1e-5)
    state.scene.remove("crate")
    view.update(state.update(LWR_Q))
    page.wait_for_function("() => viewer.scene_tree.children['taskqp'].children['obstacles'].children['crate'] "
                           "=== undefined", timeout=5000)


@pytest.fixture(scope="module")
def animation(tmp_path_factory):
    """A 2 s, 100 Hz scripted lwr motion with a moving ball, saved as HTML."""
    robot = tq.load_robot("lwr")
    t = np.arange(201) * 0.01
    qs = robot.q_home + 0.6 * np.sin(0.75 * np.pi * t)[:, None] * np.array([1.0, 0.5, -0.5, 0.4, 0.8, 0.6, 1.0])
    scene = tq.Scene([tq.Sphere(0.08, [0.5, 0.3, 0.5], name="ball")])
    ball = np.array([0.5, 0.3, 0.5]) + np.outer(t, [0.0, -0.2, 0.0])
    path = record_animation(robot, t, qs, scene, {"ball": ball}, path=tmp_path_factory.mktemp("anim") / "run.html")
    return robot, t, qs, ball, path


def test_animation_shows_the_logged_tool_positions(chromium, animation):
    robot, t, qs, ball, path = animation
    page = br.open_page(chromium, path, wait_for="/taskqp/robot/ee")
    try:
        keep = subsample_indices(t)
        state = tq.State(robot, qs[0])
        for k in (0, int(keep[len(keep) // 2]), len(t) - 1):          # start, middle, end
            br.seek(page, t[k] - t[0])
            state.update(qs[k])
            tool = br.object_position(page, "/taskqp/robot/ee")
            assert np.linalg.norm(tool - state.frame_position("ee")) < 2e-3, (k, tool)
            wrist = br.object_position(page, "/taskqp/robot/links/lwr_joint_6")
            assert np.linalg.norm(wrist - state.data.oMi[6].translation) < 2e-3
            assert np.linalg.norm(br.object_position(page, "/taskqp/obstacles/ball") - ball[k]) < 2e-3
    finally:
        page.close()


def test_animation_renders_from_file_without_network(chromium, animation, tmp_path):
    *_, path = animation
    page = chromium.new_page()
    fetched: list[str] = []

    def block(route):
        url = route.request.url
        if url.startswith(("file:", "data:", "blob:")):
            route.continue_()
        else:
            fetched.append(url)
            route.abort()

    page.route("**/*", block)
    try:
        page.goto(path.as_uri())
        br.wait_ready(page)
        png = br.screenshot_page(page, tmp_path / "end.png", seek_time=2.0)
    finally:
        page.close()
    assert fetched == []
    pixels = _pixels(png)
    assert ((pixels.max(axis=2) - pixels.min(axis=2)) > 80).mean() > 0.01    # the coloured robot is drawn


def test_screenshot_helper_writes_a_png_of_the_requested_size(chromium, animation, tmp_path):
    *_, path = animation
    png = br.screenshot(path, tmp_path / "shots" / "mid.png", seek_time=1.0, size=(640, 480), context=chromium,
                        wait_for="/taskqp/robot/ee")
    assert Image.open(png).size == (640, 480)
