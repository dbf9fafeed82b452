"""The kept problem of a control loop (``tq.solve``'s default) gives what a fresh one gives (``reuse=False``),
and the compiled hierarchy reaches the level residuals of an independent numpy oracle (``hqp_oracle``).

Kept and fresh run the same code; they differ only in the solver's warm start and in the buffers being reused,
so they agree to solver precision where q̇ is unique (λ ≥ 1e-3 and the checks below). Where several q̇ are
optimal to the tolerance (tiny λ with several bounds active) the hierarchy is compared by what is unique: the
lexicographic order of its level residuals and the feasibility of q̇.
"""

from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin
import pytest
from hqp_oracle import Level, solve_hierarchy

import taskqp as tq
from taskqp.constraints import Constraint, ConstraintRows, StepContext
from taskqp.solvers import closed_form as cf
from taskqp.solvers.qp import LinearConstraints, LSQTerm

TOL = 1e-8


@functools.cache
def robot(name: str = "lwr") -> tq.Robot:
    return tq.load_robot(name)


def compare(state: tq.State, stack: list, method: str, tasks: list[tq.Task] | None = None,
            **kwargs: object) -> tuple[tq.Solution, tq.Solution]:
    """Solve with the kept problem, then with a fresh one; assert q̇, status, active rows, residuals, info keys
    and ``task.last_error`` agree."""
    kept = tq.solve(state, stack, method, **kwargs)  # type: ignore[arg-type]
    errors = [None if t.last_error is None else t.last_error.copy() for t in tasks or []]
    fresh = tq.solve(state, stack, method, reuse=False, **kwargs)  # type: ignore[arg-type]
    assert kept.status == fresh.status
    scale = max(1.0, float(np.abs(fresh.qdot).max()))
    assert np.abs(kept.qdot - fresh.qdot).max() <= TOL * scale, (kept.qdot, fresh.qdot)
    assert sorted(kept.active) == sorted(fresh.active)
    assert kept.residuals.keys() == fresh.residuals.keys()
    for name, value in fresh.residuals.items():
        assert kept.residuals[name] == pytest.approx(value, rel=1e-6, abs=1e-8), name
    timing = {"compile_seconds", "first_call"}  # said of whichever call compiled or loaded kernels first
    assert kept.info.keys() - timing == fresh.info.keys() - timing
    for task, before in zip(tasks or [], errors, strict=True):
        assert before is not None and np.allclose(before, task.last_error, atol=1e-12), task.name
    assert kept.halted == fresh.halted
    return kept, fresh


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
def test_wqp_kept_problem_equals_a_fresh_one_at_random_states(limits: bool, collision: bool) -> None:
    """Pose + posture "wqp" at 10 random states and targets: same q̇, status, active rows, residuals."""
    r = robot()
    rng = np.random.default_rng(1)
    for _ in range(10):
        state = tq.State(r, r.random_configuration(rng, margin=0.2))
        if collision:
            state = tq.State(r, state.q, spheres_scene(state, rng))
        ee = tq.FrameTask("ee", gain=10.0)
        ee.set_target(random_target(state, rng), rng.normal(size=6) * 0.1)
        posture = tq.PostureTask(r.q_home, gain=1.0, weight=1e-2)
        constraints: list[Constraint] = [tq.JointLimits(0.5), tq.VelocityLimits()] if limits else []
        if collision:
            constraints.append(tq.CollisionConstraint(0.05, 0.3, 0.5))
        for _ in range(2):  # the second call reuses the problem built by the first
            compare(state, [[ee, posture]], "wqp", [ee, posture], constraints=constraints, dt=0.01)


def test_dls_normal_equations_equal_the_damped_inverse() -> None:
    """"dls" (λ ≥ 1e-3: the normal equations of the problem's rows) equals Jᵀ(JJᵀ + λ²I)⁻¹ẋ built from the
    tasks' own ``evaluate`` (also on a planar arm with axes="xy" and two weighted levels)."""
    rng = np.random.default_rng(5)
    for name, axes in (("lwr", None), ("planar5", "xy")):
        r = robot(name)
        for _ in range(5):
            state = tq.State(r, r.random_configuration(rng, margin=0.2))
            ee = tq.FrameTask("ee", gain=10.0, axes=axes)
            pose = random_target(state, rng)
            ee.set_target(pose.translation if axes else pose)
            posture = tq.PostureTask(r.q_home, gain=1.0, weight=1e-2)
            for damping in (1e-3, 0.05):
                sol, _ = compare(state, [[ee], [posture]], "dls", [ee, posture], damping=damping,
                                 robust=False)  # the exact form: the robust one takes the SVD
                terms = [ee.evaluate(state), posture.evaluate(state)]
                J = np.vstack([np.sqrt(t.weights)[:, None] * t.jacobian for t in terms])
                x = np.concatenate([np.sqrt(t.weights) * t.velocity for t in terms])
                ref = J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(J.shape[0]), x)
                np.testing.assert_allclose(sol.qdot, ref, atol=1e-9 * max(1.0, np.abs(ref).max()))
    with pytest.raises(tq.UnsupportedStackError):
        tq.solve(state, [ee, posture], "dls", constraints=[tq.JointLimits()])


def oracle_levels(state: tq.State, stack: list, constraints: list[Constraint], dt: float
                  ) -> tuple[list[Level], LinearConstraints | None]:
    """The stack and constraints as the numpy oracle's levels and hard constraints (from ``evaluate``/``rows``)."""
    levels = []
    for item in stack:
        tasks = item if isinstance(item, list) else [item]
        terms = [(t, t.evaluate(state)) for t in tasks]
        levels.append(Level([LSQTerm(e.jacobian, e.velocity, e.weights, t.name) for t, e in terms]))
    if not constraints:
        return levels, None
    context = StepContext(dt)
    rows = [c.rows(state, context) for c in constraints]
    lb = np.max([cr.lb for cr in rows if cr.lb is not None], axis=0)
    ub = np.min([cr.ub for cr in rows if cr.ub is not None], axis=0)
    return levels, LinearConstraints(np.zeros((0, state.robot.nv)), lb=lb, ub=ub)


def lexicographically_not_worse(ours: list[float], oracle: list[float], rel: float = 1e-3) -> bool:
    """Level residuals compared level by level: ours may not be worse at the first level where they differ by
    more than ``rel`` (relative to 1 + residual). 0.1 %: with λ = 1e-3 and bounds active, a level's free
    directions can have a curvature of λ² only, and solver tolerances alone move q̇ there by ~1e-3 rad/s, which
    changes the residuals of the levels below by about as much."""
    for a, b in zip(ours, oracle, strict=True):
        tol = rel * (1.0 + b)
        if a < b - tol:
            return True
        if a > b + tol:
            return False
    return True


@pytest.mark.parametrize("limits", [False, True])
def test_hqp_level_residuals_match_the_numpy_oracle(limits: bool) -> None:
    """3 levels position > orientation > posture, and [ee] > [posture], at 12 random states (default λ = 1e-3,
    several bounds active with limits): the level residuals are lexicographically as low as the oracle's, q̇
    satisfies the bounds, and kept and fresh problems agree on the residuals."""
    r = robot()
    rng = np.random.default_rng(2)
    for _ in range(12):
        state = tq.State(r, r.random_configuration(rng, margin=0.2))
        target = random_target(state, rng)
        position = tq.PositionTask("ee", gain=10.0)
        position.set_target(target.translation, rng.normal(size=3) * 0.1)
        orientation = tq.OrientationTask("ee", gain=10.0)
        orientation.set_target(target.rotation)
        posture = tq.PostureTask(r.q_home, gain=1.0, weight=1e-2)
        ee = tq.FrameTask("ee", gain=10.0)
        ee.set_target(target)
        constraints: list[Constraint] = [tq.JointLimits(0.5), tq.VelocityLimits()] if limits else []
        for stack in ([position, orientation, posture], [ee, posture]):
            kept = tq.solve(state, stack, "hqp", constraints=constraints, dt=0.01)
            fresh = tq.solve(state, stack, "hqp", constraints=constraints, dt=0.01, reuse=False)
            levels, hard = oracle_levels(state, stack, constraints, 0.01)
            oracle = solve_hierarchy(levels, r.nv, damping=1e-3, hard=hard)
            assert kept.status == fresh.status == "ok" and oracle.ok
            for sol in (kept, fresh):
                assert lexicographically_not_worse(sol.info["level_residuals"], oracle.residuals), \
                    (sol.info["level_residuals"], oracle.residuals)
                if hard is not None:
                    assert np.all(sol.qdot >= hard.lb - 1e-9) and np.all(sol.qdot <= hard.ub + 1e-9)
            np.testing.assert_allclose(kept.info["level_residuals"], fresh.info["level_residuals"], rtol=1e-6,
                                       atol=1e-9)


@pytest.mark.parametrize("method", ["wqp", "hqp"])
def test_binding_bounds_take_the_solver_and_agree(method: str) -> None:
    """Tight velocity limits bind (the solver is called): kept and fresh give the same q̇ and binding rows."""
    r = robot()
    rng = np.random.default_rng(3)
    hits = 0
    for _ in range(8):
        state = tq.State(r, r.random_configuration(rng, margin=0.2))
        ee = tq.FrameTask("ee", gain=10.0)
        ee.set_target(random_target(state, rng))
        posture = tq.PostureTask(r.q_home, weight=1e-2)
        stack = [[ee, posture]] if method == "wqp" else [ee, posture]
        kept, _ = compare(state, stack, method, [ee, posture], constraints=[tq.VelocityLimits(scale=0.05)],
                          damping=0.05)
        hits += bool(kept.active)
    assert hits >= 4  # the limits really bind


@pytest.mark.parametrize("method", ["wqp", "hqp"])
def test_collision_rows_agree_along_a_closed_loop(method: str) -> None:
    """A 40-step loop reaching past spheres: each step's kept q̇ equals a fresh problem's at the same state."""
    r = robot()
    rng = np.random.default_rng(4)
    state = tq.State(r, r.q_home)
    state = tq.State(r, r.q_home, spheres_scene(state, rng, 8))
    ee = tq.FrameTask("ee", gain=10.0)
    ee.set_target(random_target(state, rng))
    posture = tq.PostureTask(r.q_home, weight=1e-2)
    constraints = [tq.JointLimits(0.5), tq.VelocityLimits(), tq.CollisionConstraint(0.05, 0.3, 0.5)]
    stack = [[ee, posture]] if method == "wqp" else [ee, posture]
    q = r.q_home.copy()
    for _ in range(40):
        state.update(q)
        kept, _ = compare(state, stack, method, [ee, posture], constraints=constraints, dt=0.01, damping=0.05)
        q = r.integrate(q, kept.qdot, 0.01)


class Custom(tq.Task):
    """A user task: the first two joints follow 0.3 rad (rows through ``evaluate``: no ``row_count``)."""

    def compute_jacobian(self, state: tq.State) -> np.ndarray:
        J = np.zeros((2, state.robot.nv))
        J[0, 0] = J[1, 1] = 1.0
        return J

    def compute_error(self, state: tq.State) -> np.ndarray:
        return 0.3 - state.q[:2]


class ShiftedFrame(tq.FrameTask):
    """A FrameTask subclass with its own error: its rows must come from that error, not the kernel's."""

    def compute_error(self, state: tq.State) -> np.ndarray:
        return super().compute_error(state) + 0.01


class PlainFrame(tq.FrameTask):
    """A FrameTask subclass that changes nothing: it keeps the compiled rows."""


def test_task_subclasses_write_their_own_rows() -> None:
    """ShiftedFrame's rows carry its shifted error; PlainFrame's rows equal FrameTask's; Custom's rows are its
    Jacobian and K e."""
    r = robot()
    rng = np.random.default_rng(5)
    state = tq.State(r, r.random_configuration(rng, margin=0.3))
    target = random_target(state, rng)
    tasks = [tq.FrameTask("ee", gain=5.0), ShiftedFrame("ee", gain=5.0), PlainFrame("ee", gain=5.0)]
    for t in tasks:
        t.set_target(target)
    base, shifted, plain = (t.evaluate(state) for t in tasks)
    np.testing.assert_allclose(shifted.error, base.error + 0.01, atol=1e-12)
    np.testing.assert_allclose(shifted.velocity, 5.0 * (base.error + 0.01), atol=1e-12)
    np.testing.assert_array_equal(plain.velocity, base.velocity)
    np.testing.assert_array_equal(plain.jacobian, base.jacobian)
    custom = Custom("custom", gain=2.0, weight=0.5).evaluate(state)
    np.testing.assert_allclose(custom.velocity, 2.0 * (0.3 - state.q[:2]), atol=1e-12)
    assert custom.weights.tolist() == [0.5, 0.5]


@pytest.mark.parametrize("method", ["wqp", "hqp"])
def test_custom_task_subclasses_in_the_qp(method: str) -> None:
    """A Task subclass and a FrameTask subclass in a QP: kept equals fresh, and the residuals name them."""
    r = robot()
    rng = np.random.default_rng(5)
    state = tq.State(r, r.random_configuration(rng, margin=0.3))
    ee = ShiftedFrame("ee", gain=5.0)
    ee.set_target(random_target(state, rng))
    custom = Custom("custom", gain=2.0, weight=0.5)
    posture = tq.PostureTask(r.q_home, weight=1e-2)
    stack = [[ee, custom, posture]] if method == "wqp" else [ee, custom, posture]
    kept, _ = compare(state, stack, method, [ee, custom, posture], constraints=[tq.JointLimits(), tq.VelocityLimits()])
    assert set(kept.residuals) == {ee.name, "custom", "posture"}


class WrongLength(tq.Task):
    """A user task whose error has one value fewer than its Jacobian has rows."""

    def compute_jacobian(self, state: tq.State) -> np.ndarray:
        return np.eye(state.robot.nv)[:3]

    def compute_error(self, state: tq.State) -> np.ndarray:
        return np.zeros(2)


class NaNTask(tq.Task):
    def compute_jacobian(self, state: tq.State) -> np.ndarray:
        return np.full((1, state.robot.nv), np.nan)

    def compute_error(self, state: tq.State) -> np.ndarray:
        return np.zeros(1)


@pytest.mark.parametrize("method", ["wqp", "hqp", "dls"])
def test_malformed_user_tasks_raise_clear_errors(method: str) -> None:
    """No fallback hides a bad task: a wrong error length and NaN rows raise InvalidInputError naming the task
    (or the rows), on the kept and on the fresh problem alike."""
    r = robot()
    state = tq.State(r, r.q_home)
    for reuse in (True, False):
        with pytest.raises(tq.InvalidInputError, match="wrong"):
            tq.solve(state, [WrongLength("wrong")], method, reuse=reuse)
        with pytest.raises(tq.InvalidInputError, match="NaN"):
            tq.solve(state, [NaNTask("nan")], method, reuse=reuse)


@pytest.mark.parametrize("method", ["wqp", "hqp"])
def test_problem_follows_changes_of_stack_constraints_targets_weights(method: str) -> None:
    """Between calls: new targets, gains, weights, an added task, a removed constraint, a new state: each call
    equals a fresh problem (the kept one is reused only for the same objects, and rewrites every row)."""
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
        compare(state, stack, method, constraints=constraints, dt=0.01, damping=0.05)

    ee.set_target(random_target(state, rng))
    check()
    ee.set_target(random_target(state, rng), rng.normal(size=6) * 0.2)
    ee.gain = np.array([5.0, 6.0, 7.0, 8.0, 9.0, 10.0])
    check()
    ee.weight, posture.weight = 2.0, 0.1
    ee.max_feedback = 0.05
    check()
    level.append(joints)  # mutated in place: the problem must notice
    check()
    posture.set_target(r.random_configuration(rng, margin=0.3), rng.normal(size=r.nv) * 0.1)
    check()
    constraints = constraints[1:]
    check()
    state.update(r.random_configuration(rng, margin=0.3))
    check()


class Contradiction(Constraint):
    """Two rows on the first joint velocity: q̇_0 ≥ 1 and q̇_0 ≤ −1 (rad/s), never satisfiable."""

    name = "contradiction"

    def rows(self, state: tq.State, context: StepContext) -> ConstraintRows:
        G = np.zeros((2, state.robot.nv))
        G[:, 0] = 1.0
        return ConstraintRows(G, np.array([1.0, -np.inf]), np.array([np.inf, -1.0]), ["up", "down"])


@pytest.mark.parametrize("method", ["wqp", "hqp"])
def test_contradictory_hard_rows_are_relaxed_and_reported(method: str) -> None:
    """Contradictory hard rows: status "relaxed", both rows named, the failed QP kept; kept equals fresh."""
    r = robot()
    state = tq.State(r, r.q_home)
    ee = tq.FrameTask("ee")
    posture = tq.PostureTask(r.q_home, weight=1e-2)
    stack = [[ee, posture]] if method == "wqp" else [ee, posture]
    constraints = [tq.VelocityLimits(), Contradiction()]
    for _ in range(2):
        kept, _ = compare(state, stack, method, constraints=constraints)
        assert kept.status == "relaxed" and set(kept.info["relaxed"]) >= {"up", "down"}
        assert kept.info["level"] == "hard constraints" and kept.info["problem"] is not None
        assert abs(kept.qdot[0]) < 1e-6  # the least violation of q̇_0 ≥ 1 and q̇_0 ≤ −1


@pytest.mark.parametrize("method", ["hqp", "wqp"])
def test_inequality_avoidance_kept_equals_fresh(method: str) -> None:
    """Inequality AvoidanceTasks (soft rows with slacks in "hqp", hard rows in "wqp") along a closed loop towards
    spheres on the tool's way, at the top, in the middle and beside an equality task; the equality form too."""
    r = robot()
    rng = np.random.default_rng(9)
    start = tq.State(r, r.q_home)
    tool = start.frame_position("ee")
    scene = tq.Scene([tq.Sphere(0.05, tool + [0.0, 0.12, 0.0], name="ball"),
                      tq.Sphere(0.08, tool + [0.1, -0.1, -0.15], name="ball2")])
    limits = [tq.JointLimits(), tq.VelocityLimits()]
    for variant in range(3 if method == "hqp" else 1):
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
        for _ in range(15):
            kept, _ = compare(state, stack, method, tasks, constraints=limits, dt=0.01, damping=0.05)
            state.update(r.integrate(state.q, kept.qdot, 0.01))
    avoid.inequality = False  # the same task as an equality task
    compare(state, stack, method, tasks, constraints=limits, dt=0.01, damping=0.05)


def test_rotation_log_kernel_equals_pinocchio_log3():
    """The compiled log3(R_d Rᵀ) (quaternion form) equals pinocchio's log3 for random rotations, near the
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


def test_robust_dls_on_the_row_buffers_equals_the_svd_path() -> None:
    """Robust "dls" takes the compiled normal equations only when they certify every σ > ε: there q̇ equals the
    DLS of the SVD of the stacked weighted rows (above ε the variable damping is plain DLS); at a singular
    configuration it falls back to the SVD path, which damps and reports the weak direction ("singular")."""
    r = robot()
    rng = np.random.default_rng(3)
    ee = tq.FrameTask("ee", gain=2.0)
    posture = tq.PostureTask(r.q_home, weight=1e-2)
    lam = 1e-3  # the default damping of "dls"
    for q in [r.q_home + rng.uniform(-0.5, 0.5, r.nq) for _ in range(5)]:
        state = tq.State(r, q)
        ee.set_target(pin.SE3(pin.exp3(rng.normal(size=3) * 0.2), rng.uniform(-0.5, 0.5, 3)))
        sol = tq.solve(state, [[ee, posture]], "dls")
        terms = [ee.evaluate(state), posture.evaluate(state)]
        J = np.vstack([np.sqrt(t.weights)[:, None] * t.jacobian for t in terms])
        x = np.concatenate([np.sqrt(t.weights) * t.velocity for t in terms])
        U, s, Vt = np.linalg.svd(J, full_matrices=False)
        reference = Vt.T @ (s / (s * s + lam * lam) * (U.T @ x))
        assert s[-1] > cf.ROBUST.sigma_threshold and sol.status == "ok"
        assert np.linalg.norm(sol.qdot - reference) <= 1e-9 * (1.0 + np.linalg.norm(reference))
    straight = tq.State(r, np.zeros(r.nq))  # stretched out: the position rows lose rank
    up = tq.PositionTask("ee")
    up.set_target(straight.frame_pose("ee").translation, velocity=np.array([0.0, 0.0, 0.1]))  # along the arm
    sol = tq.solve(straight, [up], "dls")
    assert sol.status == "singular" and sol.info["singular"]
