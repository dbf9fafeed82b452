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


# -- Solution.report: units, kinds of the binding rows, compile time ------------------------------------------
def _lwr_state(obstacles=()):
    robot = tq.load_robot("lwr")
    return robot, tq.State(robot, np.array([0.1, -0.4, 0.2, 1.2, 0.1, -0.8, 0.2]), tq.Scene(list(obstacles)))


def test_report_gives_the_residual_unit_of_every_task():
    """Position rows are m/s, orientation and joint rows rad/s, a 6-D frame task both."""
    robot, state = _lwr_state()
    position = tq.PositionTask("ee", gain=1.0, name="pos")
    orientation = tq.OrientationTask("ee", gain=1.0, name="rot")
    frame = tq.FrameTask("ee", gain=1.0, name="frame")
    posture = tq.PostureTask(robot.q_home, gain=1.0, name="posture")
    for task in (position, orientation, frame):
        task.set_target(state.frame_pose("ee"))
    stack = [[position, orientation], frame, posture]
    for method in ("hqp", "nullspace"):
        sol = tq.solve(state, stack, method=method, dt=0.001)
        assert sol.units == {"pos": "m/s", "rot": "rad/s", "frame": "m/s, rad/s", "posture": "rad/s"}, method
        lines = {line.split()[1]: line for line in sol.report(state, stack).splitlines()[1:5]}
        assert lines["pos"].endswith(" m/s") and lines["rot"].endswith(" rad/s"), lines
        assert lines["frame"].endswith(" m/s, rad/s") and lines["posture"].endswith(" rad/s"), lines


def test_binding_bounds_name_the_limit_that_binds():
    """A far target saturates the joints: the tightest of position, velocity and acceleration bounds is named."""
    robot, state = _lwr_state()
    ee = tq.PositionTask("ee", gain=50.0)
    ee.set_target(state.frame_position("ee") + [0.3, 0.3, -0.3])
    dt = 0.001
    cases = {  # the constraint that is made the tightest → the kind every binding bound must carry
        "velocity limit": [tq.JointLimits(), tq.VelocityLimits(scale=0.01), tq.AccelerationLimits(1e4)],
        "acceleration limit": [tq.JointLimits(), tq.VelocityLimits(), tq.AccelerationLimits(1.0)],
    }
    for kind, constraints in cases.items():
        sol = tq.solve(state, [ee], method="hqp", constraints=constraints, dt=dt)
        assert sol.active and all(name.startswith(f"{kind}:") for name in sol.active), (kind, sol.active)
        assert {name.split(":")[1] for name in sol.active} <= set(robot.joint_names)
        assert f"binding: {kind} lwr_joint" in sol.report(state, [ee]) or f"binding: {kind} " in sol.report()
    # a joint at its upper position limit, pushed further: its position bound (0 rad/s) binds
    q = state.q.copy()
    q[3] = robot.q_max[3]
    state.update(q)
    push = tq.PostureTask(q + 0.5 * np.eye(7)[3], gain=1.0)
    sol = tq.solve(state, [push], method="hqp", constraints=[tq.JointLimits(), tq.VelocityLimits()], dt=dt)
    assert f"position limit:{robot.joint_names[3]}" in sol.active, sol.active


def test_binding_collision_row_is_reported_with_its_distance():
    """A sphere in the tool's way: the collision row binds and the report gives the pair's distance (m)."""
    _, state = _lwr_state()
    p = state.frame_position("ee")
    ball = tq.Sphere(0.05, p + [0.0, 0.0, -0.14], name="ball")
    _, state = _lwr_state([ball])
    ee = tq.PositionTask("ee", gain=20.0)
    ee.set_target(p + [0.0, 0.0, -0.3])
    sol = tq.solve(state, [ee], method="hqp", constraints=[tq.CollisionConstraint(d_s=0.05, d_i=0.3)], dt=0.001)
    pairs = [name for name in sol.active if name.startswith("collision:")]
    assert pairs, sol.active
    distance = {f"{c.link}-{c.obstacle}": c.distance for c in state.critical_points()}[pairs[0].split(":", 1)[1]]
    assert f"collision pair {pairs[0].split(':', 1)[1]} (d = {distance:.3f} m)" in sol.report(state, [ee])


def _compiling_bounds():
    """A constraint whose first call compiles a fresh taskqp-labelled numba kernel (a real compile)."""
    from taskqp._jit import kernel
    from taskqp.constraints.base import Constraint, bounds_only

    def symmetric(limit, out_lb, out_ub):
        for i in range(limit.shape[0]):
            out_lb[i] = -limit[i]
            out_ub[i] = limit[i]

    symmetric.__module__ = "taskqp.constraints.probe"
    compiled = kernel(symmetric, cache=False)

    class Probe(Constraint):
        name = "probe"

        def rows(self, state, context):
            lb, ub = np.empty(state.robot.nv), np.empty(state.robot.nv)
            compiled(np.full(state.robot.nv, 10.0), lb, ub)
            return bounds_only(lb, ub)

    return Probe()


def test_first_call_compile_time_is_not_solve_time():
    """Kernel compilation during a call is taken out of solve_time and said in the report line."""
    import time

    from taskqp._jit import compile_seconds

    _, state = _lwr_state()
    ee = tq.PositionTask("ee", gain=1.0)
    ee.set_target(state.frame_position("ee") + [0.05, 0.0, 0.0])
    probe = _compiling_bounds()
    before, start = compile_seconds(), time.perf_counter()
    first = tq.solve(state, [ee], method="hqp", constraints=[probe], dt=0.001)
    wall, spent = time.perf_counter() - start, compile_seconds() - before
    assert spent > 0 and first.info["compile_seconds"] == pytest.approx(spent)
    assert first.solve_time <= wall - spent + 1e-6
    assert f"excludes {spent:.1f} s of kernel compilation" in first.report().splitlines()[0]
    second = tq.solve(state, [ee], method="hqp", constraints=[probe], dt=0.001)
    assert "compile_seconds" not in second.info and "compilation" not in second.report()
