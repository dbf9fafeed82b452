"""The cached solve plans of "wqp" and "hqp" (``taskqp.solvers.plan``) give what the general path gives.

Each test solves the same problem twice at the same state: through ``tq.solve`` (which takes the State's cached
plan) and through the general path (the plan switched off), and compares q̇ (to solver precision), the status,
the binding rows, the lazily computed residuals, ``info`` and ``task.last_error``: at random states and targets,
with and without joint/velocity limits and collision rows, with binding bounds (the solver call of the plan),
with custom Task subclasses (evaluated through ``task.evaluate``), after changing the stack, the constraints,
targets, gains and weights between calls, and with infeasible hard constraints (reported by the general path).
"""

from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin
import pytest

import taskqp as tq
from taskqp.constraints import Constraint, ConstraintRows, StepContext
from taskqp.solvers import plan as plan_module

TOL = 1e-9


@functools.cache
def robot(name: str = "lwr") -> tq.Robot:
    return tq.load_robot(name)


def general(state: tq.State, stack: list, method: str, **kwargs: object) -> tq.Solution:
    """``tq.solve`` through the general path only (the State's plans are kept for the next fast call)."""
    original = plan_module.solve_cached
    plan_module.solve_cached = lambda *a, **k: None  # type: ignore[assignment]
    try:
        return tq.solve(state, stack, method, **kwargs)  # type: ignore[arg-type]
    finally:
        plan_module.solve_cached = original  # type: ignore[assignment]


def used_plan(state: tq.State, method: str) -> bool:
    """Whether the State holds a supported plan for ``method`` (the default backend)."""
    plans = state.__dict__.get("_solve_plans", {})
    plan = plans.get((method, "daqp"))
    return plan is not None and plan.supported


def compare(state: tq.State, stack: list, method: str, tasks: list[tq.Task] | None = None,
            **kwargs: object) -> tuple[tq.Solution, tq.Solution]:
    """Solve fast then general; assert the two Solutions agree (q̇, status, active, residuals, info, errors)."""
    fast = tq.solve(state, stack, method, **kwargs)  # type: ignore[arg-type]
    errors = [None if t.last_error is None else t.last_error.copy() for t in tasks or []]
    ref = general(state, stack, method, **kwargs)
    assert fast.status == ref.status
    scale = max(1.0, float(np.abs(ref.qdot).max()))
    assert np.abs(fast.qdot - ref.qdot).max() <= TOL * scale, (fast.qdot, ref.qdot)
    assert sorted(fast.active) == sorted(ref.active)
    assert fast.residuals.keys() == ref.residuals.keys()
    for name, value in ref.residuals.items():
        assert fast.residuals[name] == pytest.approx(value, rel=1e-7, abs=1e-9), name
    assert fast.info.keys() == ref.info.keys()
    if "paths" in ref.info:
        assert fast.info["paths"] == ref.info["paths"]
        assert np.allclose(fast.info["level_residuals"], ref.info["level_residuals"], rtol=1e-6, atol=1e-9)
    for task, before in zip(tasks or [], errors, strict=True):
        assert before is not None and np.allclose(before, task.last_error, atol=1e-12), task.name
    assert fast.halted == ref.halted
    return fast, ref


def random_target(state: tq.State, rng: np.random.Generator, frame: str = "ee") -> pin.SE3:
    """A pose up to 0.2 m and 0.5 rad from the frame's current pose."""
    pose = state.frame_pose(frame)
    turn = pin.exp3(rng.uniform(-0.5, 0.5, 3))
    return pin.SE3(turn @ pose.rotation, pose.translation + rng.uniform(-0.2, 0.2, 3))


def spheres_scene(state: tq.State, rng: np.random.Generator, count: int = 6) -> tq.Scene:
    """Spheres 0.2–0.35 m from random points of the arm (some within the influence distance)."""
    points = [state.frame_position(f) for f in ("ee",)] + [state.data.oMi[j].translation.copy()
                                                            for j in range(2, state.model.njoints)]
    spheres = []
    for i in range(count):
        p = points[rng.integers(len(points))]
        direction = rng.normal(size=3)
        spheres.append(tq.Sphere(0.05, p + rng.uniform(0.2, 0.35) * direction / np.linalg.norm(direction),
                                 name=f"s{i}"))
    return tq.Scene(spheres)


@pytest.mark.parametrize("collision", [False, True])
@pytest.mark.parametrize("limits", [False, True])
def test_wqp_plan_equals_general_path_at_random_states(limits: bool, collision: bool) -> None:
    """Pose + posture "wqp" at 15 random states and targets: same q̇, status, active rows, residuals."""
    r = robot()
    rng = np.random.default_rng(1)
    for _ in range(15):
        state = tq.State(r, r.random_configuration(rng, margin=0.2))
        if collision:
            state = tq.State(r, state.q, spheres_scene(state, rng))
        ee = tq.FrameTask("ee", gain=10.0)
        ee.set_target(random_target(state, rng), rng.normal(size=6) * 0.1)
        posture = tq.PostureTask(r.q_home, gain=1.0, weight=1e-2)
        constraints: list[Constraint] = [tq.JointLimits(0.5), tq.VelocityLimits()] if limits else []
        if collision:
            constraints.append(tq.CollisionConstraint(0.05, 0.3, 0.5))
        for _ in range(2):  # the second call revalidates the plan built by the first
            compare(state, [[ee, posture]], "wqp", [ee, posture], constraints=constraints, dt=0.01)
        assert used_plan(state, "wqp")


def test_dls_plan_equals_general_path_and_small_damping_keeps_the_svd() -> None:
    """"dls" with λ ≥ 1e-3 takes the plan's normal equations and equals the general path's (also on a planar
    arm with axes="xy" and several weighted levels); λ < 1e-3 and constraints leave the plan alone."""
    rng = np.random.default_rng(5)
    for name, axes in (("lwr", None), ("planar5", "xy")):
        r = robot(name)
        for _ in range(10):
            state = tq.State(r, r.random_configuration(rng, margin=0.2))
            ee = tq.FrameTask("ee", gain=10.0, axes=axes)
            pose = random_target(state, rng)
            ee.set_target(pose.translation if axes else pose)
            posture = tq.PostureTask(r.q_home, gain=1.0, weight=1e-2)
            for damping in (None, 1e-3, 0.05):  # the exact form (robust=False): the robust one takes the SVD
                compare(state, [[ee], [posture]], "dls", [ee, posture], damping=damping, robust=False)
            assert used_plan(state, "dls")
    state.__dict__.pop("_solve_plans")
    tq.solve(state, [ee, posture], "dls", damping=1e-4, robust=False)
    assert not used_plan(state, "dls")
    with pytest.raises(tq.UnsupportedStackError):
        tq.solve(state, [ee, posture], "dls", constraints=[tq.JointLimits()])


@pytest.mark.parametrize("limits", [False, True])
def test_hqp_plan_equals_general_path_at_random_states(limits: bool) -> None:
    """3 levels position > orientation > posture, and 2 levels [ee] > [posture]: same q̇, paths, residuals."""
    r = robot()
    rng = np.random.default_rng(2)
    for _ in range(15):
        state = tq.State(r, r.random_configuration(rng, margin=0.2))
        target = random_target(state, rng)
        position = tq.PositionTask("ee", gain=10.0)
        position.set_target(target.translation, rng.normal(size=3) * 0.1)
        orientation = tq.OrientationTask("ee", gain=10.0)
        orientation.set_target(target.rotation)
        posture = tq.PostureTask(r.q_home, gain=1.0, weight=1e-2)
        ee = tq.FrameTask("ee", gain=10.0)
        ee.set_target(target)
        constraints = [tq.JointLimits(0.5), tq.VelocityLimits()] if limits else []
        for stack, tasks in (([position, orientation, posture], [position, orientation, posture]),
                             ([ee, posture], [ee, posture])):
            compare(state, stack, "hqp", tasks, constraints=constraints, dt=0.01)
        assert used_plan(state, "hqp")


@pytest.mark.parametrize("method", ["wqp", "hqp"])
def test_binding_bounds_take_the_solver_and_agree(method: str) -> None:
    """Tight velocity limits bind (the plan's solver call): q̇ and the binding rows equal the general path's."""
    r = robot()
    rng = np.random.default_rng(3)
    hits = 0
    for _ in range(10):
        state = tq.State(r, r.random_configuration(rng, margin=0.2))
        ee = tq.FrameTask("ee", gain=10.0)
        ee.set_target(random_target(state, rng))
        posture = tq.PostureTask(r.q_home, weight=1e-2)
        stack = [[ee, posture]] if method == "wqp" else [ee, posture]
        fast, _ = compare(state, stack, method, [ee, posture], constraints=[tq.VelocityLimits(scale=0.05)])
        hits += bool(fast.active)
    assert hits >= 5  # the limits really bind


@pytest.mark.parametrize("method", ["wqp", "hqp"])
def test_collision_rows_agree_along_a_closed_loop(method: str) -> None:
    """A 60-step loop reaching past spheres: each step's fast q̇ equals the general q̇ at the same state."""
    r = robot()
    rng = np.random.default_rng(4)
    state = tq.State(r, r.q_home)
    state = tq.State(r, r.q_home, spheres_scene(state, rng, 8))
    ee = tq.FrameTask("ee", gain=10.0)
    goal = random_target(state, rng)
    ee.set_target(goal)
    posture = tq.PostureTask(r.q_home, weight=1e-2)
    constraints = [tq.JointLimits(0.5), tq.VelocityLimits(), tq.CollisionConstraint(0.05, 0.3, 0.5)]
    stack = [[ee, posture]] if method == "wqp" else [ee, posture]
    q = r.q_home.copy()
    for _ in range(60):
        state.update(q)
        fast, _ = compare(state, stack, method, [ee, posture], constraints=constraints, dt=0.01)
        q = r.integrate(q, fast.qdot, 0.01)
    assert used_plan(state, method)


class Custom(tq.Task):
    """A user task: the first two joints follow 0.3 rad (a Jacobian the plan does not know)."""

    def compute_jacobian(self, state: tq.State) -> np.ndarray:
        J = np.zeros((2, state.robot.nv))
        J[0, 0] = J[1, 1] = 1.0
        return J

    def compute_error(self, state: tq.State) -> np.ndarray:
        return 0.3 - state.q[:2]


class ShiftedFrame(tq.FrameTask):
    """A FrameTask subclass with its own error: must not be filled as a plain FrameTask."""

    def compute_error(self, state: tq.State) -> np.ndarray:
        return super().compute_error(state) + 0.01


@pytest.mark.parametrize("method", ["wqp", "hqp"])
def test_custom_task_subclasses_fall_back_to_evaluate(method: str) -> None:
    """A Task subclass and a FrameTask subclass are evaluated through ``evaluate``: results equal the general path."""
    r = robot()
    rng = np.random.default_rng(5)
    state = tq.State(r, r.random_configuration(rng, margin=0.3))
    ee = ShiftedFrame("ee", gain=5.0)
    ee.set_target(random_target(state, rng))
    custom = Custom("custom", gain=2.0, weight=0.5)
    posture = tq.PostureTask(r.q_home, weight=1e-2)
    stack = [[ee, custom, posture]] if method == "wqp" else [ee, custom, posture]
    fast, _ = compare(state, stack, method, [ee, custom, posture], constraints=[tq.JointLimits(), tq.VelocityLimits()])
    assert set(fast.residuals) == {ee.name, "custom", "posture"}
    assert used_plan(state, method)


@pytest.mark.parametrize("method", ["wqp", "hqp"])
def test_plan_follows_changes_of_stack_constraints_targets_weights(method: str) -> None:
    """Between calls: new targets, gains, weights, an added task, a removed constraint, a joint task: each call
    equals the general path (the plan is revalidated or rebuilt)."""
    r = robot()
    rng = np.random.default_rng(6)
    state = tq.State(r, r.random_configuration(rng, margin=0.3))
    ee = tq.FrameTask("ee", gain=10.0)
    posture = tq.PostureTask(r.q_home, weight=1e-2)
    joints = tq.JointTask([r.joint_names[1], r.joint_names[3]], np.array([0.2, -0.4]), gain=3.0, weight=0.3)
    constraints = [tq.JointLimits(0.5), tq.VelocityLimits()]
    level = [ee, posture]
    stack = [level] if method == "wqp" else level

    def check() -> None:
        compare(state, stack, method, constraints=constraints, dt=0.01)

    ee.set_target(random_target(state, rng))
    check()
    ee.set_target(random_target(state, rng), rng.normal(size=6) * 0.2)
    ee.gain = np.array([5.0, 6.0, 7.0, 8.0, 9.0, 10.0])
    check()
    ee.weight, posture.weight = 2.0, 0.1
    ee.max_feedback = 0.05
    check()
    level.append(joints)  # mutated in place: the plan must notice
    check()
    posture.set_target(r.random_configuration(rng, margin=0.3), rng.normal(size=r.nv) * 0.1)
    check()
    constraints = constraints[1:]
    check()
    state.update(r.random_configuration(rng, margin=0.3))
    check()
    plans = state.__dict__["_solve_plans"]
    assert any(joints in level for level in plans[(method, "daqp")].levels)  # rebuilt with the added task


class Contradiction(Constraint):
    """Two rows on the first joint velocity: q̇_0 ≥ 1 and q̇_0 ≤ −1 (rad/s), never satisfiable."""

    name = "contradiction"

    def rows(self, state: tq.State, context: StepContext) -> ConstraintRows:
        G = np.zeros((2, state.robot.nv))
        G[:, 0] = 1.0
        return ConstraintRows(G, np.array([1.0, -np.inf]), np.array([np.inf, -1.0]), ["up", "down"])


@pytest.mark.parametrize("method", ["wqp", "hqp"])
def test_infeasible_hard_constraints_are_still_reported(method: str) -> None:
    """Contradictory hard rows: status "infeasible" with info["level"] and the rows, as the general path."""
    r = robot()
    state = tq.State(r, r.q_home)
    ee = tq.FrameTask("ee")
    posture = tq.PostureTask(r.q_home, weight=1e-2)
    stack = [[ee, posture]] if method == "wqp" else [ee, posture]
    constraints = [tq.VelocityLimits(), Contradiction()]
    for _ in range(2):
        sol = tq.solve(state, stack, method, constraints=constraints)
        ref = general(state, stack, method, constraints=constraints)
        assert sol.status == ref.status == "infeasible"
        assert "level" in sol.info and sol.info["level"] == ref.info["level"]
        assert sorted(sol.info["rows"]) == sorted(ref.info["rows"]) and set(sol.info["rows"]) >= {"up", "down"}
        assert np.array_equal(sol.qdot, ref.qdot)


@pytest.mark.parametrize("method", ["hqp", "wqp"])
def test_inequality_avoidance_in_the_plan_equals_the_general_path(method: str) -> None:
    """Inequality AvoidanceTasks (soft rows with slacks in "hqp", hard rows in "wqp"): the plan gives the
    general path's q̇, binding rows and residuals along a closed loop towards spheres on the tool's way, with
    the inequality task at the top, in the middle and beside an equality task; the equality form too.

    λ = 0.05 (as the scenarios use): with λ = 1e-3 and six joints at their bounds, the direction left to a level
    has a curvature of λ² only, and rounding alone (a different summation order) moves q̇ by ~1e-3 there."""
    r = robot()
    rng = np.random.default_rng(9)
    start = tq.State(r, r.q_home)
    tool = start.frame_position("ee")
    scene = tq.Scene([tq.Sphere(0.05, tool + [0.0, 0.12, 0.0], name="ball"),
                      tq.Sphere(0.08, tool + [0.1, -0.1, -0.15], name="ball2")])
    limits = [tq.JointLimits(), tq.VelocityLimits()]
    for variant in range(3):
        state = tq.State(r, r.q_home + rng.normal(0.0, 0.05, r.nq), scene)
        avoid = tq.AvoidanceTask(d_m=0.2, d_i=0.4, inequality=True)
        ee = tq.FrameTask("ee")
        ee.set_target(pin.SE3(start.frame_pose("ee").rotation, tool + [0.0, 0.3, 0.0]))
        posture = tq.PostureTask(r.q_home, weight=1e-2)
        if method == "wqp":
            stack: list = [[ee, posture, avoid]]
        else:
            stack = [[avoid, ee, posture], [ee, avoid, posture], [avoid, [ee, tq.AvoidanceTask(0.1, 0.3)],
                                                               posture]][variant]
        tasks = [t for item in stack for t in (item if isinstance(item, list) else [item])]
        for _ in range(25):
            fast, _ = compare(state, stack, method, tasks, constraints=limits, dt=0.01, damping=0.05)
            assert used_plan(state, method)
            state.update(r.integrate(state.q, fast.qdot, 0.01))
    avoid.inequality = False  # the same task as an equality task
    compare(state, stack, method, tasks, constraints=limits, dt=0.01, damping=0.05)


def test_rotation_log_kernel_equals_pinocchio_log3():
    """The plan's log3(R_d Rᵀ) (quaternion form) equals pinocchio's log3 for random rotations, near the
    identity and near a half turn."""
    from taskqp.tasks import _frame_kernel as asm

    rng = np.random.default_rng(21)
    out = np.empty(3)
    for angle, tol in [(None, 1e-12), (1e-9, 1e-15), (1e-4, 1e-14), (np.pi - 1e-3, 1e-9), (np.pi - 1e-7, 1e-6)]:
        for _ in range(50):
            R = pin.exp3(rng.normal(size=3))
            axis = rng.normal(size=3)
            step = pin.exp3(axis / np.linalg.norm(axis) * angle) if angle is not None else pin.exp3(rng.normal(size=3))
            Rd = step @ R
            placement = np.concatenate([R.ravel(order="F"), np.zeros(3)])
            asm.rotation_log(Rd, placement, out, 0)
            np.testing.assert_allclose(out, pin.log3(Rd @ R.T), atol=tol, rtol=0)
