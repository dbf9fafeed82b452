"""A DMP as the task source of the velocity controllers (section 6, Fig. 17-19): DMPTarget, dmp-sphere and
dual-lwr-ball (docs/equations.md, "Dynamic movement primitives")."""

from __future__ import annotations

import dataclasses
import functools
import json

import numpy as np
import pytest

import taskqp as tq
import taskqp.scenarios.dmp as scenarios_dmp
from taskqp.cli import main, write_outputs
from taskqp.exceptions import InvalidInputError
from taskqp.scenarios import SCENARIOS, get_scenario
from taskqp.sim import SimLog, simulate
from taskqp.trajectories.dmp_source import DMPTarget

#: Bound on the joint acceleration |Δq̇|/dt of the continuous methods (rad/s²): Fig. 19's "continuous and
#: derivable" joint velocities. The runs stay near 11-25 rad/s²; a switching or singular controller jumps by
#: hundreds to thousands.
A_BOUND = 50.0

P0 = np.array([0.53, -0.22, 0.39])
P1 = np.array([0.53, 0.22, 0.39])


@pytest.fixture(scope="module")
def reach() -> tq.DMP:
    return scenarios_dmp.learn_reach(P0, P1, 1.5)


# ------------------------------------------------------------------------------------------------------------
# DMPTarget
# ------------------------------------------------------------------------------------------------------------
def test_sampling_steps_the_dmp_like_its_rollout(reach):
    """Stepped through sample(t), t = t0 + k dt, the source reproduces DMP.rollout with the same obstacle."""
    ball = tq.Sphere(0.06, position=(0.53, 0.0, 0.37))
    source = DMPTarget(reach, obstacles=[ball], margin=0.05, t0=0.2, max_step=0.002)
    roll = reach.rollout(dt=0.002, obstacles=[tq.Sphere(0.11, position=ball.position)])
    ys = np.array([source.sample(0.2 + k * 0.002)[0] for k in range(len(roll.t))])
    assert np.abs(ys - roll.y).max() <= 1e-9
    assert np.linalg.norm(ys - reach.rollout(dt=0.002).y, axis=1).max() > 0.05, "the coupling bent the path"


def test_moving_obstacle_is_read_at_every_step(reach):
    """An obstacle moved between steps is avoided where it is: the same as a rollout moving it at that speed."""
    v = np.array([0.0, 0.0, 0.05])
    rolled = tq.Sphere(0.1, position=(0.53, 0.05, 0.32), velocity=v)
    moved = tq.Sphere(0.1, position=(0.53, 0.05, 0.32))
    source = DMPTarget(reach, obstacles=tq.Scene([moved]), max_step=0.002)
    roll = reach.rollout(dt=0.002, obstacles=[rolled])
    ys = [source.sample(0.0)[0]]
    for k in range(1, len(roll.t)):
        moved.position = np.array([0.53, 0.05, 0.32]) + v * (k - 1) * 0.002   # where it is during step k-1 -> k
        ys.append(source.sample(k * 0.002)[0])
    assert np.abs(np.array(ys) - roll.y).max() <= 1e-9
    static = reach.rollout(dt=0.002, obstacles=[tq.Sphere(0.1, position=(0.53, 0.05, 0.32))])
    assert np.abs(static.y - roll.y).max() > 1e-3, "the motion of the obstacle mattered"


def test_sample_time_semantics(reach):
    source = DMPTarget(reach, t0=0.1, max_step=0.002)
    p, v = source.sample(0.0)
    assert np.allclose(p, P0) and np.allclose(v, 0.0), "before t0: the start at rest"
    a = source.sample(0.5)
    assert np.allclose(source.sample(0.5)[0], a[0]), "the same time gives the same sample"
    assert source.time == pytest.approx(0.5)
    mid = source.sample(0.3)[0]                       # earlier: answered from the recorded path
    assert source.time == pytest.approx(0.5)
    assert np.linalg.norm(mid - P0) < np.linalg.norm(a[0] - P0)
    goal, speed = source.sample(1e9)                  # simulate's goal query: no stepping
    assert np.allclose(goal, P1) and np.allclose(speed, 0.0) and source.time == pytest.approx(0.5)
    path = source.path()
    assert path.y.shape == (len(path.t), 3) and np.all(np.diff(path.t) > 0)
    assert np.allclose(np.diff(path.t), 0.002)
    with pytest.raises(InvalidInputError):
        source.sample(float("nan"))


def test_feed_sets_target_and_the_discrete_feedforward(reach):
    source = DMPTarget(reach)
    task = tq.PositionTask("ee")
    dt = 0.002
    for _ in range(100):
        position = source.feed(task, dt)
    assert np.allclose(task.target_position, position)
    nxt = source.sample(100 * dt)[0]
    assert np.allclose(task.target_velocity[:3], (nxt - position) / dt)
    frame = tq.FrameTask("ee")
    frame.set_target(np.eye(3))
    source.feed(frame, dt, t=0.5)
    assert np.allclose(frame.target_rotation, np.eye(3)), "a frame task keeps its target orientation"
    assert frame.target_velocity.shape == (6,) and np.allclose(frame.target_velocity[3:], 0.0)


def test_source_rejects_a_non_cartesian_dmp():
    t = np.linspace(0.0, 1.0, 50)
    with pytest.raises(InvalidInputError):
        DMPTarget(tq.DMP().fit(t, np.stack([t, t], axis=1)))


def test_the_tool_follows_the_rollout_in_closed_loop(reach):
    """A PositionTask fed by the source through simulate: the tool path is the DMP rollout (44)-(54)."""
    robot = tq.load_robot("lwr")
    scenario = get_scenario("dmp-sphere")
    scene = tq.Scene([tq.Sphere(0.06, position=(0.53, 0.0, 0.37), name="sphere")])
    source = DMPTarget(reach, obstacles=scene, margin=0.06, t0=0.1, max_step=0.002)
    ee = tq.PositionTask("ee", gain=20.0)
    log = simulate(robot, scene, scenario.start_configuration(robot), [ee], ee, source, 1.0, 0.002, "dls",
                   progress=False)
    roll = reach.rollout(dt=0.002, obstacles=[tq.Sphere(0.12, position=(0.53, 0.0, 0.37))], duration=0.9)
    k0 = 50                                            # t0 / dt
    n = len(roll.t) - 1
    assert np.abs(log.ee_target[k0:k0 + n] - roll.y[:n]).max() <= 1e-9
    assert np.abs(log.ee_position[k0:k0 + n] - roll.y[:n]).max() <= 1e-3   # m, closed-loop tracking


# ------------------------------------------------------------------------------------------------------------
# dmp-sphere (Fig. 17)
# ------------------------------------------------------------------------------------------------------------
@functools.cache
def _run(name: str, method: str) -> SimLog:
    """One full run per (scenario, method), shared by the tests (about 1-2 s each)."""
    return get_scenario(name).run(method, progress=False)


class _Runs(dict):
    """Lazy {method: log} of one scenario: a test only pays for the runs it reads."""

    def __init__(self, name: str) -> None:
        super().__init__()
        self.name = name

    def __missing__(self, method: str) -> SimLog:
        return _run(self.name, method)


@pytest.fixture
def sphere_runs():
    return get_scenario("dmp-sphere"), _Runs("dmp-sphere")


def _tool_clearance(scenario, log) -> float:
    spec = scenario.obstacles[0]
    return float((np.linalg.norm(log.ee_position - np.array(spec.position), axis=1) - spec.radius).min())


def test_plain_dmp_goes_through_the_sphere(sphere_runs):
    scenario, runs = sphere_runs
    assert _tool_clearance(scenario, runs["plain"]) < 0.0
    assert runs["plain"].metrics()["min_distance"] < 0.0


@pytest.mark.parametrize("method", ["dmp", "dmp-ex"])
def test_coupled_dmp_avoids_the_sphere_and_reaches_the_goal(sphere_runs, method):
    scenario, runs = sphere_runs
    log = runs[method]
    m = log.metrics()
    assert _tool_clearance(scenario, log) > 0.05          # m: the tool point, from the sphere's surface
    assert m["min_distance"] > scenario.d_s               # every link, tool flange included
    assert m["reached_goal"] and not m["stuck"]
    assert np.linalg.norm(log.ee_position[-1] - np.array(scenario.p2)) < 2e-3
    assert m["max_tracking_error"] < 1e-3
    assert np.abs(np.diff(log.qdot, axis=0)).max() <= A_BOUND * scenario.dt


def test_coupled_dmp_returns_to_the_learned_motion(sphere_runs):
    """The detour is large near the sphere and vanishes afterwards (perturbation rejection of (44)-(45))."""
    _, runs = sphere_runs
    plain, dmp = runs["plain"].info["dmp_path"], runs["dmp"].info["dmp_path"]
    n = min(len(plain["t"]), len(dmp["t"]))
    gap = np.linalg.norm(plain["y"][:n] - dmp["y"][:n], axis=1)
    peak = int(np.argmax(gap))
    assert gap[peak] > 0.08
    assert gap[-1] < 1e-3
    after = gap[peak:]
    assert after[-1] < 0.05 * gap[peak]
    # the tool itself ends on the learned goal as the plain run does
    assert np.linalg.norm(runs["dmp"].ee_position[-1] - runs["plain"].ee_position[-1]) < 2e-3


# ------------------------------------------------------------------------------------------------------------
# dual-lwr-ball (Fig. 18-19)
# ------------------------------------------------------------------------------------------------------------
@pytest.fixture
def dual_runs():
    return get_scenario("dual-lwr-ball"), _Runs("dual-lwr-ball")


@pytest.mark.parametrize("method", ["ex", "nullspace", "hqp"])
def test_dual_keeps_the_relative_pose_and_avoids_the_ball(dual_runs, method):
    scenario, runs = dual_runs
    log = runs[method]
    m = log.metrics()
    assert log.errors["relative pose"].max() < 1e-3        # m|rad, log6 of the relative pose error
    assert log.errors["left tool position"].max() < 2e-3   # m
    assert m["min_distance"] > 0.02                        # m, ball to the nearest link of either arm
    assert m["reached_goal"]
    assert np.abs(np.diff(log.qdot, axis=0)).max() <= A_BOUND * scenario.dt


def test_dual_right_arm_adapts_and_returns(dual_runs):
    """The right tool leaves its nominal line while the left one avoids the ball, and comes back to it."""
    _, runs = dual_runs
    err = runs["ex"].errors["right tool (nominal line)"]
    assert err.max() > 0.05
    assert err[-1] < 5e-3


def test_dual_avoidance_is_active_below_d_i(dual_runs):
    scenario, runs = dual_runs
    assert scenario.d_i == 0.25
    assert runs["ex"].min_distance.min() < scenario.d_i, "the ball comes within the influence distance"


# ------------------------------------------------------------------------------------------------------------
# command line and figures
# ------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["dmp-sphere", "dual-lwr-ball"])
def test_cli_compare_json(name, capsys):
    assert name in SCENARIOS
    assert main(["compare", name, "--json", "--duration", "0.5"]) == 0
    result = json.loads(capsys.readouterr().out)
    scenario = get_scenario(name)
    assert result["scenario"] == name
    assert set(result["methods"]) == set(scenario.methods)
    for row in result["methods"].values():
        assert row["min_distance"] > 0.0 and row["max_joint_speed"] < 5.0


def test_figures_and_animation(tmp_path):
    sphere = get_scenario("dmp-sphere")
    logs = {m: sphere.run(m, progress=False, duration=0.4) for m in ("plain", "dmp")}
    written = sphere.extra_figures(logs, tmp_path)
    short = dataclasses.replace(get_scenario("dual-lwr-ball"), methods=("ex",))
    dual_logs = {"ex": short.run("ex", progress=False, duration=0.4)}
    written += short.extra_figures(dual_logs, tmp_path)
    written += write_outputs(short, dual_logs, tmp_path)
    names = {p.name for p in written}
    assert {"dmp-sphere_paths.png", "dual-lwr-ball_ex_fig19.png", "dual-lwr-ball_paths.png",
            "dual-lwr-ball_ex.html"} <= names
    for path in written:
        assert path.exists() and path.stat().st_size > 1000
