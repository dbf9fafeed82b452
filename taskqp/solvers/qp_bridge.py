"""From tasks and constraints to the array-level QPs: ``"wqp"`` (one weighted level) and ``"hqp"`` (hierarchy).

Solver workspaces live on the State (one cache per method and backend), so a control loop that reuses its
State warm-starts every step without the user holding solver objects.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from .._checks import LazyList
from ..constraints.base import ConstraintRows
from ..exceptions import InvalidInputError
from ..tasks.avoidance import AvoidanceTask, AvoidanceTerms
from ..tasks.posture import PostureTask
from .backends import DEFAULT_BACKEND, OPTIMAL, WorkspaceCache, get_backend
from .hqp import HARD_LEVEL, Level, solve_hierarchy
from .qp import LinearConstraints, LSQTerm, solve_weighted

if TYPE_CHECKING:
    from ..state import State
    from ..tasks.base import Task, TaskTerms


def workspace_cache(state: State, method: str, backend: str | None) -> WorkspaceCache:
    """The State's solver workspaces for ``method`` and ``backend`` (shared by the general and the cached path)."""
    caches: dict[tuple[str, str], WorkspaceCache] = state.__dict__.setdefault("_qp_caches", {})
    name = backend or DEFAULT_BACKEND
    key = (method, name)
    if key not in caches:
        caches[key] = WorkspaceCache(get_backend(name))
    return caches[key]


class ContradictoryBoundsError(Exception):
    """The intersected bounds of several constraints are empty for some joints."""

    def __init__(self, joints: list[str], lb: np.ndarray, ub: np.ndarray) -> None:
        self.joints, self.lb, self.ub = joints, lb, ub
        super().__init__(", ".join(joints))


def _hard(rows: list[ConstraintRows], state: State) -> LinearConstraints | None:
    """Stack the constraints' rows and intersect their bounds (ContradictoryBoundsError when empty).

    The constraints built their rows from validated parameters, so the result is assembled without
    re-validation (this runs every control step).
    """
    if not rows:
        return None
    with_rows = [r for r in rows if r.G.shape[0]]
    if len(with_rows) == 1:
        G, lower, upper, names = with_rows[0].G, with_rows[0].lower, with_rows[0].upper, with_rows[0].names
    elif with_rows:
        G = np.vstack([r.G for r in with_rows])
        lower = np.concatenate([r.lower for r in with_rows])
        upper = np.concatenate([r.upper for r in with_rows])
        names = LazyList(lambda: [n for r in with_rows for n in r.names])
    else:
        nv = state.robot.nv
        G, lower, upper, names = np.zeros((0, nv)), np.zeros(0), np.zeros(0), []
    lb = ub = None
    for r in rows:
        if r.lb is not None:
            lb = r.lb if lb is None else np.maximum(lb, r.lb)
            ub = r.ub if ub is None else np.minimum(ub, r.ub)
    if lb is not None and not (lb <= ub).all():
        bad = [state.robot.joint_names[i] for i in np.flatnonzero(~(lb <= ub))]
        raise ContradictoryBoundsError(bad, lb, ub)
    if G.shape[0] and (not math.isfinite(G.sum()) or np.isnan(lower).any() or np.isnan(upper).any()):
        raise InvalidInputError(f"constraint rows hold NaN or inf: {list(names)}")
    out = object.__new__(LinearConstraints)
    out.G, out.lower, out.upper, out.lb, out.ub = G, lower, upper, lb, ub
    out.names = names
    out.bound_names = state.robot.joint_names if lb is not None else None
    return out


def _inequality_rows(task: AvoidanceTask, t: AvoidanceTerms, nv: int) -> LinearConstraints:
    """``J_do q̇ ≥ ẋ_o`` for the critical points inside d_m (avoid only when needed)."""
    inside = t.critical.distance < task.d_m if t.critical is not None else np.zeros(0, bool)
    if t.rows_per_point != 1:
        inside = np.repeat(inside, t.rows_per_point)
    G = t.jacobian[inside].reshape(-1, nv)
    names = [n for n, keep in zip(t.names, inside, strict=True) if keep]
    return LinearConstraints(G, t.velocity[inside], np.full(G.shape[0], np.inf), names=names)


def _term(task: Task, t: TaskTerms) -> LSQTerm:
    return LSQTerm(t.jacobian, t.velocity, t.weights, task.name)


def _fast_wqp(nv: int, levels: list[list[Task]], terms: list[list[TaskTerms]], hard: LinearConstraints | None,
              damping: float, cache: WorkspaceCache) -> tuple[np.ndarray, str, list[str]] | None:
    """The control-loop path of "wqp": normal equations and one warm-started workspace call, no re-validation.

    Returns None (the caller takes the general path, which also diagnoses infeasibility) when the stack has
    inequality tasks, when there are no hard constraints, or when the solver does not report an optimum.
    """
    if hard is None or hard.is_empty:
        return None
    N = np.zeros((nv, nv))
    diagonal = np.full(nv, damping * damping)
    r = np.zeros(nv)
    for level, level_terms in zip(levels, terms, strict=True):
        for task, t in zip(level, level_terms, strict=True):
            if isinstance(task, AvoidanceTask) and task.inequality:
                return None
            if isinstance(task, PostureTask):  # J = I: w on the diagonal, w ẋ on the right-hand side
                diagonal += t.weights
                r += t.weights * t.velocity
            elif t.jacobian.shape[0]:
                AtW = t.jacobian.T * t.weights
                N += AtW @ t.jacobian
                r += AtW @ t.velocity
    N.flat[:: nv + 1] += diagonal
    if not np.isfinite(N.sum() + r.sum()):
        return None
    box = hard.lb is not None
    workspace = cache.get(0, nv, hard.m, 0, box)
    result = workspace.solve(N, -r, hard.G, hard.upper, hard.lower, hard.lb, hard.ub, check=False)
    if result.status != OPTIMAL:
        return None
    x = result.x
    return x, "ok", lambda: hard.active(x)


def solve_qp(state: State, method: str, levels: list[list[Task]], terms: list[list[TaskTerms]],
             rows: list[ConstraintRows], damping: float, backend: str | None,
             info: dict[str, Any]) -> tuple[np.ndarray, str, list[str]]:
    """Solve with ``"wqp"`` or ``"hqp"``; returns (q̇, status, binding rows) and fills ``info``."""
    nv = state.robot.nv
    try:
        hard = _hard(rows, state)
    except ContradictoryBoundsError as empty:  # e.g. acceleration limits that cannot reach the velocity limits
        info.update(level="hard constraints", rows=empty.joints, problem={"lb": empty.lb, "ub": empty.ub},
                    reason="the joint bounds of the constraints do not intersect; fallback: zero velocity")
        return np.zeros(nv), "infeasible", []
    cache = workspace_cache(state, method, backend)
    if method == "wqp":
        fast = _fast_wqp(nv, levels, terms, hard, damping, cache)
        if fast is not None:
            info["path"] = "qp"
            return fast
        lsq, extra = [], []
        for level, level_terms in zip(levels, terms, strict=True):
            for task, t in zip(level, level_terms, strict=True):
                if isinstance(task, AvoidanceTask) and task.inequality:
                    extra.append(_inequality_rows(task, t, nv))  # type: ignore[arg-type]
                elif t.jacobian.shape[0]:
                    lsq.append(_term(task, t))
        constraints = LinearConstraints.stack([hard, *extra], nv) if (hard is not None or extra) else None
        workspace = None
        if constraints is not None and not constraints.is_empty:
            workspace = cache.get(0, nv, constraints.m, 0, constraints.has_bounds)
        result = solve_weighted(lsq, nv, damping, constraints, cache.backend, workspace)
        info["path"] = result.info.get("path")
        status = "ok" if result.status == OPTIMAL else result.status
        if result.status != OPTIMAL:
            info.update(level=0, rows=result.info.get("rows", []), problem=result.info.get("problem"),
                        least_violating=result.info.get("least_violating"))
        x = result.x
        active = (lambda: constraints.active(x)) if constraints is not None and result.ok else []
        return x, status, active
    hqp_levels = []
    for level, level_terms in zip(levels, terms, strict=True):
        lsq, ineq = [], []
        for task, t in zip(level, level_terms, strict=True):
            if isinstance(task, AvoidanceTask) and task.inequality:
                ineq.append(_inequality_rows(task, t, nv))  # type: ignore[arg-type]
            elif t.jacobian.shape[0]:
                lsq.append(_term(task, t))
        inequalities = LinearConstraints.stack(ineq, nv) if ineq else None
        hqp_levels.append(Level(lsq, inequalities, "+".join(task.name for task in level)))
    result = solve_hierarchy(hqp_levels, nv, damping, hard, cache.backend, cache)
    info["paths"] = result.info.get("paths")
    info["level_residuals"] = result.residuals
    if result.status != OPTIMAL:
        level = result.failed_level
        info.update(level="hard constraints" if level == HARD_LEVEL else level, rows=result.failed_rows,
                    problem=result.problem)
        return result.x, result.status, []
    active = list(result.active_hard) + [name for level_active in result.active for name in level_active]
    return result.x, "ok", active
