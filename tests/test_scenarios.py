"""The paper's claims on simulated runs of its scenarios (the paper's claims; equations in docs/equations.md)."""

from __future__ import annotations

import numpy as np
import pytest

import taskqp as tq
from taskqp.scenarios import get_scenario


@pytest.fixture(scope="module")
def line_runs():
    scenario = get_scenario("planar5-line")
    return scenario, {m: scenario.run(m, progress=False) for m in ("dls", "ex", "ap")}


def test_planar5_line_ex_keeps_d_m_and_tracks_exactly(line_runs):
    scenario, runs = line_runs
    ex = runs["ex"].metrics()
    assert ex["min_distance"] >= scenario.d_m
    assert ex["max_tracking_error"] <= 1e-5
    assert ex["reached_goal"]


def test_planar5_line_ap_comes_closer_with_the_same_tracking(line_runs):
    _, runs = line_runs
    ex, ap = runs["ex"].metrics(), runs["ap"].metrics()
    assert ap["min_distance"] < ex["min_distance"]
    assert ap["max_tracking_error"] <= 1e-5, "AP keeps the end-effector task exact too"


def test_planar5_line_baseline_enters_d_m(line_runs):
    scenario, runs = line_runs
    assert runs["dls"].metrics()["min_distance"] < scenario.d_m


@pytest.fixture(scope="module")
def onpath_runs():
    scenario = get_scenario("planar5-onpath")
    return scenario, {m: scenario.run(m, progress=False) for m in ("dls", "primary", "smooth", "hqp")}


def test_planar5_onpath_baseline_collides(onpath_runs):
    _, runs = onpath_runs
    assert runs["dls"].metrics()["min_distance"] < 0.0


def test_planar5_onpath_primary_holds_d_m(onpath_runs):
    scenario, runs = onpath_runs
    d = runs["primary"].metrics()["min_distance"]
    assert abs(d - scenario.d_m) <= 0.01 * scenario.d_m


def test_planar5_onpath_smooth_is_not_stuck_and_comes_closer(onpath_runs):
    """Smooth reaches the goal around the obstacle where primary does not, and comes closer (Sec. 5.1)."""
    _, runs = onpath_runs
    smooth, primary = runs["smooth"].metrics(), runs["primary"].metrics()
    assert not smooth["stuck"] and smooth["reached_goal"]
    assert not primary["reached_goal"], "avoidance as the primary task does not get around the obstacle"
    assert smooth["min_distance"] < primary["min_distance"]


def test_planar5_onpath_hqp_never_below_d_s(onpath_runs):
    scenario, runs = onpath_runs
    assert runs["hqp"].metrics()["min_distance"] >= scenario.d_s


def test_planar4_priorities_rank_the_residuals():
    """With distinct priority factors p the residuals and the final errors of the three control-point tasks
    are ordered like p (smaller p = higher priority = smaller residual), as Fig. 14 shows."""
    scenario = get_scenario("planar4-priorities")
    for method in scenario.methods:
        p = scenario.priorities(method)
        if len(set(p)) == 1:
            continue
        log = scenario.run(method, progress=False)
        rms = [float(np.sqrt(np.mean(log.residuals[f"point:{f}"] ** 2))) for f in scenario.frames]
        final = [float(log.errors[f"point:{f}"][-1]) for f in scenario.frames]
        order = list(np.argsort(p))
        assert list(np.argsort(rms)) == order, (method, p, rms)
        assert list(np.argsort(final)) == order, (method, p, final)
        assert log.metrics()["max_joint_speed"] < 5.0


def test_planar3_reduced_reaches_the_1d_velocity_not_the_2d_one():
    """Section 4.2 at a state of the run where avoidance acts: EX's 1-D task is met, the 2-D task is not."""
    scenario = get_scenario("planar3-reduced")
    robot, scene = scenario.setup()
    log = scenario.run("ex", progress=False)
    k = int(np.argmin(log.min_distance))
    state = tq.State(robot, log.q[k], scene)
    for name, positions in log.obstacle_positions.items():
        scene[name].position = positions[k]
    state.update(log.q[k])
    ee = tq.PositionTask("ee", axes="xy")
    ee.set_target(log.ee_target[k])
    d = state.min_distance()[0]
    d_m = d + 0.05  # a critical distance just above the current one, so that ẋ_o = α_v v_o > 0 (eq. 15-16)
    avoid_1d = tq.AvoidanceTask(d_m=d_m, d_i=d + 0.06, v_o=scenario.v_o)
    avoid_2d = tq.AvoidanceTask(d_m=d_m, d_i=d + 0.06, v_o=scenario.v_o, mode="3d")
    assert len(state.critical_set(d + 0.06)) == 1
    one = tq.solve(state, [ee, avoid_1d], method="nullspace", robust=False)  # the exact (11)
    two = tq.solve(state, [ee, avoid_2d], method="nullspace", robust=False)
    assert one.residuals["position:ee"] < 1e-9 and two.residuals["position:ee"] < 1e-9
    wanted = avoid_1d.evaluate(state).velocity[0]
    assert wanted > 0.01
    assert one.residuals["avoidance"] < 1e-9 * wanted, "the 1-D avoiding velocity is reached exactly"
    assert two.residuals["avoidance"] > 0.05 * wanted, "the 2-D one is out of reach: rank(J_o N) = 1"
    metrics = {m: scenario.run(m, progress=False).metrics() for m in ("ex", "exact-2d")}
    assert metrics["ex"]["min_distance"] > metrics["exact-2d"]["min_distance"]
