"""tq.Controller: the fused "wqp" step gives tq.solve's answer, raises on bad input and falls back when it cannot
fuse. The QP is strictly convex (damping λ > 0, a posture task), so its minimiser is unique and is compared
directly."""

from __future__ import annotations

import numpy as np
import pytest

import taskqp as tq
from taskqp.solvers._fused_kernels import box_qp

DT = 0.01


@pytest.fixture(scope="module")
def lwr() -> tq.Robot:
    return tq.load_robot("lwr")


def _random_pose_target(state: tq.State, rng: np.random.Generator, far: bool):
    pose = state.frame_pose("ee").copy()
    pose.translation += rng.normal(scale=0.3 if far else 0.02, size=3)
    return pose


def test_fused_wqp_equals_solve_with_bounds_binding_and_not(lwr):
    """Case (a) at random states and targets: the fused q̇ equals tq.solve's to 1e-12, on both fused paths."""
    rng = np.random.default_rng(7)
    ee = tq.FrameTask("ee", gain=10.0)
    posture = tq.PostureTask(lwr.q_home, gain=1.0, weight=1e-2)
    constraints = [tq.JointLimits(0.5), tq.VelocityLimits()]
    controller = tq.Controller(lwr, [[ee, posture]], constraints, dt=DT)
    assert controller.fused
    state = tq.State(lwr, lwr.q_home)
    paths = set()
    for i in range(40):
        q = lwr.random_configuration(rng, margin=0.05)
        state.update(q)
        ee.set_target(_random_pose_target(state, rng, far=i % 2 == 1), velocity=rng.normal(scale=0.1, size=6))
        qdot = controller.step(q)
        sol = tq.solve(state, [[ee, posture]], "wqp", constraints, dt=DT)
        fused = controller.solution()
        paths.add(fused.info["fused"])
        assert np.abs(qdot - sol.qdot).max() <= 1e-12
        assert fused.status == sol.status == "ok"
        assert sorted(fused.active) == sorted(sol.active)
        for name, r in sol.residuals.items():
            assert fused.residuals[name] == pytest.approx(r, rel=1e-9, abs=1e-12)
    assert paths == {"closed_form", "active_set"}  # bounds not binding, and binding


def test_fused_position_orientation_joint_tasks_and_parameter_changes(lwr):
    """PositionTask, OrientationTask (selected axes), JointTask, velocity limits scaled down (binding); a change
    of weight, gain cap, target or limit scale is read on the next step (nothing stale)."""
    rng = np.random.default_rng(3)
    position = tq.PositionTask("ee", gain=5.0, axes="xz")
    orientation = tq.OrientationTask("ee", gain=2.0, weight=0.3)
    joint = tq.JointTask([lwr.joint_names[1], lwr.joint_names[4]], [0.3, -0.2], gain=2.0, weight=0.1)
    posture = tq.PostureTask(lwr.q_home, gain=1.0, weight=1e-3)
    velocity = tq.VelocityLimits(scale=0.2)
    constraints = [velocity, tq.JointLimits(0.8)]
    stack = [[position, orientation, joint, posture]]
    controller = tq.Controller(lwr, stack, constraints, dt=DT, damping=1e-2)
    assert controller.fused
    state = tq.State(lwr, lwr.q_home)
    for i in range(12):
        q = lwr.random_configuration(rng, margin=0.1)
        state.update(q)
        position.set_target(state.frame_pose("ee").translation + rng.normal(scale=0.2, size=3))
        orientation.set_target(tq.State(lwr, lwr.random_configuration(rng)).frame_pose("ee").rotation)
        if i == 6:
            posture.weight, position.max_feedback, velocity.scale = 0.05, 0.1, 0.5
            joint.targets = np.array([-0.1, 0.4])
        qdot = controller.step(q)
        sol = tq.solve(state, stack, "wqp", constraints, damping=1e-2, dt=DT)
        assert np.abs(qdot - sol.qdot).max() <= 1e-12


def test_unset_target_holds_the_current_pose(lwr):
    """A FrameTask without a target holds the pose it first sees: q̇ ≈ 0 at home with the posture at home."""
    ee = tq.FrameTask("ee")
    controller = tq.Controller(lwr, [[ee, tq.PostureTask(lwr.q_home, weight=1e-2)]], [tq.VelocityLimits()], dt=DT)
    assert np.abs(controller.step(lwr.q_home.copy())).max() < 1e-12
    np.testing.assert_allclose(ee.target_position, tq.State(lwr, lwr.q_home).frame_pose("ee").translation)


def test_bad_input_raises(lwr):
    ee = tq.FrameTask("ee")
    controller = tq.Controller(lwr, [[ee, tq.PostureTask(lwr.q_home, weight=1e-2)]], [tq.JointLimits()], dt=DT)
    q = lwr.q_home.copy()
    q[2] = np.nan
    with pytest.raises(tq.TaskqpError):
        controller.step(q)
    with pytest.raises(tq.TaskqpError):
        controller.step(np.zeros(lwr.nq + 1))
    with pytest.raises(tq.InvalidInputError, match="NaN or inf"):  # refused on assignment: the rows stay finite
        ee.target_position = np.array([0.4, np.inf, 0.5])
    with pytest.raises(tq.InvalidInputError, match="NaN or inf"):  # a non-finite q is refused by the step
        controller.step(np.array([np.nan] * lwr.nq))
    with pytest.raises(tq.UnknownNameError):
        tq.Controller(lwr, [ee], method="pinv")
    with pytest.raises(tq.UnknownNameError):
        tq.Controller(lwr, [tq.FrameTask("no_such_frame")]).step(lwr.q_home.copy())


def test_unfusable_stack_falls_back_with_a_one_time_note(lwr):
    """Collision constraints are not fused: every step is tq.solve's, the first one says so in info["fused"]."""
    scene = tq.Scene([tq.Sphere(0.1, position=[0.45, 0.0, 0.6], name="ball")])
    ee = tq.FrameTask("ee")
    ee.set_target(np.array([0.5, 0.1, 0.5]))
    stack = [[ee, tq.PostureTask(lwr.q_home, weight=1e-2)]]
    constraints = [tq.VelocityLimits(), tq.CollisionConstraint(d_s=0.05, d_i=0.3)]
    controller = tq.Controller(lwr, stack, constraints, dt=DT, scene=scene)
    assert not controller.fused and "CollisionConstraint" in controller.fell_back
    q = lwr.q_home.copy()
    qdot = controller.step(q)
    first = controller.solution()
    assert first.info["fused"].startswith("fell back: ")
    expected = tq.solve(tq.State(lwr, q, scene), stack, "wqp", constraints, dt=DT)
    assert np.abs(qdot - expected.qdot).max() <= 1e-12 and first.status == expected.status
    controller.step(q)
    assert "fused" not in controller.solution().info


def test_step_the_kernel_cannot_decide_is_deferred_to_solve(lwr):
    """λ = 0 with rank-deficient rows (a position task alone): that step is tq.solve's minimum-norm answer."""
    task = tq.PositionTask("ee", gain=5.0)
    task.set_target(np.array([0.4, 0.2, 0.6]))
    controller = tq.Controller(lwr, [task], [tq.VelocityLimits()], dt=DT, damping=0.0)
    q = lwr.q_home.copy()
    qdot = controller.step(q)
    assert controller.solution().info["fused"].startswith("deferred: ")
    expected = tq.solve(tq.State(lwr, q), [task], "wqp", [tq.VelocityLimits()], damping=0.0, dt=DT)
    assert np.abs(qdot - expected.qdot).max() <= 1e-12


def test_box_active_set_satisfies_kkt():
    """The box QP solver's answer meets the KKT conditions of min ½xᵀHx + fᵀx, lb ≤ x ≤ ub (random, strictly
    convex): feasible, zero gradient on the free variables, multipliers of the right sign on the bounds."""
    rng = np.random.default_rng(11)
    for _ in range(50):
        n = 7
        A = rng.normal(size=(n + 3, n))
        H = A.T @ A + 1e-3 * np.eye(n)
        f = rng.normal(scale=5.0, size=n)
        lb = -rng.uniform(0.1, 1.0, n)
        ub = rng.uniform(0.1, 1.0, n)
        x = np.linalg.solve(H, -f)
        side = np.zeros(n, dtype=np.int64)
        assert box_qp(H, f, lb, ub, x, side, 4 * n + 8)
        g = H @ x + f
        scale = 1e-10 * (1.0 + np.abs(f).max())
        assert np.all(x >= lb) and np.all(x <= ub)
        assert np.all(np.abs(g[side == 0]) <= scale)
        assert np.all(g[side < 0] >= -scale) and np.all(g[side > 0] <= scale)


def test_fused_hqp_three_levels_equals_solve(lwr):
    """[position] > [orientation] > [posture] with limits: the fused rows through the hierarchy solver give
    tq.solve's "hqp" answer, with the velocity bounds binding on some steps: to 1e-12 where every level is a
    closed form, to 5e-12 where daqp solves levels (its two workspaces are warm-started from different histories,
    which moves the last digits)."""
    rng = np.random.default_rng(5)
    position = tq.PositionTask("ee", gain=10.0)
    orientation = tq.OrientationTask("ee", gain=10.0)
    posture = tq.PostureTask(lwr.q_home, gain=1.0)
    constraints = [tq.JointLimits(0.5), tq.VelocityLimits(scale=0.3)]
    stack = [position, orientation, posture]
    controller = tq.Controller(lwr, stack, constraints, dt=DT, method="hqp")
    assert controller.fused
    state = tq.State(lwr, lwr.q_home)
    bound = 0
    for i in range(16):
        q = lwr.random_configuration(rng, margin=0.05)
        state.update(q)
        position.set_target(state.frame_pose("ee").translation + rng.normal(scale=0.3 if i % 2 else 0.01, size=3))
        orientation.set_target(state.frame_pose("ee").rotation)
        qdot = controller.step(q)
        sol = tq.solve(state, stack, "hqp", constraints, dt=DT)
        assert controller.solution().info["fused"] == "hqp" and sol.status == "ok"
        closed = all(p == "closed_form" for p in sol.info["paths"])
        assert np.abs(qdot - sol.qdot).max() <= (1e-12 if closed else 5e-12)
        bound += bool(sol.active)
    assert bound > 0
