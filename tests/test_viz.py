"""Visualisation without a browser: message encoding, scene paths, animations on disk, the server's lifetime."""

from __future__ import annotations

import base64
import json
import os
import re
import select
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from urllib.parse import urlparse
from urllib.request import urlopen

import numpy as np
import psutil
import pytest
import umsgpack
from meshcat.commands import SetTransform
from meshcat.path import Path as MeshcatPath

import taskqp as tq
from taskqp.viz import MeshcatView, record_animation, start_server, subsample_indices
from taskqp.viz.meshcat_protocol import lower_object, pack_line, pack_transform
from taskqp.viz.meshcat_scene import capsule_mesh, distance_color, grid_segments, line_object

REPO = Path(__file__).resolve().parent.parent


# -- encoding and geometry -------------------------------------------------------------------------------------
def test_pack_transform_is_meshcats_set_transform():
    M = np.random.default_rng(0).normal(size=(4, 4))
    expected = SetTransform(M, MeshcatPath(("taskqp", "robot", "ee"))).lower()
    assert umsgpack.unpackb(pack_transform("/taskqp/robot/ee", M)) == expected


def test_pack_line_is_meshcats_line_object():
    rng = np.random.default_rng(1)
    points, colors = rng.random((7, 3)), rng.random((7, 3))
    fast = umsgpack.unpackb(pack_line("/taskqp/critical", points, colors, segments=True))
    slow = lower_object(line_object(points, colors=colors, segments=True), "/taskqp/critical")
    for name in ("position", "color"):
        a = fast["object"]["geometries"][0]["data"]["attributes"][name]
        b = slow["object"]["geometries"][0]["data"]["attributes"][name]
        assert a["array"].data == b["array"].data and a["itemSize"] == b["itemSize"] == 3
    assert fast["object"]["object"]["type"] == "LineSegments"
    assert fast["path"] == "/taskqp/critical"


def test_capsule_mesh_is_closed_and_on_the_capsule_surface():
    radius, length = 0.05, 0.3
    vertices, faces = capsule_mesh(radius, length)
    z = np.clip(vertices[:, 2], -length / 2, length / 2)                # closest axis point
    axis_points = np.stack([np.zeros_like(z), np.zeros_like(z), z], axis=1)
    np.testing.assert_allclose(np.linalg.norm(vertices - axis_points, axis=1), radius, atol=1e-12)
    edges = {tuple(sorted(e)) for f in faces for e in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))}
    assert len(vertices) - len(edges) + len(faces) == 2                 # a closed sphere-like surface
    normals = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    centers = vertices[faces].mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", normals, centers) > 0)          # counter-clockwise seen from outside


def test_distance_colours_red_below_d_m_green_beyond_d_i():
    rgb = distance_color(np.array([0.05, 0.2, 0.3, 0.4, 0.9]), d_m=0.2, d_i=0.4)
    assert rgb[0, 0] > 0.8 and rgb[0, 1] == 0 and np.array_equal(rgb[0], rgb[1])     # red at and below d_m
    assert rgb[3, 1] > 0.7 and rgb[3, 0] == 0 and np.array_equal(rgb[3], rgb[4])     # green at and beyond d_i
    assert rgb[2, 0] > 0.5 and rgb[2, 1] > 0.5                                       # yellow-ish between


def test_grid_is_made_of_one_cell_segments():
    segments = grid_segments(1.0, 0.25).reshape(-1, 2, 3)
    np.testing.assert_allclose(np.linalg.norm(segments[:, 1] - segments[:, 0], axis=1), 0.25)
    assert np.all(segments[..., 2] == 0) and np.abs(segments).max() == pytest.approx(1.0)


# -- the scene tree, recorded offline ----------------------------------------------------------------------------
def _recorded(view: MeshcatView) -> dict[tuple[str, str], dict]:
    """The view's recorded commands as {(type, path): command}."""
    out = {}
    for payload in view._window.commands():
        cmd = umsgpack.unpackb(payload)
        out[(cmd["type"], cmd.get("path", ""))] = cmd
    return out


def _matrix(cmd: dict) -> np.ndarray:
    return np.array(cmd["matrix"]).reshape(4, 4).T


def test_offline_view_draws_robot_tools_and_obstacles_at_predictable_paths():
    robot = tq.load_robot("lwr")
    scene = tq.Scene([tq.Sphere(0.1, [0.5, 0.1, 0.5], name="ball"),
                      tq.Box([0.2, 0.2, 0.2], [0.6, -0.4, 0.1], name="box"),
                      tq.Capsule(0.05, 0.3, [0.3, 0.4, 0.4], name="pole"),
                      tq.PointCloud(np.random.default_rng(0).normal([0.7, 0, 0.8], 0.03, (20, 3)), name="cloud")])
    view = MeshcatView(robot, scene, open_server=False)
    assert view.url() is None
    q = np.array([0.3, -0.4, 0.2, 1.2, 0.1, -0.8, 0.3])
    state = tq.State(robot, q, scene)
    view.update(state, target=[0.5, 0.0, 0.4])
    sent = _recorded(view)
    objects = {path for kind, path in sent if kind == "set_object"}
    assert {"/taskqp/robot/ee", "/taskqp/target/ee", "/taskqp/critical"} <= objects
    assert {f"/taskqp/obstacles/{n}" for n in scene.names} <= objects
    assert sum(p.startswith("/taskqp/robot/links/") for p in objects) == len(robot.links)
    np.testing.assert_allclose(_matrix(sent[("set_transform", "/taskqp/robot/ee")]), state.frame_pose("ee").homogeneous)
    for j in range(1, robot.model.njoints):
        node = f"/taskqp/robot/links/{robot.model.names[j]}"
        np.testing.assert_allclose(_matrix(sent[("set_transform", node)]), state.data.oMi[j].homogeneous)
    np.testing.assert_allclose(_matrix(sent[("set_transform", "/taskqp/obstacles/ball")])[:3, 3], [0.5, 0.1, 0.5])


def test_offline_view_follows_moved_added_and_removed_obstacles():
    robot = tq.load_robot("planar3")
    scene = tq.Scene([tq.Sphere(0.1, [0.8, 0.3, 0.0], name="ball")])
    view = MeshcatView(robot, scene, open_server=False)
    state = tq.State(robot, robot.q_home, scene)
    scene["ball"].position = [0.7, -0.2, 0.0]
    scene.add(tq.Box([0.1, 0.1, 0.1], [1.0, 0.5, 0.0], name="crate"))
    view.update(state.update(robot.q_home))
    sent = _recorded(view)
    np.testing.assert_allclose(_matrix(sent[("set_transform", "/taskqp/obstacles/ball")])[:3, 3], [0.7, -0.2, 0.0])
    assert ("set_object", "/taskqp/obstacles/crate") in sent
    scene.remove("ball")
    view.update(state.update(robot.q_home))
    sent = _recorded(view)
    assert ("delete", "/taskqp/obstacles/ball") in sent
    assert not any(path.startswith("/taskqp/obstacles/ball") and kind != "delete" for kind, path in sent)


def test_critical_segments_join_the_closest_points_with_distance_colours():
    robot = tq.load_robot("planar3")
    scene = tq.Scene([tq.Sphere(0.05, [0.3, 0.25, 0.0], name="ball")])
    view = MeshcatView(robot, scene, open_server=False, d_m=0.1, d_i=0.3)
    state = tq.State(robot, robot.q_home, scene)
    view.update(state)
    geometry = _recorded(view)[("set_object", "/taskqp/critical")]["object"]["geometries"][0]["data"]["attributes"]
    points = np.frombuffer(geometry["position"]["array"].data, np.float32).reshape(-1, 3)
    colors = np.frombuffer(geometry["color"]["array"].data, np.float32).reshape(-1, 3)
    critical = state.critical_set(view.influence)
    assert len(points) == 2 * len(critical) > 0
    np.testing.assert_allclose(points[0::2], critical.point_robot, atol=1e-6)
    np.testing.assert_allclose(points[1::2], critical.point_obstacle, atol=1e-6)
    np.testing.assert_allclose(colors[0::2], distance_color(critical.distance, 0.1, 0.3), atol=1e-6)


def test_view_rejects_bad_arguments():
    robot = tq.load_robot("planar3")
    with pytest.raises(tq.InvalidInputError, match="d_m < d_i"):
        MeshcatView(robot, open_server=False, d_m=0.5, d_i=0.4)
    view = MeshcatView(robot, open_server=False)
    with pytest.raises(tq.InvalidInputError, match="target"):
        view.update(tq.State(robot), target=[1.0, 2.0])
    with pytest.raises(tq.InvalidInputError, match="unknown tool"):
        view.update(tq.State(robot), target={"nope": [0.0, 0.0, 0.0]})


# -- animations ----------------------------------------------------------------------------------------------------
def test_subsample_keeps_first_and_last_at_most_fps():
    t = np.arange(201) * 0.01
    keep = subsample_indices(t, 30.0)
    assert keep[0] == 0 and keep[-1] == 200 and np.all(np.diff(keep) > 0)
    assert len(keep) <= 30 * 2 + 2
    assert np.all(np.diff(t[keep])[:-1] > 1 / 30 - 0.011)
    slow = np.arange(11) * 0.1                       # 10 Hz log: every sample kept
    np.testing.assert_array_equal(subsample_indices(slow, 30.0), np.arange(11))
    np.testing.assert_array_equal(subsample_indices([0.0], 30.0), [0])


def _log(robot: tq.Robot, duration: float = 2.0, rate: float = 100.0) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(round(duration * rate) + 1) / rate
    direction = np.linspace(1.0, -0.6, robot.nq)
    return t, robot.q_home + 0.6 * np.sin(0.75 * np.pi * t)[:, None] * direction


def _html_commands(html: str) -> list[dict]:
    encoded = json.loads(re.search(r"var commands = (\[.*?\]);", html, re.S).group(1))
    return [umsgpack.unpackb(base64.b64decode(c)) for c in encoded]


def test_record_animation_writes_one_standalone_html(tmp_path):
    robot = tq.load_robot("planar5")
    t, qs = _log(robot)
    scene = tq.Scene([tq.Sphere(0.08, [0.9, 0.4, 0.0], name="ball")])
    ball = np.array([0.9, 0.4, 0.0]) + np.outer(t, [0.0, -0.1, 0.0])
    out = record_animation(robot, t, qs, scene, {"ball": ball}, targets=np.tile([1.0, 0.0, 0.0], (len(t), 1)),
                           path=tmp_path / "sub" / "run.html")
    assert out == tmp_path / "sub" / "run.html" and list(out.parent.iterdir()) == [out]
    html = out.read_text(encoding="utf-8")
    assert "MeshCat.Viewer" in html and "<script src" not in html and "<link" not in html
    urls = set(re.findall(r"https?://[^\s\"'<>)]+", html))
    assert urls <= {"http://www.w3.org/1999/xhtml"}, urls      # only an XML namespace name, never fetched
    animation = next(c for c in _html_commands(html) if c["type"] == "set_animation")
    clips = {a["path"]: a["clip"] for a in animation["animations"]}
    keep = subsample_indices(t)
    assert {"/taskqp/robot/ee", "/taskqp/obstacles/ball", "/taskqp/target/ee"} <= set(clips)
    ee = clips["/taskqp/robot/ee"]
    times = [k["time"] / ee["fps"] for k in ee["tracks"][0]["keys"]]
    np.testing.assert_allclose(times, t[keep] - t[0], atol=1e-12)
    state = tq.State(robot, qs[keep[-1]])
    np.testing.assert_allclose(ee["tracks"][0]["keys"][-1]["value"], state.frame_position("ee"), atol=1e-12)
    ball_keys = clips["/taskqp/obstacles/ball"]["tracks"][0]["keys"]
    np.testing.assert_allclose(ball_keys[-1]["value"], ball[-1], atol=1e-12)


def test_record_animation_checks_its_log(tmp_path):
    robot = tq.load_robot("planar3")
    t, qs = _log(robot, 0.5)
    with pytest.raises(tq.ShapeError):
        record_animation(robot, t, qs[:, :2], path=tmp_path / "a.html")
    with pytest.raises(tq.UnknownNameError, match="ball"):
        record_animation(robot, t, qs, tq.Scene(), {"ball": np.zeros((len(t), 3))}, path=tmp_path / "a.html")
    with pytest.raises(tq.InvalidInputError, match="non-decreasing"):
        record_animation(robot, t[::-1], qs, path=tmp_path / "a.html")


# -- the server: 127.0.0.1 only, nothing left behind -----------------------------------------------------------
def _gone(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


def _refused(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(1.0)
        return s.connect_ex(("127.0.0.1", port)) != 0


def _ports(url: str) -> int:
    return int(urlparse(url).port)


def test_server_listens_on_localhost_only_and_close_frees_everything():
    view = MeshcatView(tq.load_robot("planar3"))
    pid, web_port, zmq_port = view.server.pid, _ports(view.url()), _ports(view.zmq_url)
    assert view.url().startswith("http://127.0.0.1:") and view._window.server_proc is view.server.process
    listening = [c for c in psutil.Process(pid).net_connections(kind="inet") if c.status == psutil.CONN_LISTEN]
    assert {c.laddr.port for c in listening} == {web_port, zmq_port}
    assert {c.laddr.ip for c in listening} == {"127.0.0.1"}
    with urlopen(view.url(), timeout=5) as page:
        assert b"MeshCat" in page.read()
    view.close()
    view.close()                                     # idempotent
    assert _gone(pid) and _refused(web_port) and _refused(zmq_port)
    with pytest.raises(tq.TaskqpError, match="closed"):
        view.update(np.zeros(3))


def test_context_manager_closes_the_server():
    with MeshcatView(tq.load_robot("planar3")) as view:
        pid, port = view.server.pid, _ports(view.url())
        view.update(np.array([0.1, 0.2, 0.3]))
        view.flush()
    assert _gone(pid) and _refused(port)


def test_live_update_does_not_wait_for_the_server():
    """A live update is pipelined: it returns with its commands still unanswered (the server works while the
    caller computes the next step), and the next update collects the replies. Its cost is in benchmarks/."""
    robot = tq.load_robot("lwr")
    scene = tq.Scene([tq.Sphere(0.1, [0.5, 0.2, 0.6], name="ball")])
    state = tq.State(robot, robot.q_home, scene)
    with MeshcatView(robot, scene) as view:
        for i in range(20):
            state.update(robot.q_home + 0.002 * i)
            view.update(state)
            assert view._window._outstanding > 0    # sent, not yet waited for
        view.flush()
        assert view._window._outstanding == 0


_CHILD = textwrap.dedent("""
    import json, time
    import taskqp as tq
    from taskqp.viz import MeshcatView
    view = MeshcatView(tq.load_robot("planar3"))
    print(json.dumps({"pid": view.server.pid, "url": view.url(), "zmq": view.zmq_url}), flush=True)
    time.sleep(60)
""")


def _start_child() -> tuple[subprocess.Popen, dict]:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    # SIGINT restored to its default in the child: a shell's background job ignores it, and a view leaves an
    # ignored signal alone
    child = subprocess.Popen([sys.executable, "-c", _CHILD], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                             preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    ready, _, _ = select.select([child.stdout], [], [], 30.0)
    if not ready:
        child.kill()
        pytest.fail("the child process did not open its MeshcatView within 30 s")
    info = json.loads(child.stdout.readline())
    return child, info


def _exit_of(child: subprocess.Popen, timeout: float = 30.0) -> int:
    """The child's exit code, its pipes drained while it exits (a full stderr pipe would block it); a loaded
    machine takes a while to tear an interpreter down."""
    try:
        child.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        child.kill()
        _, err = child.communicate()
        pytest.fail(f"the child did not exit within {timeout:.0f} s; its stderr ends: {err.decode()[-2000:]}")
    return child.returncode


def _wait_gone(pid: int, ports: list[int], timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if _gone(pid) and all(_refused(p) for p in ports):
            return True
        time.sleep(0.05)
    return False


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_signal_leaves_no_orphaned_server(signum):
    child, info = _start_child()
    ports = [_ports(info["url"]), _ports(info["zmq"])]
    assert not _gone(info["pid"]) and not _refused(ports[0])
    child.send_signal(signum)
    assert _exit_of(child) == -signum                 # the child still dies of its signal
    assert _wait_gone(info["pid"], ports, timeout=10.0)  # a loaded machine takes a while


def test_server_exits_when_its_parent_is_killed():
    child, info = _start_child()
    ports = [_ports(info["url"]), _ports(info["zmq"])]
    child.kill()                                      # SIGKILL: no handler runs, the server's watchdog does
    _exit_of(child)
    assert _wait_gone(info["pid"], ports, timeout=5.0)


def test_missing_chromium_is_a_clear_error(monkeypatch):
    from taskqp.viz import browser

    monkeypatch.setenv("TASKQP_CHROMIUM", "/nonexistent/chromium")
    monkeypatch.setattr(browser, "_CANDIDATES", ("/nonexistent/chromium-too", "no-such-chromium-binary"))
    with pytest.raises(tq.TaskqpError, match=r"chromium not found.*apt-get install chromium"):
        browser.find_chromium()
    with pytest.raises(tq.TaskqpError, match="chromium not found"), browser.launch_chromium():
        pass


def test_view_on_a_running_server_leaves_it_running():
    server = start_server()
    try:
        with MeshcatView(tq.load_robot("planar3"), zmq_url=server.zmq_url) as view:
            assert view.url() == server.web_url and view.server is None
            view.update(np.array([0.1, 0.2, 0.3]))
        assert server.process.poll() is None                # not ours to stop
        with MeshcatView(tq.load_robot("planar3"), zmq_url=server.zmq_url) as again:
            assert "MeshCat.Viewer" in again.static_html()    # the server's own snapshot page
    finally:
        server.stop()
    assert _gone(server.pid) and _refused(_ports(server.web_url))


def test_long_logs_are_capped_in_frames(tmp_path):
    robot = tq.load_robot("planar3")
    t, qs = _log(robot, duration=200.0, rate=100.0)
    html = record_animation(robot, t, qs, path=tmp_path / "long.html").read_text(encoding="utf-8")
    animation = next(c for c in _html_commands(html) if c["type"] == "set_animation")
    keys = next(a for a in animation["animations"] if a["path"] == "/taskqp/robot/ee")["clip"]["tracks"][0]["keys"]
    assert 2000 < len(keys) <= 3002
    assert keys[-1]["time"] / animation["animations"][0]["clip"]["fps"] == pytest.approx(200.0)
