"""tq.solve: robustness at singularities, stack checks and bad input."""

from __future__ import annotations

import numpy as np
import pytest

import taskqp as tq


def _stretched_planar():
    robot = tq.load_robot("planar3")
    state = tq.State(robot, np.zeros(3))  # fully stretched along x: a singular configuration
    ee = tq.PositionTask("ee", axes="xy", gain=10.0)
    ee.set_target(state.frame_position("ee") + [0.1, 0.05, 0.0])  # partly along the singular direction
    return robot, state, ee


def test_dls_is_bounded_and_pinv_reports_the_singularity():
    _, state, ee = _stretched_planar()
    for robust in (True, False):  # the variable damping only adds to λ: the DLS bound |x|/(2λ) holds for both
        dls = tq.solve(state, [ee], method="dls", damping=0.05, robust=robust)
        assert dls.status == ("singular" if robust else "ok") and np.all(np.isfinite(dls.qdot))
        assert np.linalg.norm(dls.qdot) <= np.linalg.norm(ee.compute_velocity(state)) / (2 * 0.05) + 1e-9
        pinv = tq.solve(state, [ee], method="pinv", robust=robust)
        assert pinv.status == "singular" and pinv.info["singular"][0]["tasks"] == [ee.name]
        assert np.all(np.isfinite(pinv.qdot)) and np.linalg.norm(pinv.qdot) < 10.0


@pytest.mark.parametrize("method", tq.METHODS)
def test_no_method_returns_nan_near_a_singularity(method):
    robot, state, ee = _stretched_planar()
    robot_q = np.array([1e-9, -1e-9, 1e-9])
    state.update(robot_q)
    scene_state = tq.State(robot, robot_q, tq.Scene([tq.Sphere(0.05, [0.6, 0.08, 0.0], name="ball")]))
    avoid = tq.AvoidanceTask(d_m=0.1, d_i=0.2)
    stack = {"ex": [ee, avoid], "ap": [ee, avoid], "primary": [avoid, ee], "smooth": [avoid, ee]}.get(
        method, [ee, avoid])
    sol = tq.solve(scene_state, stack, method=method)
    assert np.all(np.isfinite(sol.qdot)), (method, sol.status)


def test_unknown_method_lists_the_valid_ones():
    _, state, ee = _stretched_planar()
    with pytest.raises(tq.UnknownNameError) as err:
        tq.solve(state, [ee], method="magic")
    for name in ("pinv", "dls", "nullspace", "ex", "wqp", "hqp"):
        assert name in str(err.value)


def test_paper_controllers_refuse_the_wrong_stack():
    robot, state, ee = _stretched_planar()
    avoid = tq.AvoidanceTask()
    with pytest.raises(tq.UnsupportedStackError, match="two levels"):
        tq.solve(state, [avoid, ee], method="ex")
    with pytest.raises(tq.UnsupportedStackError):
        tq.solve(state, [ee, avoid, tq.PostureTask(robot.q_home)], method="ap")
    with pytest.raises(tq.UnsupportedStackError, match="constraints"):
        tq.solve(state, [ee], method="dls", constraints=[tq.JointLimits()])


@pytest.mark.parametrize("bad", [[], [[]], ["ee"], None])
def test_malformed_stacks(bad):
    _, state, _ = _stretched_planar()
    with pytest.raises(tq.InvalidInputError):
        tq.solve(state, bad, method="dls")


@pytest.mark.parametrize("kwargs", [{"damping": -1.0}, {"damping": np.nan}, {"dt": 0.0}, {"dt": -0.01}])
def test_bad_numbers(kwargs):
    _, state, ee = _stretched_planar()
    with pytest.raises(tq.InvalidInputError):
        tq.solve(state, [ee], method="wqp", **kwargs)


def test_self_collision_rate_is_the_derivative_of_the_distance():
    """For a pair of robot links, jacobian_1d = n^T (J_robot − J_other) = d(distance)/dq."""
    import pinocchio as pin

    robot = tq.load_robot("dual_lwr")
    q = robot.q_home.copy()
    q[0], q[7] = 0.9, -0.9  # swing the arms towards each other
    state = tq.State(robot, q, self_collision=True)
    pairs = [c for c in state.critical_points() if c.obstacle.startswith("right") and c.link.startswith("left")]
    cp = min(pairs, key=lambda c: c.distance)

    def distance(qq):
        return {(c.link, c.obstacle): c.distance for c in tq.State(robot, qq, self_collision=True).critical_points()}[
            (cp.link, cp.obstacle)]

    grad = []
    for i in range(robot.nv):
        dq = np.zeros(robot.nv)
        dq[i] = 1e-6
        grad.append((distance(pin.integrate(robot.model, q, dq)) - distance(pin.integrate(robot.model, q, -dq))) / 2e-6)
    np.testing.assert_allclose(cp.jacobian_1d[0], grad, atol=1e-5)
