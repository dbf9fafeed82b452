"""Static figures: every plot function writes a non-empty PNG; titles, labels, units and log axes are set."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from taskqp.exceptions import InvalidInputError, ShapeError, TaskqpError
from taskqp.robot import load_robot
from taskqp.scene import Box, Capsule, PointCloud, Sphere
from taskqp.state import State
from taskqp.trajectories.line import LineTrajectory
from taskqp.viz.plots import (
    arm_motion_figure,
    method_comparison_figure,
    paper_priority_sets,
    plot_arm_motion,
    plot_method_comparison,
    plot_priority_ellipses,
    plot_three_panel,
    priority_ellipses_figure,
    priority_mappings,
    three_panel_figure,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def planar5():
    return load_robot("planar5")


@pytest.fixture(scope="module")
def planar4():
    return load_robot("planar4")


def fake_log(robot, T=60, method="ex", moving=False, zero_error=True):
    """A small SimLog-like object: the arm waving around its home configuration near a ball."""
    t = np.linspace(0.0, 1.5, T)
    q = robot.q_home + 0.3 * np.sin(2 * np.pi * t / 1.5)[:, None] * np.linspace(1.0, 0.3, robot.nq)
    qdot = np.gradient(q, t, axis=0)
    state = State(robot, q[0])
    ee = np.array([state.update(qk).frame_position("ee") for qk in q])
    ball = np.tile([0.9, 0.6, 0.0], (T, 1))
    if moving:
        ball[:, 1] -= 0.2 * t / t[-1]
    error = np.abs(1e-6 * np.sin(7 * t))
    if zero_error:
        error[:5] = 0.0  # must be clipped on the log axis
    distance = 0.35 - 0.1 * np.sin(np.pi * t / 1.5)
    return SimpleNamespace(
        t=t, q=q, qdot=qdot, ee_position=ee, ee_target=ee + 1e-6, tracking_error=error, min_distance=distance,
        nearest_link=["link3"] * T, obstacle_positions={"ball": ball}, halted=t > 1.3, method=method,
        scenario="line_planar5")


def assert_png(path):
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC and len(data) > 5000


def test_three_panel(planar5, tmp_path):
    log = fake_log(planar5)
    out = plot_three_panel(log, tmp_path / "sub" / "three.png", d_m=0.2, d_s=0.05)
    assert out == tmp_path / "sub" / "three.png"
    assert_png(out)
    fig = three_panel_figure(log, d_m=0.2)
    top, mid, bottom = fig.axes
    assert "line_planar5" in fig._suptitle.get_text() and "ex" in fig._suptitle.get_text()
    assert "[m]" in top.get_ylabel() and "[rad/s]" in mid.get_ylabel() and "[m]" in bottom.get_ylabel()
    assert bottom.get_xlabel() == "time [s]"
    assert bottom.get_yscale() == "log"
    assert len(mid.get_legend().get_texts()) == planar5.nv
    assert any("d_m = 0.2 m" in text.get_text() for text in top.get_legend().get_texts())
    err = bottom.get_lines()[0].get_ydata()
    assert np.all(err > 0)  # zeros clipped to the floor
    assert top.get_shared_x_axes().joined(top, bottom)


def test_three_panel_custom_title_and_inf_distance(planar5):
    log = fake_log(planar5)
    log.min_distance = np.full_like(log.t, np.inf)  # no obstacle
    fig = three_panel_figure(log, title="my title")
    assert fig._suptitle.get_text() == "my title"


def test_three_panel_bad_log(planar5):
    log = fake_log(planar5)
    with pytest.raises(InvalidInputError, match="tracking_error"):
        three_panel_figure(SimpleNamespace(t=log.t, qdot=log.qdot, min_distance=log.min_distance))
    bad = fake_log(planar5)
    bad.min_distance = bad.min_distance[:-1]
    with pytest.raises(ShapeError):
        three_panel_figure(bad)


@pytest.mark.parametrize("moving", [False, True])
def test_arm_motion(planar5, tmp_path, moving):
    log = fake_log(planar5, moving=moving)
    ball = Sphere(0.2, position=log.obstacle_positions["ball"][0], name="ball")
    line = LineTrajectory(log.ee_position[0], log.ee_position[-1])
    out = plot_arm_motion(planar5, log, [ball], tmp_path / "arm.png", line=line, snapshots=8)
    assert_png(out)
    fig = arm_motion_figure(planar5, log, [ball], line=line, snapshots=8)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"
    assert ax.get_aspect() == 1.0
    assert "arm motion" in ax.get_title()
    assert len(ax.patches) == (2 if moving else 1)  # initial (and final) obstacle circle
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "desired path P1 → P2" in labels and "tool trace" in labels


def test_arm_motion_legend_names_only_what_is_drawn(planar5):
    log = fake_log(planar5)
    log.ee_target = None
    labels = [t.get_text() for t in arm_motion_figure(planar5, log, None).axes[0].get_legend().get_texts()]
    assert not any("path" in label for label in labels)
    log.ee_target = log.ee_position.copy()
    labels = [t.get_text() for t in arm_motion_figure(planar5, log, None).axes[0].get_legend().get_texts()]
    assert "target path" in labels


def test_arm_motion_lwr_projection_and_shapes(tmp_path):
    lwr = load_robot("lwr")
    log = fake_log(lwr, T=20)
    log.obstacle_positions = {}
    obstacles = [Sphere(0.1, position=[0.5, 0.0, 0.5], name="ball"),
                 Capsule.between([0.4, -0.2, 0.3], [0.4, 0.2, 0.3], 0.05, name="bar"),
                 Box([0.1, 0.2, 0.3], position=[0.6, 0.0, 0.2], name="box"),
                 PointCloud(np.random.default_rng(0).normal(0.5, 0.05, size=(30, 3)), name="cloud")]
    out = plot_arm_motion(lwr, log, obstacles, tmp_path / "lwr.png", plane="xz", title="LWR")
    assert_png(out)
    fig = arm_motion_figure(lwr, log, obstacles, plane="xz")
    assert fig.axes[0].get_ylabel() == "z [m]"


def test_arm_motion_bad_input(planar5):
    log = fake_log(planar5)
    with pytest.raises(InvalidInputError):
        arm_motion_figure(planar5, log, None, plane="ab")
    with pytest.raises(ShapeError):
        arm_motion_figure(load_robot("planar4"), log, None)  # q has 5 columns
    with pytest.raises(InvalidInputError):
        arm_motion_figure(planar5, log, ["not an obstacle"])


def test_method_comparison(planar5, tmp_path):
    logs = {name: fake_log(planar5, method=name) for name in ("ex", "ap", "smooth")}
    out = plot_method_comparison(logs, tmp_path / "cmp.png", d_m=0.2)
    assert_png(out)
    fig = method_comparison_figure(logs, d_m=0.2)
    ax_d, ax_e = fig.axes
    assert ax_e.get_yscale() == "log"
    assert "[m]" in ax_d.get_ylabel() and "[m]" in ax_e.get_ylabel() and ax_e.get_xlabel() == "time [s]"
    labels = [text.get_text() for text in ax_e.get_legend().get_texts()]
    assert labels == ["ex", "ap", "smooth"]
    assert "method comparison" in fig._suptitle.get_text()
    with pytest.raises(InvalidInputError):
        method_comparison_figure({})


def test_priority_ellipses(planar4, tmp_path):
    q = planar4.q_home
    frames = ["joint3", "joint4", "ee"]  # ends of links 2, 3 and 4
    out = plot_priority_ellipses(planar4, q, frames, None, tmp_path / "fig14.png", a=5.0, damping=1e-8)
    assert_png(out)
    fig = priority_ellipses_figure(planar4, q, frames)
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in visible] == ["(a) p = [1, 1, 1]", "(b) p = [1, 5, 25]", "(c) p = [5, 1, 25]",
                                                  "(d) p = [5, 25, 1]"]
    assert all(ax.get_xlabel() == "x [m]" for ax in visible)
    legend = visible[0].get_legend()
    assert "m" in legend.get_title().get_text()


def test_priority_mappings_favour_the_highest_priority(planar4):
    frames = ["joint3", "joint4", "ee"]
    mappings = priority_mappings(planar4, planar4.q_home, frames, paper_priority_sets(5.0), damping=1e-8)
    assert len(mappings) == 4
    for A, main in zip(mappings[1:], (0, 1, 2), strict=True):  # sets (b), (c), (d): task `main` has p = 1
        block = A[2 * main:2 * main + 2, 2 * main:2 * main + 2]
        others = [A[2 * k:2 * k + 2, 2 * k:2 * k + 2] for k in range(3) if k != main]
        assert np.linalg.norm(block - np.eye(2)) < min(np.linalg.norm(o - np.eye(2)) for o in others)
    assert np.allclose(mappings[0], mappings[0].T, atol=1e-8)      # equal priorities: symmetric projector
    assert not np.allclose(mappings[1], mappings[1].T, atol=1e-3)  # different priorities: not symmetric


def test_priority_ellipses_with_callables(planar4):
    def tip(state):
        return state.frame_position("ee")[:2], state.frame_jacobian("ee")[:2]

    fig = priority_ellipses_figure(planar4, planar4.q_home, ["joint4", tip], priority_sets=[[1, 1], [1, 10]],
                                   desired=[[0.0, 1.0], [1.0, 0.0]], scale=0.1)
    assert len([ax for ax in fig.axes if ax.get_visible()]) == 2
    with pytest.raises(ShapeError):
        priority_ellipses_figure(planar4, planar4.q_home, [lambda s: (np.zeros(2), np.zeros((2, 3)))], [[1.0]])
    with pytest.raises(TaskqpError):
        priority_ellipses_figure(planar4, planar4.q_home, ["nope"], [[1.0]])
    with pytest.raises(InvalidInputError):
        priority_ellipses_figure(planar4, planar4.q_home, ["ee"], [[0.0]])
