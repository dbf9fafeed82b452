"""``tq.solve`` with the QP methods on real robots: "wqp" and "hqp" against the closed forms and the paper's
controllers, every backend against every other, property-based equality with DLS, and bad input.

The equalities checked (docs/equations.md):
- one task, nothing binding: ``"wqp"`` = ``"dls"`` (same λ), on the closed-form and on the QP path;
- several weighted tasks: ``"pwdls"`` with p_i = 1/w_i = ``"wqp"`` = the printed (38) computed here, erratum (40);
- equality levels: ``"hqp"`` (λ = 1e-9) = ``"nullspace"`` (compensating, λ = 0), 2 and 3 levels, rank-deficient
  levels included;
- one critical point inside d_m (α_h = 1, w = 1 in (20)): ``"hqp"`` on [ee, avoidance] = ``"ex"`` = two-level
  ``"nullspace"``;
- critical points inside d_m: ``"hqp"`` on [avoidance, ee] = ``"primary"`` with ``compensating=True``.
"""

from __future__ import annotations

import functools
import importlib.util

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import taskqp as tq
from taskqp.solvers import backends as bk
from taskqp.solvers.backends import available_backends
from taskqp.solvers.hqp import MIN_QP_REGULARIZATION

BACKENDS = available_backends()
HYP = settings(max_examples=40, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
#: dt (s) small enough that JointLimits(gain 0.5) allow ≥ 0.5 · 0.3 rad / 1e-4 s = 1500 rad/s: never binding
LOOSE_DT = 1e-4


@functools.cache
def robot(name: str) -> tq.Robot:
    return tq.load_robot(name)


def loose_constraints(nv: int) -> list[tq.Constraint]:
    """Constraints that force the QP path but never bind (with ``dt=LOOSE_DT`` and q 0.3 rad inside; no braking
    term, whose stopping-distance bound would bind within the robots' acceleration limits)."""
    return [tq.JointLimits(0.5, a_max=np.inf), tq.VelocityLimits(v_max=np.full(nv, 1e6))]


def assert_close(a: np.ndarray, b: np.ndarray, tol: float, what: str = "") -> None:
    """|a − b| ≤ tol · max(1, |b|_∞)."""
    b = np.asarray(b, dtype=float)
    scale = max(1.0, float(np.max(np.abs(b), initial=0.0)))
    err = float(np.max(np.abs(np.asarray(a) - b), initial=0.0))
    assert err <= tol * scale, f"{what}: max |difference| {err:.3e} > {tol:.1e} · {scale:.3g}"


def random_state(name: str, seed: int, scene: tq.Scene | None = None, margin: float = 0.3) -> tq.State:
    r = robot(name)
    rng = np.random.default_rng(seed)
    return tq.State(r, r.random_configuration(rng, margin=margin), scene)


def random_pose_near(pose: pin.SE3, rng: np.random.Generator, reach: float = 0.3, turn: float = 0.5) -> pin.SE3:
    """A target pose within ``reach`` m and ``turn`` rad of ``pose``."""
    return pin.SE3(pin.exp3(rng.uniform(-turn, turn, 3)) @ pose.rotation,
                   pose.translation + rng.uniform(-reach, reach, 3))


def tool_task(state: tq.State, frame: str, rng: np.random.Generator, weight: float = 1.0,
              gain: float = 5.0) -> tq.Task:
    """A pose task on ``frame`` (x, y, rz on the planar arms) with a random target near the frame."""
    planar = state.robot.name.startswith("planar")
    task = tq.FrameTask(frame, gain=gain, weight=weight, axes="xyrz" if planar else None)
    target = random_pose_near(state.frame_pose(frame), rng)
    if planar:  # a target in the plane: position offset in xy, rotation about z
        pose = state.frame_pose(frame)
        target = pin.SE3(pin.exp3(np.array([0.0, 0.0, rng.uniform(-0.5, 0.5)])) @ pose.rotation,
                         pose.translation + np.append(rng.uniform(-0.3, 0.3, 2), 0.0))
    task.set_target(target)
    return task


def pose_rows(robot_name: str) -> str | None:
    return "xy" if robot_name.startswith("planar") else None


def pwdls_printed_38(terms: list[tq.tasks.base.TaskTerms], lam: float) -> np.ndarray:
    """(37)-(39) as printed: q̇ = J_E^T (J_E J_E^T + λ² P)^-1 ẋ_E with P = blockdiag(p_i I), p_i = 1/w_i."""
    J_E = np.vstack([t.jacobian for t in terms])
    x_E = np.concatenate([t.velocity for t in terms])
    P = np.diag(1.0 / np.concatenate([t.weights for t in terms]))
    return J_E.T @ np.linalg.solve(J_E @ J_E.T + lam * lam * P, x_E)


# ---------------------------------------------------------------------------------------------------
# wqp = dls (one task), pwdls = wqp (several weighted tasks)
# ---------------------------------------------------------------------------------------------------
TOOLS = {"planar5": "ee", "lwr": "ee", "dual_lwr": "left_ee"}


@pytest.mark.parametrize("name", ["planar5", "lwr", "dual_lwr"])
@pytest.mark.parametrize("damping", [1e-3, 0.05, 0.5])
@pytest.mark.parametrize("weight", [1.0, 7.0])
def test_wqp_equals_dls_for_one_task(name: str, damping: float, weight: float) -> None:
    for seed in range(4):
        state = random_state(name, seed)
        task = tool_task(state, TOOLS[name], np.random.default_rng(100 + seed), weight=weight)
        dls = tq.solve(state, [task], method="dls", damping=damping, robust=False)
        closed = tq.solve(state, [[task]], method="wqp", damping=damping)
        qp = tq.solve(state, [[task]], method="wqp", damping=damping, dt=LOOSE_DT,
                      constraints=loose_constraints(state.robot.nv))
        # loose rows hold at the unconstrained minimiser: no solver call (the solver identity: test_qp_core)
        assert closed.info["path"] == qp.info["path"] == "closed_form"
        assert closed.status == qp.status == "ok"
        assert dls.status in ("ok", "over_limits")  # the exact DLS flags a q̇ above 10x v_max at near-singular q
        assert qp.active == []
        assert np.linalg.norm(dls.qdot) > 1e-3  # a real motion, not 0 = 0
        assert_close(closed.qdot, dls.qdot, 1e-8, f"{name} closed-form wqp vs dls")
        assert_close(qp.qdot, dls.qdot, 1e-8, f"{name} QP wqp vs dls")


def weighted_stack(name: str, state: tq.State, rng: np.random.Generator) -> list[tq.Task]:
    """Three tasks of very different weights (m_t ≤ n for planar5 and lwr, m_t > n for dual_lwr)."""
    r = state.robot
    if name == "planar5":
        tasks = [tool_task(state, "ee", rng, weight=4.0),
                 tq.PositionTask("link3", gain=2.0, weight=0.25, axes="xy")]
        tasks[1].set_target(state.frame_position("link3") + np.append(rng.uniform(-0.2, 0.2, 2), 0.0))
    elif name == "lwr":
        tasks = [tool_task(state, "ee", rng, weight=10.0),
                 tq.PositionTask("lwr_link_4", gain=3.0, weight=0.5)]
        tasks[1].set_target(state.frame_position("lwr_link_4") + rng.uniform(-0.1, 0.1, 3))
    else:
        tasks = [tool_task(state, "left_ee", rng, weight=5.0), tool_task(state, "right_ee", rng, weight=0.2)]
    posture = tq.PostureTask(r.random_configuration(rng, margin=0.3), gain=1.0, weight=0.01)
    return [*tasks, posture]


@pytest.mark.parametrize("name", ["planar5", "lwr", "dual_lwr"])
@pytest.mark.parametrize("damping", [1e-2, 0.1])
def test_pwdls_with_inverse_weights_equals_wqp(name: str, damping: float) -> None:
    """Erratum (40): (38) with p_i = 1/w_i minimises λ²‖q̇‖² + Σ w_i ‖ẋ_i − J_i q̇‖², the weighted QP."""
    for seed in range(4):
        state = random_state(name, seed)
        tasks = weighted_stack(name, state, np.random.default_rng(200 + seed))
        pw = tq.solve(state, [tasks], method="pwdls", damping=damping, robust=False)
        closed = tq.solve(state, [tasks], method="wqp", damping=damping)
        qp = tq.solve(state, [tasks], method="wqp", damping=damping, dt=LOOSE_DT,
                      constraints=loose_constraints(state.robot.nv))
        # loose rows hold at the unconstrained minimiser: "wqp" needs no solver call
        assert qp.info["path"] == "closed_form" and qp.active == []
        assert_close(pw.qdot, closed.qdot, 1e-8, f"{name} pwdls vs closed-form wqp")
        assert_close(pw.qdot, qp.qdot, 1e-8, f"{name} pwdls vs QP wqp")
        terms = [t.evaluate(state) for t in tasks]
        nv = state.robot.nv  # the same objective handed to a QP solver (bounds that do not bind)
        H = damping**2 * np.eye(nv) + sum((t.jacobian.T * t.weights) @ t.jacobian for t in terms)
        g = -sum((t.jacobian.T * t.weights) @ t.velocity for t in terms)
        solver = bk.get_backend("daqp").solve(H, g, lb=np.full(nv, -1e3), ub=np.full(nv, 1e3))
        assert_close(pw.qdot, solver.x, 1e-7, f"{name} pwdls vs daqp on the weighted objective")
        assert_close(pwdls_printed_38(terms, damping), closed.qdot, 1e-7, f"{name} printed (38) vs wqp")
        # the printed (40) weights (p_i where 1/p_i belongs) pose another problem: the erratum matters
        for t in tasks:
            t.weight = 1.0 / t.weight
        swapped = tq.solve(state, [tasks], method="wqp", damping=damping)
        for t in tasks:
            t.weight = 1.0 / t.weight
        assert np.max(np.abs(swapped.qdot - pw.qdot)) > 1e-3


# ---------------------------------------------------------------------------------------------------
# hqp = nullspace (compensating), exact lexicographic solution
# ---------------------------------------------------------------------------------------------------
def hierarchy(case: str, state: tq.State, rng: np.random.Generator) -> tuple[list, list[int]]:
    """(stack, indices of the levels that are rank deficient, alone or in the null space of the levels above)."""
    r = state.robot
    posture = tq.PostureTask(r.random_configuration(rng, margin=0.3), gain=1.0)
    if case == "planar5-2":
        return [tool_task(state, "ee", rng), posture], []
    if case == "planar5-3-full-pose":
        # all six rows on a planar arm: z, rx, ry are identically zero (rank 3 of 6)
        ee = tq.FrameTask("ee", gain=5.0)
        ee.set_target(random_pose_near(state.frame_pose("ee"), rng))
        mid = tq.PositionTask("link4", gain=2.0, axes="xy")
        mid.set_target(state.frame_position("link4") + np.append(rng.uniform(-0.2, 0.2, 2), 0.0))
        return [ee, mid, posture], [0]
    if case == "lwr-3":
        # 6 + 3 rows on 7 joints: the elbow task keeps one direction only (rank 1 in the null space)
        mid = tq.PositionTask("lwr_link_4", gain=2.0)
        mid.set_target(state.frame_position("lwr_link_4") + rng.uniform(-0.1, 0.1, 3))
        return [tool_task(state, "ee", rng), mid, posture], [1]
    if case == "lwr-2-dependent-rows":
        # one level holding the tool position twice (x rows duplicated, conflicting targets): rank 3 of 4
        pos = tq.PositionTask("ee", gain=5.0, name="ee-position")
        pos.set_target(state.frame_position("ee") + rng.uniform(-0.2, 0.2, 3))
        x_again = tq.PositionTask("ee", gain=5.0, axes="x", weight=3.0, name="ee-x")
        x_again.set_target(state.frame_position("ee") + rng.uniform(-0.2, 0.2, 3))
        return [[pos, x_again], posture], [0]
    if case == "dual_lwr-3":
        right = tq.PositionTask("right_ee", gain=3.0)
        right.set_target(state.frame_position("right_ee") + rng.uniform(-0.2, 0.2, 3))
        return [tool_task(state, "left_ee", rng), right, posture], []
    raise AssertionError(case)


CASES = ["planar5-2", "planar5-3-full-pose", "lwr-3", "lwr-2-dependent-rows", "dual_lwr-3"]


def _level_jacobians(state: tq.State, stack: list) -> list[np.ndarray]:
    levels = [item if isinstance(item, list) else [item] for item in stack]
    return [np.vstack([t.evaluate(state).jacobian for t in level]) for level in levels]


def _qp_floor_tolerance(state: tq.State, stack: list) -> float:
    """Relative tolerance of the QP path of "hqp" against the exact solution.

    Its QP levels regularise with at least λ² = MIN_QP_REGULARIZATION · max(1, ‖√W A_k‖²_F) (documented in
    taskqp/solvers/hqp.py), which moves a level's solution by about λ²/σ_k² relative, σ_k the level's smallest
    non-zero singular value in the null space of the levels above: 1e-6 plus ten times that.
    """
    levels = [item if isinstance(item, list) else [item] for item in stack]
    n = state.robot.nv
    N = np.eye(n)
    worst = 0.0
    for level in levels:
        terms = [t.evaluate(state) for t in level]
        WA = np.vstack([np.sqrt(t.weights)[:, None] * t.jacobian for t in terms])
        fro = float(np.linalg.norm(WA))
        s = np.linalg.svd(WA @ N, compute_uv=False)
        s = s[s > 1e-9 * fro]
        if s.size:
            worst = max(worst, MIN_QP_REGULARIZATION * max(1.0, fro * fro) / float(s[-1]) ** 2)
        N = N - np.linalg.pinv(WA @ N, rcond=1e-9) @ (WA @ N)
    return 1e-6 + 10.0 * worst


def _is_rank_deficient(Js: list[np.ndarray], k: int) -> bool:
    """Level k, projected into the null space of the levels above, has fewer independent rows than rows."""
    n = Js[0].shape[1]
    N = np.eye(n)
    for J in Js[:k]:
        N = N - np.linalg.pinv(J @ N) @ (J @ N)
    return np.linalg.matrix_rank(Js[k] @ N, tol=1e-8) < Js[k].shape[0]


@pytest.mark.parametrize("case", CASES)
def test_hqp_equals_compensating_nullspace(case: str) -> None:
    name = case.split("-")[0]
    for seed in range(4):
        state = random_state(name, seed)
        stack, deficient = hierarchy(case, state, np.random.default_rng(300 + seed))
        Js = _level_jacobians(state, stack)
        for k in deficient:
            assert _is_rank_deficient(Js, k), f"{case}: level {k} was meant to be rank deficient"
        ns = tq.solve(state, stack, method="nullspace", damping=0.0, robust=False)
        hqp = tq.solve(state, stack, method="hqp", damping=1e-9)
        hqp_qp = tq.solve(state, stack, method="hqp", damping=1e-9, dt=LOOSE_DT,
                          constraints=loose_constraints(state.robot.nv))
        assert hqp.status == hqp_qp.status == "ok"
        assert set(hqp.info["paths"]) <= {"closed_form", "fixed"} and "qp" in hqp_qp.info["paths"]
        assert_close(hqp.qdot, ns.qdot, 1e-6, f"{case} seed {seed}: closed-form hqp vs nullspace")
        assert_close(hqp_qp.qdot, ns.qdot, _qp_floor_tolerance(state, stack),
                     f"{case} seed {seed}: QP hqp vs nullspace")
        # the first level is solved as well as it can be (its least-squares optimum)
        first = stack[0] if isinstance(stack[0], list) else [stack[0]]
        terms = [t.evaluate(state) for t in first]
        J = np.vstack([np.sqrt(t.weights)[:, None] * t.jacobian for t in terms])
        x = np.concatenate([np.sqrt(t.weights) * t.velocity for t in terms])
        best = np.linalg.norm(J @ np.linalg.lstsq(J, x, rcond=None)[0] - x)
        assert np.linalg.norm(J @ hqp.qdot - x) <= best + 1e-7


# ---------------------------------------------------------------------------------------------------
# hqp = EX (one critical point), hqp = compensating PRIMARY
# ---------------------------------------------------------------------------------------------------
def one_point_scene(name: str, distance: float, side: int) -> tuple[tq.State, str]:
    """A small ball ``distance`` m beside the middle of one link, far from every other link.

    planar5 at home: beside link3 in the plane; lwr at home: beside lwr_link_3 along ±y.
    """
    r = robot(name)
    state = tq.State(r, r.q_home)
    if name == "planar5":
        a, b, link = state.frame_position("link3"), state.frame_position("link4"), "link3"
        axis = (b - a) / np.linalg.norm(b - a)
        lateral = side * np.array([-axis[1], axis[0], 0.0])
        radius_link = 0.04
    else:
        a, b, link = state.frame_position("lwr_link_3"), state.frame_position("lwr_link_4"), "lwr_link_3"
        lateral = side * np.array([0.0, 1.0, 0.0])
        radius_link = 0.065
    ball = tq.Sphere(0.05, 0.5 * (a + b) + lateral * (radius_link + 0.05 + distance), name="ball")
    return tq.State(r, r.q_home, tq.Scene([ball])), link


@pytest.mark.parametrize("name", ["planar5", "lwr"])
@pytest.mark.parametrize("distance", [0.02, 0.06, 0.095])
@pytest.mark.parametrize("side", [1, -1])
def test_hqp_equals_ex_with_one_critical_point(name: str, distance: float, side: int) -> None:
    d_m, d_i = 0.1, 0.11
    state, link = one_point_scene(name, distance, side)
    points = state.critical_points(d_i)
    assert len(points) == 1 and points[0].link == link
    assert points[0].distance == pytest.approx(distance, abs=1e-9) and points[0].distance < d_m  # α_h = 1
    rng = np.random.default_rng(int(1e3 * distance) + side)
    ee = tq.PositionTask("ee", gain=5.0, axes=pose_rows(name))
    ee.set_target(state.frame_position("ee") + rng.uniform(-0.2, 0.2, 3))
    avoid = tq.AvoidanceTask(d_m=d_m, d_i=d_i, v_o=0.3)
    terms = avoid.evaluate(state)
    assert terms.alpha_h[0] == 1.0 and terms.obstacle_weights[0] == 1.0 and terms.weights[0] == 1.0
    ex = tq.solve(state, [ee, avoid], method="ex", robust=False)
    ns = tq.solve(state, [ee, avoid], method="nullspace", damping=0.0, robust=False)
    hqp = tq.solve(state, [ee, avoid], method="hqp", damping=1e-9)
    hqp_qp = tq.solve(state, [ee, avoid], method="hqp", damping=1e-9, dt=LOOSE_DT,
                      constraints=loose_constraints(state.robot.nv))
    assert_close(ex.qdot, ns.qdot, 1e-9, "EX vs two-level nullspace")
    assert_close(hqp.qdot, ex.qdot, 1e-6, "hqp vs EX")
    assert_close(hqp_qp.qdot, ex.qdot, _qp_floor_tolerance(state, [ee, avoid]), "QP hqp vs EX")
    # both tasks hold exactly: the tool and the critical point move as commanded (section 4.2, 1-D task)
    assert hqp.residuals[ee.name] < 1e-6 and hqp.residuals[avoid.name] < 1e-6
    assert float(terms.velocity[0]) > 0.0  # inside d_m: the point is pushed away


def primary_scene(name: str) -> tq.State:
    """A ball near a joint of the arm at home: two or three critical points, all inside d_m = 0.2 m."""
    r = robot(name)
    state = tq.State(r, r.q_home)
    if name == "planar5":
        joint = state.frame_position("link3")
        offset = np.array([0.0, 0.2, 0.0])
    else:
        joint = state.frame_position("lwr_link_4")
        offset = np.array([0.05, 0.2, 0.05])
    return tq.State(r, r.q_home, tq.Scene([tq.Sphere(0.05, joint + offset, name="ball")]))


@pytest.mark.parametrize("name", ["planar5", "lwr"])
def test_hqp_equals_compensating_primary(name: str) -> None:
    d_m, d_i = 0.2, 0.3
    state = primary_scene(name)
    points = state.critical_points(d_i)
    assert len(points) >= 2 and all(cp.distance < d_m for cp in points)
    avoid = tq.AvoidanceTask(d_m=d_m, d_i=d_i, v_o=0.3)
    for seed in range(4):
        rng = np.random.default_rng(400 + seed)
        ee = tq.PositionTask("ee", gain=5.0, axes=pose_rows(name))
        ee.set_target(state.frame_position("ee") + rng.uniform(-0.3, 0.3, 3))
        primary = tq.solve(state, [avoid, ee], method="primary", compensating=True, robust=False)
        hqp = tq.solve(state, [avoid, ee], method="hqp", damping=1e-9)
        hqp_qp = tq.solve(state, [avoid, ee], method="hqp", damping=1e-9, dt=LOOSE_DT,
                          constraints=loose_constraints(state.robot.nv))
        assert_close(hqp.qdot, primary.qdot, 1e-6, f"{name} seed {seed}: hqp vs compensating primary")
        assert_close(hqp_qp.qdot, primary.qdot, _qp_floor_tolerance(state, [avoid, ee]),
                     f"{name} seed {seed}: QP hqp vs compensating primary")
        assert hqp.residuals[avoid.name] < 1e-6
        printed = tq.solve(state, [avoid, ee], method="primary", compensating=False, robust=False)
        assert np.max(np.abs(printed.qdot - primary.qdot)) > 1e-4  # the printed (25) is another solution


# ---------------------------------------------------------------------------------------------------
# every backend, binding constraints
# ---------------------------------------------------------------------------------------------------
def binding_problem(name: str) -> tuple[tq.State, tq.Task, tq.Task, list[tq.Constraint]]:
    """One joint 0.01 rad below its upper limit with the posture pushing past it, a ball 0.08 m beyond the tool tip
    with the tool target inside it, and velocity limits at 20 %: joint, velocity and collision rows all bind."""
    r = robot(name)
    q = r.q_home.copy()
    q[1] = r.q_max[1] - 0.01
    state = tq.State(r, q)
    pose = state.frame_pose("ee")
    # the tool axis: x of the planar tool (along link5), z of the LWR flange; tip capsule radius 0.04 / 0.05 m
    axis, radius = (pose.rotation[:, 0], 0.04) if name == "planar5" else (pose.rotation[:, 2], 0.05)
    ball = tq.Sphere(0.05, pose.translation + axis * (radius + 0.05 + 0.08), name="ball")
    state = tq.State(r, q, tq.Scene([ball]))
    assert state.min_distance()[0] == pytest.approx(0.08, abs=1e-6)
    ee = tq.PositionTask("ee", gain=20.0, axes=pose_rows(name))
    ee.set_target(ball.position)
    target = q.copy()
    target[1] = r.q_max[1] + 0.5
    posture = tq.PostureTask(target, gain=10.0, weight=0.1)
    constraints = [tq.JointLimits(0.5), tq.VelocityLimits(scale=0.2), tq.CollisionConstraint(d_s=0.05, d_i=0.3)]
    return state, ee, posture, constraints


def bounds(state: tq.State, dt: float, gain: float = 0.5, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The velocity bounds of JointLimits(gain) and VelocityLimits(scale) at ``state`` (q inside its limits)."""
    r = state.robot
    return (np.maximum(gain * (r.q_min - state.q) / dt, -scale * r.v_max),
            np.minimum(gain * (r.q_max - state.q) / dt, scale * r.v_max))


@pytest.mark.parametrize("name", ["planar5", "lwr"])
@pytest.mark.parametrize("method", ["wqp", "hqp"])
def test_all_backends_agree_with_binding_constraints(name: str, method: str) -> None:
    state, ee, posture, constraints = binding_problem(name)
    stack = [[ee, posture]] if method == "wqp" else [ee, posture]
    results = {b: tq.solve(state, stack, method=method, constraints=constraints, backend=b, dt=0.01)
               for b in BACKENDS}
    ref = results["daqp"]
    assert ref.status == "ok", ref.info
    binding = set(ref.active)
    assert any(n.startswith("collision:") for n in binding), binding
    bound_joints = {n.split(":", 1)[1] for n in binding if n.endswith(tuple(state.robot.joint_names))
                    and not n.startswith("collision:")}
    assert bound_joints, binding
    lb, ub = bounds(state, 0.01, scale=0.2)
    for j, joint in enumerate(state.robot.joint_names):  # a joint named binding is at one of its bounds
        if joint in bound_joints:
            assert min(abs(ref.qdot[j] - lb[j]), abs(ref.qdot[j] - ub[j])) < 1e-7, joint
    for b, sol in results.items():
        assert sol.status == "ok", (b, sol.info)
        assert_close(sol.qdot, ref.qdot, 1e-6, f"{name} {method}: backend {b} vs daqp")
        assert np.all(sol.qdot >= lb - 1e-7) and np.all(sol.qdot <= ub + 1e-7), b
        for cp in state.critical_points(0.3):  # the velocity damper n^T J q̇ ≥ −ξ (d − d_s)/(d_i − d_s)
            rate = float((cp.jacobian_1d @ sol.qdot)[0])
            assert rate >= -0.5 * (cp.distance - 0.05) / 0.25 - 1e-7, (b, cp)


@pytest.mark.parametrize("backend", BACKENDS)
def test_backends_agree_on_hqp_with_inequality_avoidance(backend: str) -> None:
    """An inequality AvoidanceTask level between the tool and the posture, hard limits binding."""
    state, ee, posture, constraints = binding_problem("lwr")
    avoid = tq.AvoidanceTask(d_m=0.2, d_i=0.3, v_o=0.3, inequality=True)
    stack = [ee, avoid, posture]
    ref = tq.solve(state, stack, method="hqp", constraints=constraints[:2], backend="daqp")
    sol = tq.solve(state, stack, method="hqp", constraints=constraints[:2], backend=backend)
    assert ref.status == sol.status == "ok"
    assert_close(sol.qdot, ref.qdot, 1e-6, f"backend {backend} vs daqp")


# ---------------------------------------------------------------------------------------------------
# property: wqp = dls whenever the limits do not bind
# ---------------------------------------------------------------------------------------------------
@HYP
@given(name=st.sampled_from(["planar5", "lwr"]), seed=st.integers(0, 2**31 - 1),
       damping=st.floats(1e-3, 1.0), reach=st.floats(0.0, 0.4), method=st.sampled_from(["wqp", "hqp"]))
def test_property_qp_equals_dls_when_limits_are_loose(name: str, seed: int, damping: float, reach: float,
                                                      method: str) -> None:
    r = robot(name)
    rng = np.random.default_rng(seed)
    state = tq.State(r, r.random_configuration(rng, margin=0.05))
    task = tq.FrameTask("ee", gain=1.0, axes="xyrz" if name == "planar5" else None)
    pose = state.frame_pose("ee")
    task.set_target(pin.SE3(pin.exp3(rng.uniform(-reach, reach, 3)) @ pose.rotation,
                            pose.translation + rng.uniform(-reach, reach, 3)))
    dt = 1e-3
    dls = tq.solve(state, [task], method="dls", damping=damping, robust=False)
    lb, ub = bounds(state, dt)
    assume(np.all(dls.qdot > lb) and np.all(dls.qdot < ub))  # loose: the unconstrained optimum is inside
    sol = tq.solve(state, [[task]] if method == "wqp" else [task], method=method, damping=damping, dt=dt,
                   constraints=[tq.JointLimits(0.5), tq.VelocityLimits()])
    assert sol.status == "ok" and sol.active == []
    assert_close(sol.qdot, dls.qdot, 1e-7, f"{method} vs dls")


@HYP
@given(name=st.sampled_from(["planar5", "lwr"]), seed=st.integers(0, 2**31 - 1),
       gain=st.floats(1.0, 1e3), method=st.sampled_from(["wqp", "hqp"]))
def test_property_qp_respects_the_limits_and_is_optimal(name: str, seed: int, gain: float, method: str) -> None:
    """Whatever the target: the bounds hold, and when DLS is inside them the QP returns DLS."""
    r = robot(name)
    rng = np.random.default_rng(seed)
    state = tq.State(r, r.random_configuration(rng, margin=0.0))
    task = tq.PositionTask("ee", gain=gain, axes=pose_rows(name))
    task.set_target(state.frame_position("ee") + rng.uniform(-2.0, 2.0, 3))
    dt = 0.01
    sol = tq.solve(state, [[task]] if method == "wqp" else [task], method=method, damping=0.01, dt=dt,
                   constraints=[tq.JointLimits(0.5, a_max=np.inf), tq.VelocityLimits()])  # the gain bounds of `bounds`
    assert sol.status == "ok", sol.info
    lb, ub = bounds(state, dt)
    assert np.all(sol.qdot >= lb - 1e-9 * np.abs(lb)) and np.all(sol.qdot <= ub + 1e-9 * np.abs(ub))
    dls = tq.solve(state, [task], method="dls", damping=0.01, robust=False)
    if np.all(dls.qdot >= lb) and np.all(dls.qdot <= ub):
        assert_close(sol.qdot, dls.qdot, 1e-7, f"{method} vs dls")
    else:  # the limits bind: the QP gives up tracking, never feasibility
        assert sol.active


# ---------------------------------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------------------------------
def _simple() -> tuple[tq.State, tq.Task]:
    r = robot("planar5")
    state = tq.State(r, r.q_home)
    task = tq.PositionTask("ee", axes="xy")
    task.set_target(state.frame_position("ee") + np.array([0.1, 0.0, 0.0]))
    return state, task


@pytest.mark.parametrize("make", [
    lambda: tq.VelocityLimits(v_max=np.array([1.0, -1.0, 1.0, 1.0, 1.0])),   # −v_max > v_max
    lambda: tq.VelocityLimits(v_max=np.zeros(5)),
    lambda: tq.VelocityLimits(scale=-1.0),
    lambda: tq.VelocityLimits(scale=0.0),
    lambda: tq.VelocityLimits(v_max=np.array([1.0, np.nan, 1.0, 1.0, 1.0])),
    lambda: tq.CollisionConstraint(d_s=0.3, d_i=0.2),                          # d_i ≤ d_s
    lambda: tq.CollisionConstraint(d_s=0.2, d_i=0.2),
    lambda: tq.CollisionConstraint(d_s=-0.1, d_i=0.2),
    lambda: tq.CollisionConstraint(xi=0.0),
    lambda: tq.AccelerationLimits(-1.0),                                       # q̇_prev + a dt < q̇_prev − a dt
    lambda: tq.AccelerationLimits(0.0),
    lambda: tq.JointLimits(gain=0.0),
    lambda: tq.JointLimits(gain=1.5),
    lambda: tq.AvoidanceTask(d_m=0.4, d_i=0.2),
    lambda: tq.AvoidanceTask(d_m=0.2, d_i=0.2),
])
def test_contradictory_constraint_parameters_raise(make) -> None:
    with pytest.raises(tq.InvalidInputError):
        make()


def test_wrong_sized_constraint_vectors_raise() -> None:
    state, task = _simple()
    for c in (tq.VelocityLimits(v_max=np.ones(3)), tq.AccelerationLimits(np.ones(3))):
        with pytest.raises(tq.InvalidInputError):
            tq.solve(state, [task], method="wqp", constraints=[c])


@pytest.mark.parametrize("dt", [0.0, -0.01, float("nan"), float("inf")])
@pytest.mark.parametrize("method", ["wqp", "hqp"])
def test_non_positive_dt_raises(dt: float, method: str) -> None:
    state, task = _simple()
    with pytest.raises(tq.InvalidInputError, match="dt"):
        tq.solve(state, [task], method=method, constraints=[tq.JointLimits()], dt=dt)


@pytest.mark.parametrize("damping", [-1e-3, float("nan"), float("inf")])
def test_bad_damping_raises(damping: float) -> None:
    state, task = _simple()
    with pytest.raises(tq.InvalidInputError, match="damping"):
        tq.solve(state, [task], method="hqp", damping=damping)


@pytest.mark.parametrize("method", ["wqp", "hqp"])
def test_unknown_backend_lists_the_valid_ones(method: str) -> None:
    state, task = _simple()
    with pytest.raises(tq.UnknownNameError) as err:
        tq.solve(state, [task], method=method, constraints=[tq.JointLimits()], backend="gurobi")
    message = str(err.value)
    assert "gurobi" in message
    for name in BACKENDS:
        assert name in message


def test_missing_backend_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    """The registry decides "installed" by importlib.util.find_spec: simulate quadprog missing there."""
    real = importlib.util.find_spec
    monkeypatch.setattr(bk, "_BACKENDS", {})
    monkeypatch.setattr(bk.importlib.util, "find_spec",
                        lambda name, *a: None if name == "quadprog" else real(name, *a))
    state, task = _simple()
    with pytest.raises(tq.BackendNotInstalledError, match=r"pip install taskqp\[quadprog\]") as err:
        tq.solve(state, [task], method="wqp", constraints=[tq.JointLimits()], backend="quadprog")
    assert isinstance(err.value, ImportError) and isinstance(err.value, tq.TaskqpError)
    assert "quadprog" not in available_backends()


def test_unknown_method_lists_the_valid_ones() -> None:
    state, task = _simple()
    with pytest.raises(tq.UnknownNameError) as err:
        tq.solve(state, [task], method="qp")
    for name in tq.METHODS:
        assert name in str(err.value)


def test_closed_forms_refuse_constraints() -> None:
    state, task = _simple()
    for method in ("dls", "nullspace", "pwdls"):
        with pytest.raises(tq.UnsupportedStackError, match="wqp"):
            tq.solve(state, [task], method=method, constraints=[tq.JointLimits()])


def test_bad_stack_and_constraint_objects_raise() -> None:
    state, task = _simple()
    with pytest.raises(tq.InvalidInputError):
        tq.solve(state, [], method="wqp")
    with pytest.raises(tq.InvalidInputError):
        tq.solve(state, [[]], method="hqp")
    with pytest.raises(tq.InvalidInputError):
        tq.solve(state, [task], method="hqp", constraints=["joint limits"])
