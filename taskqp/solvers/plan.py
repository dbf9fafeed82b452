"""Cached solve plans: the control-loop path of ``tq.solve`` for ``"wqp"`` and ``"hqp"``.

A plan is built on the first call for a (State, method, backend) and kept in the State. It records the stack's
task objects, the constraint objects and the robot, and holds preallocated row buffers, resolved frame rows and
the solver workspaces. Each later call checks cheaply that the stack, the constraints and the robot are the same
objects (task parameters such as targets, gains and weights are read afresh every step), fills the rows of the
known task types and constraints with compiled kernels (``_assembly``) and solves:

- ``"wqp"``: the normal equations of the weighted level; when the unconstrained minimiser already satisfies
  every bound and row it is the QP's solution, else one warm-started solver call on the same QP as the general
  path (an inequality AvoidanceTask's rows join the hard rows, as there);
- ``"dls"`` (λ ≥ 1e-3, no constraints): the same normal equations, the closed form of ``solve``'s ``_dls``;
- ``"hqp"``: the levels of ``solve_hierarchy`` (same SVD rank decisions, damping floors, bound widening,
  inequality tasks as soft rows with one slack each, relaxed by their optimal slack for the levels below), the
  solver called only for the levels whose unconstrained minimiser violates a row or bound.

Other Task subclasses are evaluated with ``task.evaluate(state)``; other constraints through ``rows``. Anything
the plan does not cover (robots with nq ≠ nv, a solver status other than optimal, non-finite or contradictory
data, an inequality task in "dls") returns None: the caller then runs the general path, which also diagnoses
infeasibility or raises. Results equal the general path's to solver precision; where a level's free directions
have a curvature of only λ² (tiny damping with several bounds active) rounding alone can move q̇ by ~1e-3
there, in either path.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin
from numba.core.errors import NumbaError

from .._checks import LazyList
from ..constraints.base import Constraint, ConstraintRows, StepContext, unbounded
from ..constraints.collision import CollisionConstraint
from ..constraints.joint_limits import JointLimits
from ..exceptions import TaskqpError
from ..tasks.avoidance import AvoidanceTask
from ..tasks.base import Task
from ..tasks.frame import FrameTask
from ..tasks.joint import JointTask
from ..tasks.orientation import OrientationTask
from ..tasks.position import PositionTask
from ..tasks.posture import PostureTask
from . import _assembly as asm
from .backends import DEFAULT_BACKEND, OPTIMAL, DaqpWorkspace, WorkspaceCache
from .qp import LinearConstraints

if TYPE_CHECKING:
    from ..state import State

_KEY = "_solve_plans"
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_FRAME, _POSTURE, _JOINT, _GENERIC, _INEQUALITY = range(5)
_JL, _COLL, _OTHER = range(3)
_FRAME_TYPES = (FrameTask, PositionTask, OrientationTask)
_PATHS = ("closed_form", "qp", "fixed")
_RANK_TOL = 1e-9  # solve_hierarchy's default rank_tol, as the general path uses it
_NO_ZS = np.zeros(0)
_FAILURES = (TaskqpError, TypeError, ValueError, IndexError, AttributeError, NumbaError)

#: (q̇, residuals, active, halted, info) of a successful cached solve.
FastResult = tuple[np.ndarray, Callable[[], dict[str, float]], Callable[[], list[str]], bool, dict[str, Any]]


def solve_cached(state: State, stack: Any, method: str, constraints: Sequence[Constraint], damping: float | None,
                 backend: str | None, dt: float, qdot_previous: np.ndarray | None,
                 cache: Callable[[State, str, str | None], WorkspaceCache], default_damping: float
                 ) -> FastResult | None:
    """Solve ``stack`` with the State's cached plan (built or rebuilt when needed); None: take the general path.

    ``cache`` gives the solver workspaces shared with the general path; ``default_damping`` is λ when
    ``damping`` is None.
    """
    if type(constraints) is not tuple and type(constraints) is not list:
        return None
    if damping is None:
        lam = default_damping
    elif type(damping) is float and 0.0 <= damping < math.inf:
        lam = damping
    else:
        return None  # let the general path validate it
    if not (type(dt) is float and 0.0 < dt < math.inf):
        return None
    plans: dict[tuple[str, str], _Plan] | None = state.__dict__.get(_KEY)
    if plans is None:
        plans = state.__dict__[_KEY] = {}
    key = (method, backend or DEFAULT_BACKEND)
    plan = plans.get(key)
    if plan is None or not plan.matches(state, stack, constraints):
        try:
            plan = _Plan(state, stack, constraints, method, backend, cache)
        except _FAILURES:
            plans.pop(key, None)
            return None  # the general path raises the proper error
        plans[key] = plan
    if not plan.supported:
        return None
    try:
        return plan.solve(state, lam, dt, qdot_previous)
    except _FAILURES:
        return None


class _Plan:
    """What does not change between the steps of one stack: layout, buffers, constant rows, workspaces."""

    def __init__(self, state: State, stack: Any, constraints: Sequence[Constraint], method: str,
                 backend: str | None, cache: Callable[[State, str, str | None], WorkspaceCache]) -> None:
        from ..solve import normalize_stack  # the stack rules of solve() (a late import: solve imports this)

        robot = state.robot
        self.robot = robot
        self.method = method
        self.levels = normalize_stack(stack)
        self.constraints = tuple(constraints)
        for c in self.constraints:
            if not isinstance(c, Constraint):
                raise TypeError("not a constraint")
        self.nv = nv = robot.nv
        self.supported = robot.nq == nv
        self.workspaces = cache(state, method, backend)
        self.entries: list[list[Any]] = []  # per task: [kind, task, level, r0, m, extra]
        self.avoidance = [t for level in self.levels for t in level if isinstance(t, AvoidanceTask)]
        self.avoidance_modes = [(t, bool(t.inequality)) for t in self.avoidance]
        for k, level in enumerate(self.levels):
            for task in level:
                kind = _GENERIC
                extra: Any = None
                m = -1
                if type(task) in _FRAME_TYPES:
                    kind, rows = _FRAME, np.asarray(task._rows, dtype=np.int64)
                    m = rows.shape[0]
                    extra = (rows, bool((rows >= 3).any()), bool(task._all_rows))
                elif type(task) is PostureTask:
                    kind, m = _POSTURE, nv
                elif type(task) is JointTask:
                    idx = task._indices(state)[0]
                    kind, m, extra = _JOINT, int(idx.shape[0]), np.asarray(idx, dtype=np.int64)
                elif isinstance(task, AvoidanceTask) and task.inequality:
                    kind, m = _INEQUALITY, 0  # soft rows of its level, no least-squares rows
                self.entries.append([kind, task, k, 0, m, extra])
        self.has_generic = any(e[0] == _GENERIC for e in self.entries)
        self.has_inequalities = any(e[0] == _INEQUALITY for e in self.entries)
        self._soft: list[tuple[int, np.ndarray, np.ndarray, np.ndarray, Sequence[str]]] = []
        self.cons: list[tuple[int, Constraint]] = []
        joint_limits = False
        for c in self.constraints:
            if type(c) is JointLimits and not joint_limits:
                joint_limits = True
                self.cons.append((_JL, c))
            elif type(c) is CollisionConstraint:
                self.cons.append((_COLL, c))
            else:
                self.cons.append((_OTHER, c))
        self.inf_lb = np.full(nv, -math.inf)
        self.inf_ub = np.full(nv, math.inf)
        self.no_rows = (np.zeros((0, nv)), np.zeros(0), np.zeros(0))
        self.gains: dict[int, tuple[float, np.ndarray]] = {}
        self.zero_ff: dict[int, np.ndarray] = {}
        self.H = np.zeros((nv, nv))
        self.f = np.zeros(nv)
        self.x = np.zeros(nv)
        K = len(self.levels)
        self.Z = np.zeros((nv, nv))
        self.Vt = np.zeros((nv, nv))
        self.meta = np.zeros(asm.META_SIZE, dtype=np.int64)
        self.paths = np.zeros(K, dtype=np.int64)
        self.ranks = np.zeros(K, dtype=np.int64)
        self.level_res = np.zeros(K)
        self.no_istarts = np.zeros(K + 1, dtype=np.int64)  # no inequality rows at any level
        self.layout: tuple[int, ...] = ()
        self._last_vel = np.zeros(0)
        self.qp_buffers: tuple[np.ndarray, ...] | None = None
        if not self.has_generic:
            self._set_layout([e[4] for e in self.entries])

    # -- validation -------------------------------------------------------------------------------------------
    def matches(self, state: State, stack: Any, constraints: Sequence[Constraint]) -> bool:
        """Same robot, same task objects level by level, same constraint objects (cheap identity checks)."""
        if state.robot is not self.robot:
            return False
        levels = self.levels
        if isinstance(stack, Task):
            if len(levels) != 1 or len(levels[0]) != 1 or levels[0][0] is not stack:
                return False
        else:
            if (type(stack) is not list and type(stack) is not tuple) or len(stack) != len(levels):
                return False
            for item, level in zip(stack, levels, strict=True):
                if type(item) is list or type(item) is tuple:
                    if len(item) != len(level):
                        return False
                    for a, b in zip(item, level, strict=True):
                        if a is not b:
                            return False
                elif len(level) != 1 or level[0] is not item:
                    return False
        for task, inequality in self.avoidance_modes:  # an AvoidanceTask switched between equality and inequality
            if bool(task.inequality) != inequality:
                return False
        mine = self.constraints
        if len(constraints) != len(mine):
            return False
        return all(a is b for a, b in zip(constraints, mine, strict=True))

    def _set_layout(self, sizes: list[int]) -> None:
        """Row offsets per task and per level; the row buffers with the constant rows (posture, joints)."""
        nv = self.nv
        self.layout = tuple(sizes)
        M = sum(sizes)
        self.M = M
        self.Jr = np.zeros((M, nv))
        self.w = np.zeros(M)
        self.unit = np.full(M, -1, dtype=np.int64)
        starts = np.zeros(len(self.levels) + 1, dtype=np.int64)
        r0 = 0
        for e, m in zip(self.entries, sizes, strict=True):
            e[3], e[4] = r0, m
            if e[0] == _POSTURE:
                self.Jr[r0:r0 + m] = np.eye(nv)
                self.unit[r0:r0 + m] = np.arange(nv)
            elif e[0] == _JOINT:
                self.Jr[r0 + np.arange(m), e[5]] = 1.0
                self.unit[r0:r0 + m] = e[5]
            r0 += m
            starts[e[2] + 1] = r0
        for k in range(1, len(starts)):  # levels whose tasks have no rows end where the previous one ends
            starts[k] = max(starts[k], starts[k - 1])
        self.starts = starts

    def _gain(self, task: Task, m: int) -> np.ndarray:
        """The task gain as one value per row (a scalar gain's vector is cached)."""
        g = task._gain
        if type(g) is float:
            cached = self.gains.get(id(task))
            if cached is None or cached[0] != g or cached[1].shape[0] != m:
                cached = self.gains[id(task)] = (g, np.full(m, g))
            return cached[1]
        value = task.gain_for(m)
        return np.full(m, value) if np.ndim(value) == 0 else np.asarray(value, dtype=float)

    def _zeros(self, m: int) -> np.ndarray:
        z = self.zero_ff.get(m)
        if z is None:
            z = self.zero_ff[m] = np.zeros(m)
            z.flags.writeable = False
        return z

    # -- one step ---------------------------------------------------------------------------------------------
    def solve(self, state: State, lam: float, dt: float, qdot_previous: np.ndarray | None) -> FastResult | None:
        """q̇ and the Solution parts at ``state``, or None (take the general path)."""
        if self.method == "dls" and self.has_inequalities:
            return None  # the general path says why a closed form cannot take an inequality task
        terms = self._fill(state)
        if terms is None:
            return None
        hard = self._hard(state, dt, qdot_previous)
        if hard is None:
            return None
        soft = self._soft
        if self.method == "dls":  # the normal equations of the weighted rows, as solve's _dls for λ ≥ 1e-3
            out = self._wqp(lam * lam, hard)
            info: dict[str, Any] = {}
        elif self.method == "wqp":
            if soft:  # "wqp" keeps the inequality tasks' rows as hard rows, after the constraints'
                hard = _append_rows(hard, soft)
            out = self._wqp(lam * lam, hard)
            info = {"path": "qp" if hard[6] else "closed_form"}
        else:
            out = self._hqp(lam * lam, hard, soft)
            info = {}
        if out is None:
            return None
        x, extra = out
        info.update(extra)
        resid = terms

        def residuals() -> dict[str, float]:
            return {name: float(np.linalg.norm(J() @ x - v)) for name, J, v in resid}

        snapshot = hard
        levels_soft = soft if self.method == "hqp" else []

        def active() -> list[str]:
            G, lower, upper, names, lb, ub, _ = snapshot
            lc = object.__new__(LinearConstraints)
            lc.G, lc.lower, lc.upper = G, lower, upper
            has_box = lb is not None
            lc.lb, lc.ub = lb, ub
            lc.names = names
            lc.bound_names = self.robot.joint_names if has_box else None
            out = lc.active(x)
            for _, Gs, lo, hi, row_names in levels_soft:  # then each level's binding inequality rows
                out += LinearConstraints(Gs, lo, hi, names=list(row_names)).active(x)
            return out

        halted = any(task.halts(state) for task in self.avoidance)
        return x, residuals, active, halted, info

    def _fill(self, state: State) -> list[tuple[str, Callable[[], np.ndarray], np.ndarray]] | None:
        """Every task's rows into the buffers; per task (name, J getter, ẋ) for the lazy residuals."""
        generic = None
        if self.has_generic:
            generic = {}
            sizes = []
            nv = self.nv
            for e in self.entries:
                if e[0] == _GENERIC:
                    t = e[1].evaluate(state)
                    J, v = t.jacobian, t.velocity
                    if (type(J) is not np.ndarray or J.ndim != 2 or J.shape[1] != nv or type(v) is not np.ndarray
                            or v.shape != (J.shape[0],) or np.shape(t.weights) != v.shape):
                        return None  # the general path raises on a malformed task
                    generic[id(e)] = t
                    sizes.append(J.shape[0])
                else:
                    sizes.append(e[4])
            if tuple(sizes) != self.layout:
                self._set_layout(sizes)
        M = self.M
        err = np.empty(M)
        vel = self._last_vel = np.empty(M)
        Jr, w = self.Jr, self.w
        model, data = state.model, state.data
        frames = state.frame_placements()
        out: list[tuple[str, Callable[[], np.ndarray], np.ndarray]] = []
        self._soft = []
        for e in self.entries:
            kind, task, level, r0, m, extra = e
            r1 = r0 + m
            mf = task.max_feedback
            mf = math.inf if mf is None else float(mf)
            if kind == _FRAME:
                rows, needs_rot, all_rows = extra
                fid = task._frame_id(state)
                target, rotation = task.targets(state)
                J6 = pin.getFrameJacobian(model, data, fid, _LWA)
                asm.frame_rows(J6, rows, frames[fid], target, rotation, needs_rot, task.target_velocity,
                               self._gain(task, m), mf, float(task.weight), Jr, w, err, vel, r0)
                task.last_error = err[r0:r1]
                getter = (lambda J6=J6: J6) if all_rows else (lambda J6=J6, rows=rows: J6[rows])
                out.append((task.name, getter, vel[r0:r1]))
            elif kind == _INEQUALITY:
                t = task.evaluate(state)
                if not self._soft_rows(task, t, level):
                    return None
                out.append((task.name, lambda J=t.jacobian: J, t.velocity))
            elif kind == _GENERIC:
                t = generic[id(e)]  # type: ignore[index]
                Jr[r0:r1] = t.jacobian
                vel[r0:r1] = t.velocity
                w[r0:r1] = t.weights
                out.append((task.name, lambda J=t.jacobian: J, t.velocity))
            else:
                e_task = task.compute_error(state)
                if kind == _POSTURE:
                    ff = task.target_velocity
                    if ff is None:
                        ff = self._zeros(m)
                    elif ff.shape != (m,):
                        return None
                else:
                    ff = self._zeros(m)
                if e_task.shape != (m,):
                    return None
                asm.vector_rows(e_task, ff, self._gain(task, m), mf, float(task.weight), w, err, vel, r0)
                task.last_error = e_task
                J = task.compute_jacobian(state)
                out.append((task.name, lambda J=J: J, vel[r0:r1]))
        return out

    def _soft_rows(self, task: AvoidanceTask, t: Any, level: int) -> bool:
        """An inequality AvoidanceTask's rows ``J_do q̇ ≥ ẋ_o`` for its points inside d_m (as the general
        path's ``_inequality_rows``), kept for its level; False when the terms are malformed."""
        nv = self.nv
        J, v = t.jacobian, t.velocity
        if (type(J) is not np.ndarray or J.ndim != 2 or J.shape[1] != nv or type(v) is not np.ndarray
                or v.shape != (J.shape[0],) or t.critical is None):
            return False
        inside = t.critical.distance < task.d_m
        if t.rows_per_point != 1:
            inside = np.repeat(inside, t.rows_per_point)
        if inside.shape != v.shape:
            return False
        G = np.ascontiguousarray(J[inside])
        names = t.names
        row_names = LazyList(lambda: [n for n, keep in zip(names, inside, strict=True) if keep], G.shape[0])
        self._soft.append((level, G, np.ascontiguousarray(v[inside]), unbounded(G.shape[0]), row_names))
        return True

    def _hard(self, state: State, dt: float, qdot_previous: np.ndarray | None) -> tuple | None:
        """(G, lower, upper, names, lb, ub, has_hard) of the hard constraints at this step (fresh arrays)."""
        nv = self.nv
        lb0, ub0 = self.inf_lb, self.inf_ub
        joint_limits: JointLimits | None = None
        n_bounds = 0
        parts: list[tuple[np.ndarray, np.ndarray, np.ndarray, Sequence[str]]] = []
        context: StepContext | None = None
        generic_rows = False
        for kind, c in self.cons:
            if kind == _JL:
                joint_limits = c  # type: ignore[assignment]
                n_bounds += 1
            elif kind == _COLL:
                parts.append(c.damper(state))  # type: ignore[attr-defined]
            else:
                if context is None:
                    context = StepContext(dt, qdot_previous)
                cr: ConstraintRows = c.rows(state, context)
                if cr.G.shape[0]:
                    G = np.ascontiguousarray(cr.G, dtype=float)
                    if G.shape[1] != nv:
                        return None
                    parts.append((G, np.asarray(cr.lower, float), np.asarray(cr.upper, float), cr.names))
                    generic_rows = True
                if cr.lb is not None:
                    lb, ub = np.asarray(cr.lb, dtype=float), np.asarray(cr.ub, dtype=float)
                    if lb.shape != (nv,) or ub.shape != (nv,):
                        return None
                    if lb0 is self.inf_lb:
                        lb0, ub0 = lb, ub
                    else:
                        lb0, ub0 = np.maximum(lb0, lb), np.minimum(ub0, ub)
                    n_bounds += 1
        has_box = n_bounds > 0
        lb = ub = None
        if has_box:
            lb, ub = np.empty(nv), np.empty(nv)
            jl = joint_limits is not None
            scale = joint_limits.gain / dt if jl else 0.0  # type: ignore[union-attr]
            robot = self.robot
            if not asm.hard_bounds(lb0, ub0, jl, scale, state.q, robot.q_min, robot.q_max, lb, ub):
                return None  # contradictory bounds or NaN: the general path reports it
        if not parts:
            G, lower, upper = self.no_rows
            names: Sequence[str] = []
        elif len(parts) == 1:
            G, lower, upper, names = parts[0]
        else:
            G = np.concatenate([p[0] for p in parts])
            lower = np.concatenate([p[1] for p in parts])
            upper = np.concatenate([p[2] for p in parts])
            names = LazyList(lambda: [n for p in parts for n in p[3]])
        if generic_rows and (lower.shape != (G.shape[0],) or upper.shape != (G.shape[0],)
                             or not asm.rows_finite(G, lower, upper)):
            return None
        return G, lower, upper, names, lb, ub, bool(has_box or G.shape[0])

    # -- the solvers ------------------------------------------------------------------------------------------
    def _wqp(self, lam2: float, hard: tuple) -> tuple[np.ndarray, dict[str, Any]] | None:
        G, lower, upper, _, lb, ub, has_hard = hard
        has_box = lb is not None
        x = np.empty(self.nv)
        code = asm.wqp_solve(self.Jr, self._last_vel, self.w, self.unit, lam2, lb if has_box else self.inf_lb,
                             ub if has_box else self.inf_ub, has_box, G, lower, upper, self.H, self.f, x)
        if code == asm.SOLVED:
            return x, {}
        if code != asm.NEED_QP or not has_hard:
            return None
        ws = self.workspaces.get(0, self.nv, G.shape[0], 0, has_box)
        if has_box and type(ws) is DaqpWorkspace:  # the lean call: no result object, None unless optimal
            x = ws.solve_optimum(self.H, self.f, G, upper, lower, lb, ub)
            return None if x is None or not math.isfinite(x.sum()) else (x, {})
        res = ws.solve(self.H, self.f, G, upper, lower, lb, ub, check=False)
        if res.status != OPTIMAL or not math.isfinite(res.x.sum()):
            return None
        return res.x, {}

    def _hqp(self, lam2: float, hard: tuple, soft: list) -> tuple[np.ndarray, dict[str, Any]] | None:
        G, lower, upper, _, lb, ub, has_hard = hard
        has_box = lb is not None
        nv = self.nv
        if not has_box:
            lb, ub = self.inf_lb, self.inf_ub
        K = len(self.levels)
        Gi, lower_i, upper_i, istarts = self._level_rows(soft, K)
        mi = Gi.shape[0]
        n_rows = G.shape[0] + nv + 2 * mi  # hard rows, bounds as rows, relaxed rows above, this level's rows
        n_vars = nv + mi
        q = self.qp_buffers
        if q is None or q[3].shape[0] != n_rows or q[1].shape[0] != n_vars:  # a level's QP for the solver
            q = self.qp_buffers = (np.empty(n_vars * n_vars), np.empty(n_vars), np.empty(n_rows * n_vars),
                                   np.empty(n_rows), np.empty(n_rows), np.empty(n_vars), np.empty(n_vars),
                                   np.empty((mi, nv)), np.empty(mi), np.empty(mi))
        qH, qg, qC, qlo, qhi, qlb, qub, RG, Rlo, Rhi = q
        meta = self.meta
        args = (self.Jr, self._last_vel, self.w, self.starts, lam2, _RANK_TOL, lb, ub, has_hard, has_box, G, lower,
                upper, Gi, lower_i, upper_i, istarts, RG, Rlo, Rhi, self.x, self.Z, self.Vt, meta, self.paths,
                self.ranks, qH, qg, qC, qlo, qhi, qlb, qub)
        code = asm.hqp_run(*args, 0, _NO_ZS)
        while 0 <= code < K:
            nq, nS, boxz = int(meta[asm.M_NQ]), int(meta[asm.M_NS]), bool(meta[asm.M_BOXZ])
            ws = self.workspaces.get(code, nq, nS, 0, boxz)
            # copies: daqp keeps pointers to the arrays it was set up with, and the buffers are reused
            res = ws.solve(qH[:nq * nq].reshape(nq, nq).copy(), qg[:nq].copy(), qC[:nS * nq].reshape(nS, nq).copy(),
                           qhi[:nS].copy(), qlo[:nS].copy(), qlb[:nq].copy() if boxz else None,
                           qub[:nq].copy() if boxz else None, check=False)
            if res.status != OPTIMAL:
                return None
            code = asm.hqp_run(*args, code + 1, res.x)
        if code != K:
            return None
        x = self.x.copy()
        if not math.isfinite(x.sum()):
            return None
        asm.residual_norms(self.Jr, self._last_vel, self.starts, x, self.level_res)
        return x, {"paths": [_PATHS[p] for p in self.paths.tolist()], "level_residuals": self.level_res.tolist()}

    def _level_rows(self, soft: list, K: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The inequality tasks' rows stacked level by level (level k: rows istarts[k]:istarts[k+1])."""
        nv = self.nv
        if not soft:
            return self.no_rows[0], self.no_rows[1], self.no_rows[2], self.no_istarts
        istarts = np.zeros(K + 1, dtype=np.int64)
        for level, Gs, _, _, _ in soft:
            istarts[level + 1] += Gs.shape[0]
        np.cumsum(istarts, out=istarts)
        order = sorted(soft, key=lambda part: part[0])  # stable: task order inside a level
        if len(order) == 1:
            return order[0][1], order[0][2], order[0][3], istarts
        return (np.concatenate([p[1] for p in order]).reshape(-1, nv), np.concatenate([p[2] for p in order]),
                np.concatenate([p[3] for p in order]), istarts)


def _append_rows(hard: tuple, soft: list) -> tuple:
    """The hard constraints with the inequality tasks' rows after them (the general "wqp" path's order)."""
    G, lower, upper, names, lb, ub, _ = hard
    parts = [p for p in soft if p[1].shape[0]]
    if not parts:
        return hard
    G = np.concatenate([G, *[p[1] for p in parts]])
    lower = np.concatenate([lower, *[p[2] for p in parts]])
    upper = np.concatenate([upper, *[p[3] for p in parts]])
    head = names
    all_names = LazyList(lambda: [*head, *[n for p in parts for n in p[4]]], G.shape[0])
    return G, lower, upper, all_names, lb, ub, True
