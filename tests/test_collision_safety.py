"""CollisionConstraint: relaxed rows inside d_s are reported as unprotected, and the speed-aware margins grow
d_s and d_i with the approach speed and the braking distance (ISO/TS 15066 speed and separation monitoring);
the robots' acceleration limits that the braking distance uses."""

from __future__ import annotations

import numpy as np
import pytest

import taskqp as tq
from taskqp.constraints.base import StepContext
from taskqp.robots.generate import acceleration_limits


def _lwr_with(position: list[float], velocity: list[float] | None = None, radius: float = 0.05) -> tq.State:
    robot = tq.load_robot("lwr")
    return tq.State(robot, robot.q_home, tq.Scene([tq.Sphere(radius, position, name="ball", velocity=velocity)]))


def _row(rows: tq.constraints.ConstraintRows, link: str) -> int:
    return rows.names.index(f"collision:{link}-ball")


def test_relaxed_rows_inside_d_s_are_unprotected():
    """A sphere 2 cm from the base column (lwr_link_1, which no joint moves along the normal): its row is relaxed
    and listed with its distance; the shoulder knuckle's row (its sphere centred on joints 1-3: unmovable too) is
    relaxed but outside d_s, so not listed; the forearm's row is kept."""
    state = _lwr_with([0.137, 0.091, 0.15])  # 2.1 cm from the column surface
    d = {cp.link: cp.distance for cp in state.critical_points(0.4)}
    constraint = tq.CollisionConstraint(d_s=0.05, d_i=0.4)
    rows = constraint.rows(state, StepContext(0.01))
    assert [p["link"] for p in rows.unprotected] == ["lwr_link_1"]
    assert rows.unprotected[0]["obstacle"] == "ball"
    assert rows.unprotected[0]["distance"] == pytest.approx(d["lwr_link_1"]) and d["lwr_link_1"] < 0.05
    assert rows.lower[_row(rows, "lwr_link_1")] == -np.inf
    assert rows.lower[_row(rows, "lwr_link_2")] == -np.inf and d["lwr_link_2"] > 0.05
    assert np.isfinite(rows.lower[_row(rows, "lwr_link_5")])
    assert constraint.last_unprotected == rows.unprotected
    far = tq.CollisionConstraint(d_s=0.01, d_i=0.4).rows(state, StepContext(0.01))  # relaxed, outside d_s
    assert far.unprotected == [] and far.lower[_row(far, "lwr_link_1")] == -np.inf


def _expected_lower(G: np.ndarray, distance: float, approach: float, qdot_previous: np.ndarray, a_max: np.ndarray,
                    d_s: float, d_i: float, xi: float, reaction_time: float) -> tuple[float, float]:
    """The margin and damper bound written out: m = v_h (T_r + T_s) + v_r T_r + v_r²/(2 a_r)."""
    v_h = max(approach, 0.0)
    v_r = max(-G @ qdot_previous, 0.0)
    a_r = np.abs(G) @ a_max
    stop = v_r / a_r
    margin = v_h * (reaction_time + stop) + v_r * reaction_time + v_r * v_r / (2 * a_r)
    return margin, -xi * (distance - d_s - margin) / (d_i - d_s) + approach


def test_speed_margin_grows_the_distances_with_approach_and_braking():
    """A sphere 0.25 m from the forearm approaching at 1 m/s, the arm moving towards it: with T_r = 0.1 s the
    pair enters beyond d_i = 0.2 m and its bound equals the ISO/TS 15066-style margin written out."""
    robot = tq.load_robot("lwr")
    state = tq.State(robot, robot.q_home)
    elbow = state.data.oMi[4].translation
    wrist = state.data.oMi[6].translation
    middle = 0.5 * (elbow + wrist)
    normal = np.cross(wrist - elbow, [0.0, 1.0, 0.0])
    normal /= np.linalg.norm(normal)
    centre = middle + (0.065 + 0.05 + 0.25) * normal
    state = _lwr_with(list(centre), list(-1.0 * normal))
    cp = next(c for c in state.critical_points(1.0) if c.link == "lwr_link_5")
    assert cp.distance == pytest.approx(0.25, abs=1e-6)
    d_s, d_i, xi, t_r = 0.05, 0.2, 0.5, 0.1
    plain = tq.CollisionConstraint(d_s=d_s, d_i=d_i, xi=xi).rows(state, StepContext(0.01))
    assert "collision:lwr_link_5-ball" not in plain.names  # beyond d_i: no damper row without the margin
    G_row = cp.jacobian_1d.ravel()
    qdot_previous = -0.3 * G_row / np.linalg.norm(G_row)  # the point moving towards the ball at 0.3 |n^T J|
    aware = tq.CollisionConstraint(d_s=d_s, d_i=d_i, xi=xi, reaction_time=t_r)
    rows = aware.rows(state, StepContext(0.01, qdot_previous))
    k = _row(rows, "lwr_link_5")
    np.testing.assert_allclose(rows.G[k], G_row, atol=1e-12)
    approach = float(cp.normal @ cp.obstacle_velocity)
    assert approach == pytest.approx(1.0)
    margin, lower = _expected_lower(G_row, cp.distance, approach, qdot_previous, robot.a_max, d_s, d_i, xi, t_r)
    assert margin > 0.1 + 0.3 * np.linalg.norm(G_row) * t_r
    assert rows.lower[k] == pytest.approx(lower, rel=1e-12)
    at_rest = aware.rows(state, StepContext(0.01))  # q̇_previous = 0: only the obstacle's v_h T_r
    assert at_rest.lower[_row(at_rest, "lwr_link_5")] == pytest.approx(
        -xi * (cp.distance - d_s - approach * t_r) / (d_i - d_s) + approach, rel=1e-12)


def test_speed_margin_options_are_validated():
    with pytest.raises(tq.InvalidInputError, match="reaction_time"):
        tq.CollisionConstraint(reaction_time=-0.1)
    with pytest.raises(tq.InvalidInputError, match="a_max"):
        tq.CollisionConstraint(reaction_time=0.1, a_max=[0.0])
    state = _lwr_with([0.5, 0.0, 0.8])
    with pytest.raises(tq.InvalidInputError, match="a_max"):
        tq.CollisionConstraint(reaction_time=0.1, a_max=[1.0, 2.0]).rows(state, StepContext(0.01))


@pytest.mark.parametrize("name", ["planar3", "planar4", "planar5", "lwr", "dual_lwr"])
def test_bundled_robots_carry_the_generators_acceleration_limits(name):
    robot = tq.load_robot(name)
    np.testing.assert_array_equal(robot.a_max, acceleration_limits(name))
    assert robot.a_max.shape == (robot.nv,) and np.all(robot.a_max > 0)


def test_user_urdf_acceleration_default_and_setter(tmp_path):
    from taskqp.robot import DEFAULT_ACCELERATION_TIME, _bundled_dir

    robot = tq.Robot.from_urdf(_bundled_dir() / "planar3.urdf")  # a URDF without taskqp's table
    np.testing.assert_allclose(robot.a_max, robot.v_max / DEFAULT_ACCELERATION_TIME)
    robot.a_max = 4.0
    np.testing.assert_array_equal(robot.a_max, [4.0, 4.0, 4.0])
    robot.a_max = [1.0, 2.0, 3.0]
    for bad in ([1.0, 2.0], [1.0, -2.0, 3.0], [1.0, np.nan, 3.0]):
        with pytest.raises(tq.InvalidInputError, match="a_max"):
            robot.a_max = bad


def test_acceleration_limits_default_to_the_robot():
    """AccelerationLimits() bounds q̇ within robot.a_max dt of the previous q̇."""
    robot = tq.load_robot("lwr")
    state = tq.State(robot, robot.q_home)
    previous = np.linspace(-1.0, 1.0, 7)
    rows = tq.AccelerationLimits().rows(state, StepContext(0.01, previous))
    np.testing.assert_allclose(rows.ub - previous, robot.a_max * 0.01)
    np.testing.assert_allclose(previous - rows.lb, robot.a_max * 0.01)


def test_avoidance_stop_distance_grows_with_the_approach_speed():
    """d_b = 0.1 m, a ball 0.15 m from the forearm approaching at 1 m/s: with T_r = 0.1 s the stop distance of
    the pair is 0.2 m and the main task halts; without it, or with the ball moving away, it does not."""
    robot = tq.load_robot("lwr")
    state = tq.State(robot, robot.q_home)
    elbow, wrist = state.data.oMi[4].translation, state.data.oMi[6].translation
    normal = np.cross(wrist - elbow, [0.0, 1.0, 0.0])
    normal /= np.linalg.norm(normal)
    centre = 0.5 * (elbow + wrist) + (0.065 + 0.05 + 0.15) * normal
    for velocity, halts in ((-normal, True), (normal, False)):
        moving = _lwr_with(list(centre), list(velocity))
        assert not tq.AvoidanceTask(d_b=0.1).halts(moving)
        assert tq.AvoidanceTask(d_b=0.1, reaction_time=0.1).halts(moving) is halts
