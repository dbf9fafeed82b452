"""Tasks: Jacobians against finite differences of their errors, the controller ẋ = ẋ_d + K e, statuses."""

from __future__ import annotations

import itertools

import numpy as np
import pinocchio as pin
import pytest

import taskqp as tq
from taskqp.methods import alpha_h, alpha_v

EPS = 1e-6


def _fd_error_jacobian(task, robot, q, scene=None):
    """−d e / d q by central differences (e = x_d − x, so J = −de/dq)."""
    cols = []
    for i in range(robot.nv):
        dq = np.zeros(robot.nv)
        dq[i] = EPS
        plus = task.compute_error(tq.State(robot, pin.integrate(robot.model, q, dq), scene))
        minus = task.compute_error(tq.State(robot, pin.integrate(robot.model, q, -dq), scene))
        cols.append(-(plus - minus) / (2 * EPS))
    return np.array(cols).T


@pytest.mark.parametrize("name", ["planar5", "lwr", "dual_lwr"])
def test_position_task_jacobian_is_minus_error_derivative(name):
    robot = tq.load_robot(name)
    rng = np.random.default_rng(0)
    q = robot.q_home + rng.normal(0, 0.3, robot.nq)
    task = tq.PositionTask(robot.end_effectors[0])
    task.set_target([0.3, 0.2, 0.4])
    J = task.compute_jacobian(tq.State(robot, q))
    np.testing.assert_allclose(J, _fd_error_jacobian(task, robot, q), atol=1e-6)


def test_orientation_and_frame_jacobian_at_the_target():
    """At zero error, d log3(R_d R^T)/dq = −J_ω: the frame task's Jacobian is −de/dq there."""
    robot = tq.load_robot("lwr")
    q = robot.q_home + 0.2
    state = tq.State(robot, q)
    for task in (tq.FrameTask("ee"), tq.OrientationTask("ee")):
        task.set_target_from(state)
        np.testing.assert_allclose(task.compute_jacobian(state), _fd_error_jacobian(task, robot, q), atol=1e-6)


def test_relative_frame_task_jacobian():
    robot = tq.load_robot("dual_lwr")
    rng = np.random.default_rng(1)
    q = robot.q_home + rng.normal(0, 0.2, robot.nq)
    task = tq.RelativeFrameTask("left_ee", "right_ee")
    task.set_target(task.relative_pose(tq.State(robot, q)))
    np.testing.assert_allclose(task.compute_jacobian(tq.State(robot, q)), _fd_error_jacobian(task, robot, q),
                               atol=1e-6)


def test_relative_task_keeps_relative_pose_while_both_hands_move():
    robot = tq.load_robot("dual_lwr")
    state = tq.State(robot, robot.q_home)
    left = tq.PositionTask("left_ee", gain=5.0)
    left.set_target(state.frame_position("left_ee") + [0.0, 0.0, 0.1])
    hold = tq.RelativeFrameTask("left_ee", "right_ee", gain=5.0)
    start = hold.relative_pose(state)
    q = robot.q_home.copy()
    for _ in range(100):
        sol = tq.solve(state, [hold, left], method="nullspace")
        q = robot.integrate(q, sol.qdot, 0.01)
        state.update(q)
    moved = state.frame_position("left_ee")[2] - tq.State(robot, robot.q_home).frame_position("left_ee")[2]
    assert moved > 0.05
    assert np.linalg.norm(pin.log6(start.actInv(hold.relative_pose(state))).vector) < 1e-3


def test_controller_is_feedforward_plus_gain_times_error():
    """ẋ = ẋ_d + K e (eq. 4, 12, 13) with a per-axis gain."""
    robot = tq.load_robot("planar5")
    state = tq.State(robot, robot.q_home)
    task = tq.PositionTask("ee", gain=[2.0, 3.0], axes="xy")
    target = state.frame_position("ee") + [0.1, -0.2, 0.0]
    task.set_target(target, velocity=[0.05, 0.01])
    terms = task.evaluate(state)
    assert terms.jacobian.shape == (2, robot.nv)
    np.testing.assert_allclose(terms.velocity, [0.05 + 2.0 * 0.1, 0.01 + 3.0 * -0.2])


def test_zero_velocity_at_the_target():
    robot = tq.load_robot("lwr")
    state = tq.State(robot, robot.q_home)
    ee = tq.FrameTask("ee")
    ee.set_target_from(state)
    posture = tq.PostureTask(robot.q_home)
    for method in ("dls", "nullspace", "pwdls", "wqp", "hqp"):
        np.testing.assert_allclose(tq.solve(state, [ee, posture], method=method).qdot, 0.0, atol=1e-12)


def test_error_strictly_decreases_in_closed_loop():
    robot = tq.load_robot("lwr")
    state = tq.State(robot, robot.q_home)
    ee = tq.FrameTask("ee", gain=5.0)
    target = state.frame_pose("ee")
    target.translation += [0.05, 0.1, -0.05]
    target.rotation = target.rotation @ pin.exp3(np.array([0.0, 0.2, 0.1]))
    ee.set_target(target)
    q, errors = robot.q_home.copy(), []
    for _ in range(50):
        errors.append(np.linalg.norm(ee.compute_error(state)))
        q = robot.integrate(q, tq.solve(state, [ee], method="dls").qdot, 0.01)
        state.update(q)
    assert all(b < a for a, b in itertools.pairwise(errors))
    assert errors[-1] < 0.1 * errors[0]


def test_posture_and_joint_tasks():
    robot = tq.load_robot("lwr")
    state = tq.State(robot, robot.q_home)
    target = robot.q_home + 0.1
    posture = tq.PostureTask(target, gain=2.0)
    np.testing.assert_allclose(posture.evaluate(state).velocity, 0.2)
    joint = tq.JointTask(["lwr_joint_2", "lwr_joint_4"], [0.0, 1.0], gain=1.0)
    t = joint.evaluate(state)
    assert t.jacobian.shape == (2, 7) and t.jacobian[0, 1] == 1 and t.jacobian[1, 3] == 1
    np.testing.assert_allclose(t.error, [0.0 - robot.q_home[1], 1.0 - robot.q_home[3]])


def test_gradient_task_climbs_its_criterion():
    """Eq. 8: φ̇ = K_p ∇p; following it increases p (joint-limit distance and manipulability)."""
    robot = tq.load_robot("lwr")
    q0 = robot.q_home + np.array([1.0, 0.5, -1.0, 0.3, 1.2, -0.5, 1.0])
    for criterion in ("joint_limits", "manipulability"):
        task = tq.GradientTask(criterion, gain=1.0)
        state = tq.State(robot, q0)
        value0, grad = task.criterion(state)
        fd = []
        for i in range(robot.nv):
            dq = np.zeros(robot.nv)
            dq[i] = 1e-5
            fd.append((task.criterion(tq.State(robot, q0 + dq))[0] - task.criterion(tq.State(robot, q0 - dq))[0])
                      / 2e-5)
        np.testing.assert_allclose(grad, fd, atol=1e-5)
        qdot = tq.solve(state, [task], method="pinv").qdot
        assert task.criterion(tq.State(robot, q0 + 0.05 * qdot))[0] > value0


def test_avoidance_task_rows_follow_eq_14_to_20():
    robot = tq.load_robot("planar5")
    scene = tq.Scene([tq.Sphere(0.2, [0.9, 0.6, 0.0], name="ball"), tq.Sphere(0.1, [0.2, 0.5, 0.0], name="b2")])
    state = tq.State(robot, robot.q_home, scene)
    avoid = tq.AvoidanceTask(d_m=0.2, d_i=0.4, v_o=0.3, d_b=0.05)
    t = avoid.evaluate(state)
    cs = state.critical_set(0.4)
    assert t.jacobian.shape == (len(cs), robot.nv) and len(cs) > 1
    np.testing.assert_allclose(t.jacobian, cs.jacobian_1d)
    np.testing.assert_allclose(t.velocity, alpha_v(cs.distance, 0.2) * 0.3)
    np.testing.assert_allclose(t.alpha_h, alpha_h(cs.distance, 0.2, 0.4))
    assert abs(t.obstacle_weights.sum() - 1.0) < 1e-12
    assert not avoid.halts(state)
    avoid.d_b = 10.0
    assert avoid.halts(state) and tq.solve(state, [avoid], method="pinv").halted
    full = tq.AvoidanceTask(d_m=0.2, d_i=0.4, mode="3d").evaluate(state)
    assert full.jacobian.shape == (3 * len(cs), robot.nv)


def test_avoidance_kernel_equals_the_paper_gain_functions():
    """The compiled per-point quantities equal alpha_v (16), alpha_h (18, with d_h) and obstacle_weights (20)
    computed by the validated public functions, penetration and points beyond d_i included."""
    from taskqp.methods import ALPHA_V_MIN_DISTANCE, obstacle_weights
    from taskqp.tasks import _avoidance_kernel as kernel

    rng = np.random.default_rng(8)
    for k in (1, 3, 12):
        d = rng.uniform(-0.05, 0.6, k)
        normal = rng.normal(size=(k, 3))
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        velocity = rng.normal(0.0, 0.3, (k, 3))
        out = kernel.avoidance_terms(d, normal, velocity, 0.2, 0.1, 0.4, 0.3, True, 2.0, ALPHA_V_MIN_DISTANCE, 1.0)
        approach = np.maximum(np.einsum("ki,ki->k", normal, velocity), 0.0)
        expected = np.minimum(alpha_v(d, 0.2) * 0.3, 1.0) + approach  # the ceiling max_speed = 1 m/s
        np.testing.assert_allclose(out[:, kernel.SPEED], expected, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(out[:, kernel.ERROR], np.maximum(0.2 - d, 0.0), atol=0)
        np.testing.assert_allclose(out[:, kernel.ALPHA_H], alpha_h(d, 0.1, 0.4), rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(out[:, kernel.OBSTACLE_WEIGHT], obstacle_weights(d, 0.4), rtol=1e-14)
        np.testing.assert_allclose(out[:, kernel.ROW_WEIGHT], 2.0 * alpha_h(d, 0.1, 0.4), rtol=1e-14, atol=1e-15)
    beyond = np.array([0.5, 0.7])  # no slack anywhere: equal weights
    out = kernel.avoidance_terms(beyond, np.eye(3)[:2], np.zeros((2, 3)), 0.2, 0.2, 0.4, 0.3, True, 1.0, 1e-3, 1.0)
    np.testing.assert_array_equal(out[:, kernel.OBSTACLE_WEIGHT], obstacle_weights(beyond, 0.4))


def test_moving_obstacle_raises_the_avoiding_speed():
    robot = tq.load_robot("planar5")
    ball = tq.Sphere(0.2, [0.9, 0.6, 0.0], name="ball")
    state = tq.State(robot, robot.q_home, tq.Scene([ball]))
    avoid = tq.AvoidanceTask(d_m=0.2, d_i=0.5)
    still = avoid.evaluate(state).velocity
    cp = state.critical_points(0.5)[0]
    ball.velocity = 0.3 * cp.normal  # towards the robot
    state.update(robot.q_home)
    assert avoid.evaluate(state).velocity[0] > still[0] + 0.25


def test_status_lines_are_readable():
    robot = tq.load_robot("planar5")
    state = tq.State(robot, robot.q_home, tq.Scene([tq.Sphere(0.2, [1.0, 0.5, 0.0], name="ball")]))
    ee = tq.PositionTask("ee", axes="xy", weight=2.0)
    ee.set_target([1.0, 0.0, 0.0])
    line = ee.status(state)
    assert "position:ee" in line and " m " in line and "weight 2" in line
    assert "min d" in tq.AvoidanceTask().status(state)


# -- bad input ---------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("make", [lambda: tq.FrameTask("ee", gain=-1.0), lambda: tq.FrameTask("ee", weight=0.0),
                                  lambda: tq.FrameTask("ee", weight=np.nan), lambda: tq.PostureTask([0, np.nan]),
                                  lambda: tq.PositionTask("ee", axes="xq"), lambda: tq.AvoidanceTask(0.4, 0.2),
                                  lambda: tq.FrameTask("ee", gain=[1.0, -2.0])])
def test_bad_task_parameters(make):
    with pytest.raises(tq.InvalidInputError):
        make()


def test_task_on_a_missing_frame_lists_frames():
    state = tq.State(tq.load_robot("planar3"))
    with pytest.raises(tq.UnknownNameError, match="ee"):
        tq.PositionTask("tool0").evaluate(state)


def test_posture_of_the_wrong_size():
    state = tq.State(tq.load_robot("planar3"))
    with pytest.raises(tq.ShapeError, match=r"expected shape \(3,\), received \(5,\)"):
        tq.PostureTask(np.zeros(5)).evaluate(state)


def test_gain_of_the_wrong_size():
    state = tq.State(tq.load_robot("planar3"))
    with pytest.raises(tq.ShapeError):
        tq.PositionTask("ee", gain=[1.0, 2.0, 3.0], axes="xy").evaluate(state)


def test_frame_error_with_targets_assigned_by_hand():
    """target_position / target_rotation assigned as lists are validated and used (the compiled error reads
    float arrays); a wrong shape is a ShapeError with expected and received, raised by the assignment."""
    robot = tq.load_robot("lwr")
    state = tq.State(robot, robot.q_home)
    pose = state.frame_pose("ee")
    ee = tq.FrameTask("ee")
    ee.target_position = (pose.translation + [0.1, 0.0, 0.0]).tolist()
    ee.target_rotation = pose.rotation.tolist()
    np.testing.assert_allclose(ee.compute_error(state), [0.1, 0, 0, 0, 0, 0], atol=1e-12)
    turn = pin.exp3(np.array([0.0, 0.0, 0.3]))
    ee.target_rotation = turn @ pose.rotation
    np.testing.assert_allclose(ee.compute_error(state)[3:], pin.log3(turn), atol=1e-12)
    with pytest.raises(tq.ShapeError, match="expected"):  # checked on write
        ee.target_position = [1.0, 2.0]
