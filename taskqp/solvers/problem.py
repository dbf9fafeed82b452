"""One problem object per stack: the row layout, the row buffers and the solver workspaces of ``"wqp"``,
``"hqp"`` and the normal equations of ``"dls"``.

Built fresh (``tq.solve(..., reuse=False)``) it is the general path; kept for the next step of a control loop it
is the fast path: the same code either way. A kept problem is reused only for the same robot, the same task
and constraint objects in the same places; everything a task or constraint computes is written again every step
(``Task.write_rows``, ``Constraint.write_rows``), so no parameter change can go stale. The layout follows the
tasks' row counts and is rebuilt when they change. Problems are kept per State in a weak mapping (a freed State
takes its problems with it; a copy of a State starts without any).

When the hard constraints cannot all hold, the problem is solved again with its rows relaxed to their least
violation (the elastic problem ``min Σ (w_i s_i)²`` subject to the relaxed rows and the bounds, i.e. the slacks
ranked above every task; a collision pair's weight grows as it nears d_s), bounds kept hard; joint position
bounds (``Constraint.bounds_relaxable``) are relaxed only when the bounds alone contradict each other, and then
joint by joint by the least amount (``info["relaxed_joints"]``). The status is then ``"relaxed"`` and
``info["relaxed"]`` names the rows. A collision pair already inside its safety distance d_s also gives
``"relaxed"`` (the constraint d ≥ d_s does not hold at that state; its damper row asks for recovery), with
``info["breached"]``.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from .._checks import LazyList
from ..constraints.base import Constraint, ConstraintRows, StepContext, unbounded
from ..constraints.collision import CollisionConstraint
from ..exceptions import InvalidInputError
from ..tasks.avoidance import AvoidanceTask
from ..tasks.base import Task
from . import _fused_kernels as fk
from . import _kernels as kern
from .backends import DEFAULT_BACKEND, INFEASIBLE, OPTIMAL, WorkspaceCache, get_backend
from .fused import FusedRows, bound_steps, unfusable_reason
from .hqp import HierarchySolver
from .qp import LinearConstraints, WeightedSolver

if TYPE_CHECKING:
    from ..state import State

_RANK_TOL = 1e-9
_RELAX_TOL = 1e-7  # a row whose least-violation slack exceeds this (·(1 + |bound|)) counts as relaxed
_RELAX_MARGIN = 1e-9  # relaxed bounds reach this far past the least-violating point (solver tolerance)
#: What a step's ``info`` keeps of the hierarchy solver's (fused or general path alike).
_HIERARCHY_INFO = ("paths", "level_residuals", "retried", "bound_excess")
_NO_ROWS = np.zeros(0)
_PROBLEMS: weakref.WeakKeyDictionary[Any, dict[tuple[str, str], Problem]] = weakref.WeakKeyDictionary()

#: (q̇, status, residuals, active, halted, info) of one solve.
Outcome = tuple[np.ndarray, str, Callable[[], dict[str, float]], Callable[[], list[str]], bool, dict[str, Any]]


def normalize_stack(stack: Sequence[Any]) -> list[list[Task]]:
    """The stack as a list of levels, each a non-empty list of tasks (first level highest)."""
    if isinstance(stack, Task):
        return [[stack]]
    if not isinstance(stack, list | tuple) or not stack:
        raise InvalidInputError("stack: expected a non-empty list of tasks or of lists of tasks (levels)")
    levels = []
    for item in stack:
        level = list(item) if isinstance(item, list | tuple) else [item]
        if not level:
            raise InvalidInputError("stack: an inner list (a level) is empty")
        for task in level:
            if not isinstance(task, Task):
                raise InvalidInputError(f"stack: expected tasks, received {type(task).__name__}")
        levels.append(level)
    return levels


def problem_for(state: State, stack: Any, constraints: Sequence[Constraint], method: str, backend: str | None,
                reuse: bool) -> Problem:
    """The State's kept problem for this stack (built when absent or different), or a fresh one."""
    if not reuse:
        return Problem(state.robot, stack, constraints, method, backend)
    kept = _PROBLEMS.get(state)
    if kept is None:
        kept = _PROBLEMS[state] = {}
    key = (method, backend or DEFAULT_BACKEND)
    problem = kept.get(key)
    if problem is None or not problem.matches(state.robot, stack, constraints):
        problem = kept[key] = Problem(state.robot, stack, constraints, method, backend)
    return problem


class Problem:
    """Layout, buffers and workspaces of one stack (see the module docstring)."""

    def __init__(self, robot: Any, stack: Any, constraints: Sequence[Constraint], method: str,
                 backend: str | None) -> None:
        self.robot = robot
        self.method = method
        self.levels = normalize_stack(stack)
        self.constraints = tuple(constraints)
        for c in self.constraints:
            if not isinstance(c, Constraint):
                raise InvalidInputError(f"constraints: expected taskqp constraints, received {type(c).__name__}")
        self.nv = nv = robot.nv
        self.cache = WorkspaceCache(get_backend(backend))
        self.tasks = [(task, k) for k, level in enumerate(self.levels) for task in level]
        self.task_list = [task for task, _ in self.tasks]
        self._is_avoidance = [isinstance(task, AvoidanceTask) for task, _ in self.tasks]
        self._kinds = [bound_kind(c) for c in self.constraints]
        self.avoidance = [task for task, _ in self.tasks if isinstance(task, AvoidanceTask)]
        self.collision = [c for c in self.constraints if isinstance(c, CollisionConstraint)]
        self.weighted = WeightedSolver(nv, self.cache)
        self.hierarchy = HierarchySolver(nv, len(self.levels), self.cache)
        self._no_lb, self._no_ub = np.full(nv, -math.inf), np.full(nv, math.inf)
        self._no_rows = np.zeros((0, nv))
        self.layout: tuple[int, ...] = ()
        self.bound_steps: list[tuple[str, np.ndarray, np.ndarray]] = []
        self.row_parts: list[ConstraintRows] = []
        self._set_layout([0] * len(self.tasks))
        # built-in tasks, joint limits and a collision constraint: their rows, bounds and ("wqp") the QP in one
        # compiled call ("hqp": then the hierarchy solver on them)
        self.fused: FusedRows | None = None
        if not self.avoidance and unfusable_reason(robot, self.task_list, self.constraints) is None:
            self.fused = FusedRows(robot, self.task_list, self.constraints)
            counts = np.cumsum([0] + [len(level) for level in self.levels])
            self._fused_level_starts = np.ascontiguousarray(self.fused.task_starts[counts])
            self._no_istarts = np.zeros(len(self.levels) + 1, dtype=np.int64)

    def matches(self, robot: Any, stack: Any, constraints: Sequence[Constraint]) -> bool:
        """Same robot, same task objects level by level, same constraint objects (identity checks)."""
        if robot is not self.robot:
            return False
        levels = self.levels
        if type(stack) is not list and type(stack) is not tuple:
            return isinstance(stack, Task) and len(levels) == 1 and len(levels[0]) == 1 and levels[0][0] is stack
        if len(stack) != len(levels):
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
        mine = self.constraints
        return len(constraints) == len(mine) and all(a is b for a, b in zip(constraints, mine, strict=True))

    def _set_layout(self, sizes: list[int]) -> None:
        nv = self.nv
        self.layout = tuple(sizes)
        M = sum(sizes)
        self.Jr = np.zeros((M, nv))
        self.vel = np.zeros(M)
        self.w = np.zeros(M)
        starts = np.zeros(len(self.levels) + 1, dtype=np.int64)
        self.views = []
        r0 = 0
        for (_, k), m in zip(self.tasks, sizes, strict=True):
            self.views.append((r0, r0 + m, self.Jr[r0:r0 + m], self.vel[r0:r0 + m], self.w[r0:r0 + m]))
            r0 += m
            starts[k + 1] = r0
        for k in range(1, len(starts)):  # levels whose tasks have no rows end where the previous one ends
            starts[k] = max(starts[k], starts[k - 1])
        self.starts = starts
        self.spans = [(task, v[0], v[1]) for (task, _), v in zip(self.tasks, self.views, strict=True)]
        self.task_starts = np.array([0] + [v[1] for v in self.views], dtype=np.int64)

    # -- rows --------------------------------------------------------------------------------------------------
    def write_task_rows(self, state: State) -> list[tuple[int, Any, AvoidanceTask]]:
        """Every task's equality rows into the buffers; returns (level, AvoidanceTerms, task) of the inequality
        AvoidanceTasks (their rows are soft rows of their level, not least-squares rows)."""
        nv = self.nv
        layout = self.layout
        evaluated: list[Any] = []
        soft: list[tuple[int, Any, AvoidanceTask]] = []
        pending = []  # (index, terms) of rows to write once the layout is known
        same = True
        views = self.views
        for i, (task, k) in enumerate(self.tasks):
            soft_task = self._is_avoidance[i] and cast(AvoidanceTask, task).inequality
            m = None if soft_task else task.row_count(state)
            if m is not None and same and m == layout[i]:  # the common case: rows written in place
                evaluated.append(None)
                view = views[i]
                task.write_rows(state, view[2], view[3], view[4])
                continue
            terms = None
            if m is None:
                terms = task.evaluate(state)
                J, v = terms.jacobian, terms.velocity
                if J.ndim != 2 or J.shape[1] != nv or v.shape != (J.shape[0],):
                    raise InvalidInputError(f"task {task.name!r}: Jacobian {J.shape} and velocity {v.shape} do not "
                                            f"fit nv = {nv}")
                if soft_task:
                    soft.append((k, terms, cast(AvoidanceTask, task)))
                    m = 0
                else:
                    m = J.shape[0]
            evaluated.append(terms)
            if same and m == layout[i]:
                self._write(task, self.views[i], terms, state)
            else:
                same = False
                pending.append((i, int(m)))
        if not same:
            sizes = list(layout[:pending[0][0]]) + [m for _, m in pending]
            self._set_layout(sizes)  # new buffers: every task writes its rows again (only when the sizes change)
            for i, (task, _) in enumerate(self.tasks):
                self._write(task, self.views[i], evaluated[i], state)
        self.eval_terms = evaluated
        return soft

    @staticmethod
    def _write(task: Task, view: tuple, terms: Any, state: State) -> None:
        _, _, J_out, v_out, w_out = view
        if terms is None:
            task.write_rows(state, J_out, v_out, w_out)
        elif J_out.shape[0]:
            J_out[...] = terms.jacobian
            v_out[...] = terms.velocity
            w_out[...] = terms.weights

    def weighted_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """The rows written by :meth:`write_task_rows` scaled by √weight (one weighted level)."""
        sw = np.sqrt(self.w)
        return self.Jr * sw[:, None], self.vel * sw

    def residual_getter(self, x: np.ndarray) -> Callable[[], dict[str, float]]:
        """‖J q̇ − ẋ‖ per task at x (the residual vector computed now, the norms on first access)."""
        norms = np.empty(len(self.spans))
        kern.residual_norms(self.Jr, self.vel, self.task_starts, x, norms)  # per task, now: the buffers are reused
        spans = self.spans
        evaluated = self.eval_terms

        def residuals() -> dict[str, float]:
            out = {}
            for i, ((task, r0, r1), terms) in enumerate(zip(spans, evaluated, strict=True)):
                if terms is not None and r1 == r0 and terms.jacobian.shape[0]:  # soft rows: not in the buffers
                    out[task.name] = float(np.linalg.norm(terms.jacobian @ x - terms.velocity))
                else:
                    out[task.name] = float(norms[i])
            return out

        return residuals

    def hard_rows(self, state: State, dt: float, qdot_previous: np.ndarray | None, skip_relaxable: bool = False
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, Sequence[str], np.ndarray, np.ndarray, bool,
                             list[dict[str, Any]], bool]:
        """(G, lower, upper, names, lb, ub, has_box, unprotected, empty box) of the constraints at this step."""
        nv = self.nv
        lb = self._no_lb.copy()
        ub = self._no_ub.copy()
        context = StepContext(dt, qdot_previous)
        parts: list[ConstraintRows] = []
        unprotected: list[dict[str, Any]] = []
        steps: list[tuple[str, np.ndarray, np.ndarray]] = []  # (kind, lb, ub) after each constraint: who binds
        self.bound_steps = steps
        last = len(self.constraints) - 1
        for i, c in enumerate(self.constraints):
            if skip_relaxable and c.bounds_relaxable:
                continue
            cr = c.write_rows(state, context, lb, ub)
            # the running bounds after each constraint (the last one's are lb, ub themselves, not written again)
            steps.append((self._kinds[i], lb, ub) if i == last else (self._kinds[i], lb.copy(), ub.copy()))
            if cr is not None:
                if cr.G.shape[0]:
                    parts.append(cr)
                if cr.unprotected:
                    unprotected.extend(cr.unprotected)
        box = kern.box_state(lb, ub) if self.constraints else kern.BOX_NONE
        has_box = box != kern.BOX_NONE
        self.row_parts = parts  # for the slack weights, read only when the rows cannot all hold
        names: Sequence[str]
        if not parts:
            G, lower, upper, names = self._no_rows, _NO_ROWS, _NO_ROWS, []
        elif len(parts) == 1:
            G, lower, upper, names = parts[0].G, parts[0].lower, parts[0].upper, parts[0].names
        else:
            G = np.concatenate([p.G for p in parts])
            lower = np.concatenate([p.lower for p in parts])
            upper = np.concatenate([p.upper for p in parts])
            names = LazyList(lambda: [n for p in parts for n in p.names], G.shape[0])
        if G.shape[0]:
            G = np.ascontiguousarray(G, dtype=float)
            lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
            if (G.shape[1] != nv or lower.shape != (G.shape[0],) or upper.shape != (G.shape[0],)
                    or not kern.rows_finite(G, lower, upper)):
                raise InvalidInputError(f"constraint rows: expected finite rows of {nv} columns with one lower and "
                                        f"one upper bound each, received G {G.shape}, lower {lower.shape}, upper "
                                        f"{upper.shape} (or NaN/inf)")
        return G, lower, upper, names, lb, ub, has_box, unprotected, box == kern.BOX_EMPTY

    # -- one step ----------------------------------------------------------------------------------------------
    def solve(self, state: State, lam: float, dt: float, qdot_previous: np.ndarray | None) -> Outcome:
        """q̇ and the Solution parts of "wqp" or "hqp" at ``state``."""
        if self.fused is not None:
            outcome = self._solve_fused(state, lam, dt)
            if outcome is not None:
                return outcome
        soft = self.write_task_rows(state)
        G, lower, upper, names, lb, ub, has_box, unprotected, empty = self.hard_rows(state, dt, qdot_previous)
        info: dict[str, Any] = {}
        relaxed: list[str] = []
        soft_rows = [_inequality_rows(terms, k, task) for k, terms, task in soft] if soft else []
        if self.method == "wqp" and soft_rows:  # "wqp" keeps the inequality tasks' rows hard, after the constraints'
            G, lower, upper, names = _append(G, lower, upper, names, soft_rows)
        if empty:  # contradictory bounds: relax the joint position bounds, by the least amount, if that helps
            lb_all, ub_all = lb, ub
            G, lower, upper, names, lb, ub, has_box, _, empty = self.hard_rows(state, dt, qdot_previous, True)
            if self.method == "wqp" and soft_rows:
                G, lower, upper, names = _append(G, lower, upper, names, soft_rows)
            if empty:
                bad = [self.robot.joint_names[i] for i in np.flatnonzero(~(lb <= ub))]
                info.update(level="hard constraints", rows=bad, problem={"lb": lb, "ub": ub},
                            reason="the joint bounds of the constraints do not intersect; fallback: zero velocity")
                return (np.zeros(self.nv), "infeasible", self.residual_getter(np.zeros(self.nv)), list, False,
                        info)
            lb, ub, moved = _relax_position_bounds(lb_all, ub_all, lb, ub)
            if moved:
                relaxed += [c.name for c in self.constraints if c.bounds_relaxable]
                info["relaxed_joints"] = {self.robot.joint_names[i]: v for i, v in moved.items()}
        x, status, run_info, problem = self._run(lam * lam, G, lower, upper, lb, ub, has_box, soft_rows)
        if status == INFEASIBLE:  # least violation of the hard rows, bounds kept: then the tasks
            x_lv, hit = _least_violation(G, lower, upper, lb, ub, has_box, self.cache,
                                         _relax_weights(self.row_parts))
            info.update(level="hard constraints", problem=problem)
            lower_r = lower.copy()
            upper_r = upper.copy()
            v = G @ x_lv
            pad = _RELAX_MARGIN * (1.0 + np.abs(v))
            lower_r[hit] = np.minimum(lower[hit], v[hit] - pad[hit])
            upper_r[hit] = np.maximum(upper[hit], v[hit] + pad[hit])
            row_names = list(names)
            relaxed += [row_names[i] for i in np.flatnonzero(hit)]
            info["rows"] = list(relaxed)
            x, status, run_info, _ = self._run(lam * lam, G, lower_r, upper_r, lb, ub, has_box, soft_rows)
            lower, upper = lower_r, upper_r
            if status != OPTIMAL:  # the tasks cannot be solved on the relaxed rows: the least-violating motion
                x = x_lv
                info["reason"] = f"{status} after relaxing the hard rows: the least-violating velocity"
            status = "relaxed"
        info.update(run_info)
        breached = self._breached(state) if self.collision else None
        if breached:
            info["breached"] = breached
            relaxed += [f"collision:{b['link']}-{b['obstacle']}" for b in breached if
                        f"collision:{b['link']}-{b['obstacle']}" not in relaxed]
        if unprotected:
            info["unprotected"] = unprotected
        if relaxed:
            info["relaxed"] = relaxed
        if status == OPTIMAL:
            status = "relaxed" if relaxed else ("unprotected" if unprotected else "ok")
        elif status == INFEASIBLE:
            status = "infeasible"
        snapshot = (G, lower, upper, names, lb if has_box else None, ub if has_box else None)
        steps = self.bound_steps
        levels_soft = soft_rows if self.method == "hqp" else []

        def active() -> list[str]:
            if status in ("failed", "infeasible"):
                return []
            Gs, lo, hi, nm, blb, bub = snapshot
            names_of_bounds = None
            if blb is not None and bub is not None:  # named by the kind of limit that set them, when asked
                joints, box_lb, box_ub = self.robot.joint_names, blb, bub
                names_of_bounds = LazyList(lambda: bound_names(steps, box_lb, box_ub, x, joints), len(joints))
            out = LinearConstraints.checked(Gs, lo, hi, blb, bub, nm, names_of_bounds).active(x)
            for _, Gk, lo_k, hi_k, nm_k in levels_soft:
                out += LinearConstraints(Gk, lo_k, hi_k, names=list(nm_k)).active(x)
            return out

        halted = any(task.halts(state) for task in self.avoidance) if self.avoidance else False
        return x, status, self.residual_getter(x), active, halted, info

    def _solve_fused(self, state: State, lam: float, dt: float) -> Outcome | None:
        """The step in the fused kernel (``FusedRows``): None when it cannot decide (a task parameter not in array
        form, NaN rows, empty bounds, a collision pair inside d_s, infeasible collision rows, the active-set
        methods or a hierarchy level not concluding, a pinocchio layout that cannot be viewed), and the general
        path then answers with its diagnostics."""
        rows, placements = self.fused, state._placements
        assert rows is not None
        if placements is None or rows.refresh(state.q, state.model, state.data) is not None:
            return None
        lam2 = lam * lam
        code = rows.run_state(state, placements, dt, lam2, self.method == "wqp")
        if self.method == "hqp":
            if code != fk.ROWS_READY:
                return None
            lb, ub = rows.lb, rows.ub
            G, lower, upper = rows.collision_views()
            run = self.hierarchy.run(rows.Jr, rows.vel, rows.w, self._fused_level_starts, lam2, _RANK_TOL, lb, ub,
                                     kern.box_state(lb, ub) == kern.BOX_OK, G, lower, upper,
                                     self._no_rows, _NO_ROWS, _NO_ROWS, self._no_istarts)
            if run.status != OPTIMAL:
                return None
            x = run.x
            info: dict[str, Any] = {k: v for k, v in run.info.items() if k in _HIERARCHY_INFO}
        elif code in FUSED_PATHS:
            x = rows.x.copy()
            info = {"path": FUSED_PATHS[code]}
        else:
            return None
        rows.store_errors()
        norms = np.empty(len(self.task_list))
        kern.residual_norms(rows.Jr, rows.vel, rows.task_starts, x, norms)
        tasks = self.task_list

        def residuals() -> dict[str, float]:
            return {task.name: float(n) for task, n in zip(tasks, norms, strict=True)}

        if not self.constraints:
            return x, "ok", residuals, list, False, info
        return x, "ok", residuals, fused_active(rows, state.q, x, dt, self._kinds), False, info

    def _run(self, lam2: float, G: np.ndarray, lower: np.ndarray, upper: np.ndarray, lb: np.ndarray,
             ub: np.ndarray, has_box: bool, soft_rows: list) -> tuple[np.ndarray, str, dict[str, Any], Any]:
        """(x, solver status, info, failed QP) of the method on these hard rows."""
        if self.method == "wqp":
            res = self.weighted.run(self.Jr, self.vel, self.w, lam2, lb, ub, has_box, G, lower, upper)
            info: dict[str, Any] = {"path": res.info.get("path")}
            info.update({k: res.info[k] for k in ("retried", "bound_excess") if k in res.info})
            if res.status != OPTIMAL and res.status != INFEASIBLE:
                info.update(level=0, problem=res.info.get("problem"), reason="the QP solver failed (after retries)")
            return res.x, res.status, info, res.info.get("problem")
        Gi, lower_i, upper_i, istarts = _level_rows(soft_rows, len(self.levels), self.nv)
        run = self.hierarchy.run(self.Jr, self.vel, self.w, self.starts, lam2, _RANK_TOL, lb, ub, has_box, G,
                                 lower, upper, Gi, lower_i, upper_i, istarts)
        info = {k: v for k, v in run.info.items() if k in _HIERARCHY_INFO}
        if run.status not in (OPTIMAL, INFEASIBLE):
            info.update(level=run.failed_level, problem=run.problem, reason="the QP solver failed at this level "
                        "(after retries); q̇ solves the levels above it")
        return run.x, run.status, info, run.problem

    def _breached(self, state: State) -> list[dict[str, Any]]:
        """Collision pairs already inside the safety distance d_s of a CollisionConstraint."""
        out: list[dict[str, Any]] = []
        for c in self.collision:
            if state.min_distance()[0] < c.d_s:
                cs = state.critical_set(c.d_s)
                out += [{"link": link, "obstacle": obs, "distance": float(d)}
                        for link, obs, d in zip(cs.links, cs.obstacles, cs.distance, strict=True)]
        return out


#: ``info["path"]`` of a step the fused kernel solved, by its code.
FUSED_PATHS = {kern.SOLVED: "closed_form", fk.SOLVED_ACTIVE_SET: "active_set", fk.SOLVED_DUAL: "dual_active_set"}


def fused_active(rows: FusedRows, q: np.ndarray, x: np.ndarray, dt: float, kinds: Sequence[str]
                 ) -> Callable[[], list[str]]:
    """``Solution.active`` of a step the fused kernel solved (``tq.Controller`` and :class:`Problem` alike):
    the binding collision rows by name and the binding bounds by the kind of limit that set them, from copies
    of this step's rows and bounds."""
    lb, ub, q = rows.lb.copy(), rows.ub.copy(), q.copy()
    G, lower, upper, names = rows.collision_rows()
    robot, constraints = rows.robot, rows.constraints

    def active() -> list[str]:
        if not (G.shape[0] or np.isfinite(lb).any() or np.isfinite(ub).any()):
            return []
        steps = bound_steps(robot, constraints, q, dt, kinds)  # each constraint's bounds at q: who binds
        return LinearConstraints.checked(G, lower, upper, lb, ub, names,
                                         bound_names(steps, lb, ub, x, robot.joint_names)).active(x)

    return active


#: Kind of the joint bounds of each constraint class, the prefix of a binding bound's name in ``Solution.active``.
BOUND_KINDS = {"JointLimits": "position limit", "VelocityLimits": "velocity limit",
               "AccelerationLimits": "acceleration limit"}


def bound_kind(constraint: Constraint) -> str:
    """"position limit", "velocity limit", "acceleration limit", or the constraint's own name."""
    return BOUND_KINDS.get(type(constraint).__name__, constraint.name)


def bound_names(steps: list[tuple[str, np.ndarray, np.ndarray]], lb: np.ndarray, ub: np.ndarray, x: np.ndarray,
                joints: Sequence[str]) -> list[str]:
    """Per joint "<kind>:<joint>": the kind of the first constraint that set the bound q̇_j is nearest to
    (``steps`` holds the running lb/ub after each constraint, in order)."""
    out = []
    for j, joint in enumerate(joints):
        upper = abs(x[j] - ub[j]) <= abs(x[j] - lb[j])
        final = ub[j] if upper else lb[j]
        kind = next((k for k, lo, hi in steps if (hi[j] if upper else lo[j]) == final), "bound")
        out.append(f"{kind}:{joint}")
    return out


def _inequality_rows(terms: Any, level: int, task: AvoidanceTask) -> tuple[int, np.ndarray, np.ndarray,
                                                                             np.ndarray, Sequence[str]]:
    """``J_do q̇ ≥ ẋ_o`` for the critical points inside d_m (avoid only when needed): (level, G, lower, upper,
    names)."""
    inside = terms.critical.distance < task.d_m if terms.critical is not None else np.zeros(0, bool)
    if terms.rows_per_point != 1:
        inside = np.repeat(inside, terms.rows_per_point)
    G = np.ascontiguousarray(terms.jacobian[inside])
    all_names = terms.names
    names = LazyList(lambda: [n for n, keep in zip(all_names, inside, strict=True) if keep], G.shape[0])
    return level, G, np.ascontiguousarray(terms.velocity[inside]), unbounded(G.shape[0]), names


def _append(G: np.ndarray, lower: np.ndarray, upper: np.ndarray, names: Sequence[str], soft_rows: list
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, Sequence[str]]:
    parts = [p for p in soft_rows if p[1].shape[0]]
    if not parts:
        return G, lower, upper, names
    G = np.concatenate([G, *[p[1] for p in parts]])
    lower = np.concatenate([lower, *[p[2] for p in parts]])
    upper = np.concatenate([upper, *[p[3] for p in parts]])
    head = names
    return G, lower, upper, LazyList(lambda: [*head, *[n for p in parts for n in p[4]]], G.shape[0])


def _level_rows(soft_rows: list, K: int, nv: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The inequality tasks' rows stacked level by level (level k: rows istarts[k]:istarts[k+1])."""
    istarts = np.zeros(K + 1, dtype=np.int64)
    if not soft_rows:
        return np.zeros((0, nv)), _NO_ROWS, _NO_ROWS, istarts
    for level, Gs, _, _, _ in soft_rows:
        istarts[level + 1] += Gs.shape[0]
    np.cumsum(istarts, out=istarts)
    order = sorted(soft_rows, key=lambda part: part[0])  # stable: task order inside a level
    return (np.ascontiguousarray(np.concatenate([p[1] for p in order]).reshape(-1, nv)),
            np.concatenate([p[2] for p in order]), np.concatenate([p[3] for p in order]), istarts)


def _relax_position_bounds(lb_all: np.ndarray, ub_all: np.ndarray, lb_hard: np.ndarray, ub_hard: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray, dict[int, float]]:
    """The bounds of every constraint (``*_all``, contradictory somewhere) with the relaxable ones moved into the
    box of the others (``*_hard``) by the least amount, joint by joint: a joint that the position bounds push
    beyond its acceleration or velocity bound gets that bound (it brakes as hard as it may); the other joints
    keep their position bounds. Returns (lb, ub, joint index → relaxation in rad/s, for the joints relaxed by
    more than the rows' tolerance 1e-7 (1 + |bound|): a braking curve touching an acceleration bound to round-off
    is no relaxation)."""
    lb = np.minimum(lb_all, ub_hard)
    ub = np.maximum(ub_all, lb_hard)
    crossed = ~(lb <= ub)  # the position bounds of a joint contradict each other: the other bounds only
    lb[crossed], ub[crossed] = lb_hard[crossed], ub_hard[crossed]
    with np.errstate(invalid="ignore"):  # inf − inf where a joint has no bound: NaN, not counted
        shift = np.maximum(lb_all - lb, ub - ub_all)
    moved = {int(i): float(shift[i]) for i in np.flatnonzero(shift > _RELAX_TOL * (1.0 + np.abs(lb)))}
    return lb, ub, moved


def _relax_weights(parts: Sequence[ConstraintRows]) -> np.ndarray | None:
    """The slack weights of the stacked rows of ``parts`` (1 where a part gives none); None when no part has any.

    Raises InvalidInputError for weights that are not one finite positive number per row."""
    if all(p.relax_weights is None for p in parts):
        return None
    out = []
    for p in parts:
        m = p.G.shape[0]
        if p.relax_weights is None:
            out.append(np.ones(m))
            continue
        w = np.asarray(p.relax_weights, dtype=float)
        if w.shape != (m,) or not np.all(np.isfinite(w)) or not np.all(w > 0.0):
            raise InvalidInputError(f"constraint rows: expected relax_weights of {m} finite positive values, one per "
                                    f"row, received shape {w.shape}")
        out.append(w)
    return np.concatenate(out)


def _least_violation(G: np.ndarray, lower: np.ndarray, upper: np.ndarray, lb: np.ndarray, ub: np.ndarray,
                     has_box: bool, cache: WorkspaceCache, weights: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """The least-violating velocity of the rows with the bounds kept hard: ``min ½ Σ (w_i s_i)² + ½·1e-8‖x‖²``
    subject to ``lower ≤ G x − s ≤ upper`` and ``lb ≤ x ≤ ub`` (``weights`` w of the first rows, the constraints'
    ``ConstraintRows.relax_weights``; 1 elsewhere); returns (x, mask of the rows that must be relaxed)."""
    nv, m = G.shape[1], G.shape[0]
    n = nv + m
    H = np.eye(n)
    H[np.arange(nv), np.arange(nv)] = 1e-8
    if weights is not None:  # the constraints' rows come first; rows appended after them (wqp's inequality
        w = np.ones(m)       # tasks) weigh 1
        w[:weights.shape[0]] = weights
        H[np.arange(nv, n), np.arange(nv, n)] = w * w
    C = np.zeros((m, n))
    C[:, :nv] = G
    C[:, nv:] = -np.eye(m)
    blb = np.concatenate([lb, np.full(m, -math.inf)]) if has_box else None
    bub = np.concatenate([ub, np.full(m, math.inf)]) if has_box else None
    res = cache.backend.solve_once(H, np.zeros(n), C, upper, lower, blb, bub, check=False)
    if not res.ok:  # pragma: no cover - the elastic problem is feasible whenever the bounds are
        return np.clip(np.zeros(nv), lb, ub) if has_box else np.zeros(nv), np.ones(m, dtype=bool)
    scale = np.maximum(np.where(np.isfinite(lower), np.abs(lower), 0.0), np.where(np.isfinite(upper),
                                                                                  np.abs(upper), 0.0))
    return res.x[:nv].copy(), np.abs(res.x[nv:]) > _RELAX_TOL * (1.0 + scale)

