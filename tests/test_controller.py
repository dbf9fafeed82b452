"""tq.Controller: the fused "wqp" step gives tq.solve's answer, raises on bad input and falls back when it cannot
fuse. The QP is strictly convex (damping λ > 0, a posture task), so its minimiser is unique and is compared
directly."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pinocchio as pin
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
    """Acceleration limits are not fused: every step is tq.solve's, the first one says so in info["fused"]."""
    scene = tq.Scene([tq.Sphere(0.1, position=[0.45, 0.0, 0.6], name="ball")])
    ee = tq.FrameTask("ee")
    ee.set_target(np.array([0.5, 0.1, 0.5]))
    stack = [[ee, tq.PostureTask(lwr.q_home, weight=1e-2)]]
    constraints = [tq.VelocityLimits(), tq.AccelerationLimits(), tq.CollisionConstraint(d_s=0.05, d_i=0.3)]
    controller = tq.Controller(lwr, stack, constraints, dt=DT, scene=scene)
    assert not controller.fused and "AccelerationLimits" in controller.fell_back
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


# -- parameters pushed, not pulled: every change after a first step gives a fresh Controller's answer -----------
def _change_cases():
    """(name, change(robot, tasks, constraints)) for every parameter the fused step holds a copy of."""
    def frame_pose(tasks):
        return tq.State(tasks["robot"], tasks["robot"].q_home).frame_pose("ee")

    def push_joint(t):
        t["joint"].joints.append(t["robot"].joint_names[5])  # in place: the list is read again
        t["joint"].targets = np.array([0.3, -0.2, 0.5])

    return {
        "ee.gain": lambda t: setattr(t["ee"], "gain", 3.0),
        "ee.gain per row": lambda t: setattr(t["ee"], "gain", np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])),
        "ee.weight": lambda t: setattr(t["ee"], "weight", 4.0),
        "ee.max_feedback": lambda t: setattr(t["ee"], "max_feedback", 0.05),
        "ee.frame": lambda t: setattr(t["ee"], "frame", "lwr_link_5"),
        "ee.set_target(SE3)": lambda t: t["ee"].set_target(pin.SE3(pin.exp3(np.array([0.2, -0.1, 0.3])),
                                                                    np.array([0.4, -0.3, 0.7]))),
        "ee.set_target(SE3, twist)": lambda t: t["ee"].set_target(frame_pose(t), np.arange(6.0) * 0.1),
        "ee.set_target(position)": lambda t: t["ee"].set_target(np.array([0.3, 0.3, 0.6])),
        "ee.set_target(4x4)": lambda t: t["ee"].set_target(frame_pose(t).homogeneous.tolist()),
        "ee.target_position": lambda t: setattr(t["ee"], "target_position", [0.2, -0.4, 0.5]),
        "ee.target_rotation": lambda t: setattr(t["ee"], "target_rotation", pin.exp3(np.array([0.0, 0.5, 0.0]))),
        "ee.target_velocity": lambda t: setattr(t["ee"], "target_velocity", np.full(6, 0.2)),
        "posture.target": lambda t: setattr(t["posture"], "target", t["robot"].q_home + 0.3),
        "posture.set_target": lambda t: t["posture"].set_target(t["robot"].q_home - 0.2, np.full(7, 0.1)),
        "posture.target_velocity": lambda t: setattr(t["posture"], "target_velocity", np.full(7, -0.3)),
        "posture.gain": lambda t: setattr(t["posture"], "gain", np.linspace(0.5, 3.0, 7)),
        "posture.weight": lambda t: setattr(t["posture"], "weight", 0.5),
        "joint.targets": lambda t: setattr(t["joint"], "targets", [1.0, -1.0]),
        "joint.joints": lambda t: setattr(t["joint"], "joints", [t["robot"].joint_names[0], t["robot"].joint_names[6]]),
        "joint.joints in place": push_joint,
        "JointLimits.gain": lambda t: setattr(t["limits"], "gain", 0.05),
        "JointLimits.a_max": lambda t: setattr(t["limits"], "a_max", 0.5),
        "VelocityLimits.scale": lambda t: setattr(t["speeds"], "scale", 0.05),
        "VelocityLimits.v_max": lambda t: setattr(t["speeds"], "v_max", np.full(7, 0.1)),
        "robot.v_max": lambda t: setattr(t["robot"], "v_max", t["robot"].v_max * 0.05),
        "robot.a_max": lambda t: setattr(t["robot"], "a_max", 0.5),
        "robot position limits": lambda t: t["robot"].set_position_limits(t["q"] - 1e-3, t["q"] + 2e-3),
        "robot.q_max": lambda t: setattr(t["robot"], "q_max", t["q"] + 1e-3),
    }


@pytest.mark.parametrize("change", list(_change_cases()))
def test_a_parameter_changed_after_a_step_gives_a_fresh_controllers_answer(change):
    """The fused step copies a task's or constraint's parameters only when its version moves: after each
    change, q̇ equals (bit for bit: the same arithmetic) that of a Controller built after the change, and differs
    from the answer before it (the change was seen)."""
    robot = tq.load_robot("lwr")  # its own: some cases change the robot's limits
    q = robot.q_home + np.linspace(-0.3, 0.3, robot.nv)
    robot.set_position_limits(q - 5e-3, q + 5e-3)  # every position bound binds (|q̇| ≤ 0.25 rad/s)
    ee = tq.FrameTask("ee", gain=10.0)
    ee.set_target(tq.State(robot, q).frame_pose("ee"), np.full(6, 0.05))
    ee.set_target(pin.SE3(ee.target_rotation, ee.target_position + np.array([0.05, -0.02, 0.03])), np.full(6, 0.05))
    posture = tq.PostureTask(robot.q_home, gain=1.0, weight=1e-2)
    joint = tq.JointTask([robot.joint_names[1], robot.joint_names[3]], [0.3, -0.2], gain=2.0, weight=0.1)
    # the gain acts without braking; the robot's a_max acts when the constraint has none
    limits = tq.JointLimits(0.5, a_max=None if change == "robot.a_max" else np.inf)
    speeds = tq.VelocityLimits()
    t = {"robot": robot, "ee": ee, "posture": posture, "joint": joint, "limits": limits, "speeds": speeds, "q": q}
    stack, constraints = [[ee, posture, joint]], [limits, speeds]
    controller = tq.Controller(robot, stack, constraints, dt=DT)
    assert controller.fused
    before = controller.step(q)
    _change_cases()[change](t)
    after = controller.step(q)
    fresh = tq.Controller(robot, stack, constraints, dt=DT).step(q)
    assert np.array_equal(after, fresh)
    assert np.abs(after - before).max() > 1e-9
    expected = tq.solve(tq.State(robot, q), stack, "wqp", constraints, dt=DT).qdot
    assert np.abs(after - expected).max() <= 1e-12


def test_stored_parameters_are_read_only(lwr):
    """Writing into a stored parameter array would go past the version counter: numpy refuses it."""
    ee = tq.FrameTask("ee")
    ee.set_target(pin.SE3.Identity(), np.zeros(6))
    posture = tq.PostureTask(lwr.q_home)
    posture.target_velocity = np.zeros(lwr.nv)
    joint = tq.JointTask([lwr.joint_names[0]], [0.1], gain=[2.0])
    arrays = [ee.target_position, ee.target_rotation, ee.target_velocity, posture.target, posture.target_velocity,
              joint.targets, joint.gain, tq.VelocityLimits(np.ones(lwr.nv)).v_max, tq.JointLimits(a_max=[1.0]).a_max]
    for array in arrays:
        with pytest.raises(ValueError, match="read-only"):
            array.reshape(-1)[0] = 1.0


def test_targets_handed_out_keep_their_values(lwr):
    """set_target writes its record in place only while no view of it was read: an array read before a new
    target keeps the old values."""
    ee = tq.FrameTask("ee")
    ee.set_target(pin.SE3(np.eye(3), np.array([0.1, 0.2, 0.3])))
    held = ee.target_position
    ee.set_target(pin.SE3(np.eye(3), np.array([0.4, 0.5, 0.6])), np.ones(6))
    assert held.tolist() == [0.1, 0.2, 0.3]
    assert ee.target_position.tolist() == [0.4, 0.5, 0.6] and ee.target_velocity.tolist() == [1.0] * 6


def test_two_controllers_on_the_same_tasks_both_follow_set_target(lwr):
    """set_target writes into the last attached fused step; the other reads the target when the version moves."""
    ee = tq.FrameTask("ee")
    posture = tq.PostureTask(lwr.q_home, weight=1e-2)
    first = tq.Controller(lwr, [[ee, posture]], [tq.VelocityLimits()], dt=DT)
    second = tq.Controller(lwr, [[ee, posture]], [tq.VelocityLimits()], dt=DT)
    q = lwr.q_home.copy()
    for k in range(3):
        ee.set_target(pin.SE3(np.eye(3), np.array([0.3 + 0.05 * k, 0.1, 0.6])))
        a, b = first.step(q), second.step(q)
        assert np.array_equal(a, b)
        assert np.abs(a - tq.solve(tq.State(lwr, q), [[ee, posture]], "wqp", [tq.VelocityLimits()], dt=DT).qdot
                      ).max() <= 1e-12


@pytest.mark.parametrize("method", ["wqp", "hqp"])
def test_step_integrates_as_robot_integrate(lwr, method):
    """step(q, integrate=True) returns q̇ and q ⊕ q̇ dt, as robot.integrate computes it (to rounding)."""
    ee = tq.FrameTask("ee", gain=10.0)
    ee.set_target(np.array([0.4, 0.2, 0.6]))
    stack = [[ee, tq.PostureTask(lwr.q_home, weight=1e-2)]] if method == "wqp" else [ee, tq.PostureTask(lwr.q_home)]
    controller = tq.Controller(lwr, stack, [tq.JointLimits(), tq.VelocityLimits(scale=0.3)], dt=DT, method=method)
    q = lwr.q_home.copy()
    for _ in range(5):
        qdot, q_next = controller.step(q, integrate=True)
        assert np.abs(q_next - lwr.integrate(q, qdot, DT)).max() <= 1e-15
        assert np.abs(qdot - controller.step(q)).max() <= 1e-12  # hqp: daqp's warm start moves the last digits
        q = q_next


def test_step_integrates_a_robot_with_a_continuous_joint():
    """A joint whose configuration is not a vector space (a continuous joint: nq = 2, nv = 1) is integrated by
    pinocchio (the stack then falls back to tq.solve, which integrates through robot.integrate)."""
    model = pin.Model()
    parent = 0
    for i, joint in enumerate((pin.JointModelRUBZ(),
                               pin.JointModelRY(), pin.JointModelRY())):
        parent = model.addJoint(parent, joint, pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.3 if i else 0.0])), f"j{i}")
        model.appendBodyToJoint(parent, pin.Inertia.Random(), pin.SE3.Identity())
    model.addFrame(pin.Frame("tool", parent, pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.3])), pin.FrameType.OP_FRAME))
    robot = tq.Robot(model, pin.GeometryModel(), end_effectors=["tool"])
    task = tq.PositionTask("tool", gain=5.0)
    task.set_target(np.array([0.2, 0.1, 0.4]))
    controller = tq.Controller(robot, [[task, tq.PostureTask(robot.q_home, weight=1e-2)]], dt=DT)
    q = robot.q_home.copy()
    qdot, q_next = controller.step(q, integrate=True)
    assert np.abs(q_next - robot.integrate(q, qdot, DT)).max() <= 1e-15
    assert abs(np.hypot(q_next[0], q_next[1]) - 1.0) < 1e-12  # (cos θ, sin θ) stays on the circle


def test_position_targets_with_per_axis_velocities_reach_the_kernel(lwr):
    """PositionTask.set_target(p, v) with v per selected axis (the loop's fast path, written in place into the
    task's record and the kernel's parameters): each step is tq.solve's, and the stored velocity is [v; 0]."""
    position = tq.PositionTask("ee", gain=10.0, axes="zx")
    posture = tq.PostureTask(lwr.q_home, weight=1e-2)
    controller = tq.Controller(lwr, [[position, posture]], [tq.VelocityLimits()], dt=DT)
    q = lwr.q_home.copy()
    for k in range(4):
        position.set_target(np.array([0.4, 0.1 * k, 0.6]), np.array([0.2 * k, -0.1]))
        qdot, q_next = controller.step(q, integrate=True)
        expected = tq.solve(tq.State(lwr, q), [[position, posture]], "wqp", [tq.VelocityLimits()], dt=DT)
        assert np.abs(qdot - expected.qdot).max() <= 1e-12
        q = q_next
    np.testing.assert_array_equal(position.target_velocity, [-0.1, 0.0, 0.2 * 3, 0.0, 0.0, 0.0])


@pytest.mark.parametrize("copier", [copy.copy, copy.deepcopy])
def test_a_copied_frame_task_keeps_its_own_target(lwr, copier):
    """A copy of a task whose record is written in place keeps the target it had; each follows its own
    set_target, and the copy does not write into the original's fused step."""
    ee = tq.FrameTask("ee")
    posture = tq.PostureTask(lwr.q_home, weight=1e-2)
    controller = tq.Controller(lwr, [[ee, posture]], dt=DT)
    ee.set_target(pin.SE3(np.eye(3), np.array([0.3, 0.1, 0.6])))
    q = lwr.q_home.copy()
    controller.step(q)  # reads the target: the record is handed out
    ee.set_target(pin.SE3(np.eye(3), np.array([0.3, 0.1, 0.6])))  # a new record, written in place from here on
    twin = copier(ee)
    ee.set_target(pin.SE3(np.eye(3), np.array([0.5, 0.0, 0.4])))
    assert twin.target_position.tolist() == [0.3, 0.1, 0.6]
    twin.set_target(pin.SE3(np.eye(3), np.array([0.2, 0.2, 0.2])))
    assert ee.target_position.tolist() == [0.5, 0.0, 0.4] and twin.target_position.tolist() == [0.2, 0.2, 0.2]
    expected = tq.solve(tq.State(lwr, q), [[ee, posture]], "wqp", dt=DT).qdot
    assert np.abs(controller.step(q) - expected).max() <= 1e-12


def test_a_frame_task_with_its_target_in_the_record_pickles(lwr):
    ee = tq.FrameTask("ee")
    ee.set_target(pin.SE3(np.eye(3), np.array([0.3, 0.1, 0.6])), np.ones(6))
    back = pickle.loads(pickle.dumps(ee))
    assert back.target_position.tolist() == [0.3, 0.1, 0.6] and back.target_velocity.tolist() == [1.0] * 6
