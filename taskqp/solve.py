"""``tq.solve(state, stack, method=...)``: one call for every closed form, paper controller and QP.

The stack is a list in priority order (first highest); an inner list is one level whose tasks are weighted by
their ``weight``. Every method returns a ``Solution``; a method that cannot take the stack raises
``UnsupportedStackError`` saying why, it never drops a task.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import _jit, safety
from ._checks import as_vector, positive
from .constraints.base import Constraint
from .exceptions import InvalidInputError, UnknownNameError, UnsupportedStackError
from .geometry.pair_kernels import all_finite
from .methods import ap_core, ex_core, primary_solve, smooth_core
from .solvers import closed_form as cf
from .solvers._dls_kernel import NOT_FINITE as DLS_NOT_FINITE
from .solvers._dls_kernel import SOLVED as DLS_SOLVED
from .solvers._dls_kernel import weighted_dls
from .solvers.problem import normalize_stack, problem_for
from .state import State
from .tasks.avoidance import AvoidanceTask, AvoidanceTerms
from .tasks.base import Task, TaskTerms

CLOSED_FORM = ("pinv", "dls", "nullspace", "nullspace_approx", "extended", "pwdls")
PAPER = ("ex", "ap", "primary", "smooth")
QP = ("wqp", "hqp")
METHODS = CLOSED_FORM + PAPER + QP

#: Default damping λ of the least-squares methods ("dls", "pwdls", "wqp", "hqp"); the exact forms use 0.
DEFAULT_DAMPING = 1e-3
_LEAST_SQUARES = ("dls", "pwdls", "wqp", "hqp")
#: Damping λ from which "dls" solves the normal equations (well conditioned) instead of an SVD.
_NORMAL_EQUATIONS = 1e-3
#: Relative singular value below which "pinv" with ``robust=False`` reports "singular" and truncates.
SINGULAR_RCOND = 1e-3


@dataclass
class Solution:
    """Result of one ``solve``: joint velocities (rad/s), status, per-task residuals, binding constraint rows.

    ``status`` is ``"ok"`` or names what was done about an edge case. Closed forms and paper controllers give
    the most severe of ``"unprotected"`` (a critical point inside d_m that q̇ does not move away:
    ``info["unprotected"]`` lists link, obstacle, distance in m and the separation rate in m/s), ``"singular"``
    (a term was damped or truncated at a singularity: ``info["singular"]`` names the tasks or critical point,
    σ_min and the lost velocity), ``"over_limits"`` (some |q̇_i| above 10 × the robot's v_max;
    ``info["over_limits"]`` lists, joint → ratio, every joint above 1 × v_max) and ``"scaled"``
    (``scale_to_limits``: q̇ divided by ``info["scaled"]`` into the velocity limits, and with ``qdot_previous``
    reached from it within the acceleration limits, ``info["rate_limited"]``). The QPs give
    ``"unprotected"`` (a constraint could not protect some points: ``info["unprotected"]``), ``"relaxed"`` (the
    hard rows could not all hold and were relaxed to their least violation, or a pair is already inside its
    safety distance: ``info["relaxed"]``, ``info["breached"]``, ``info["problem"]`` the QP that failed),
    ``"infeasible"`` (the bounds contradict each other: ``info["level"]`` and ``info["rows"]`` say where;
    ``qdot`` is zero) or ``"failed"`` (the QP solver failed on a level after its retries: ``info["level"]``,
    ``info["problem"]``). ``residuals[name]`` is ‖J q̇ − ẋ‖ of each task (task units/s: ``units[name]``).
    ``solve_time`` (s) excludes the kernel compilation that happened during the call
    (``info["compile_seconds"]``, the first call of a fresh install); the first call of a process includes
    loading the kernels from the cache (``info["first_call"]``).
    ``halted`` is True while an AvoidanceTask is below its stop distance d_b.
    """

    qdot: np.ndarray
    status: str
    _residuals: dict[str, float] | Callable[[], dict[str, float]]
    _active: list[str] | Callable[[], list[str]]
    method: str
    halted: bool = False
    solve_time: float = 0.0
    info: dict[str, Any] = field(default_factory=dict)
    _units: dict[str, str] | Callable[[], dict[str, str]] = field(default_factory=dict)

    @property
    def residuals(self) -> dict[str, float]:
        """‖J q̇ − ẋ‖ per task name (computed on first access)."""
        if callable(self._residuals):
            self._residuals = self._residuals()
        return self._residuals

    @property
    def active(self) -> list[str]:
        """Names of the binding constraint rows and bounds (computed on first access)."""
        if callable(self._active):
            self._active = self._active()
        return self._active

    @property
    def units(self) -> dict[str, str]:
        """Unit of each task's residual: "m/s" (position rows), "rad/s" (orientation and joint rows), "m/s, rad/s"
        (a frame task with both)."""
        if callable(self._units):
            self._units = self._units()
        return self._units

    @property
    def ok(self) -> bool:
        """True when q̇ is usable as it is: ``"ok"``, ``"singular"`` (damped) or ``"scaled"``."""
        return self.status in ("ok", "singular", "scaled")

    def report(self, state: State | None = None, stack: Sequence[Any] | None = None) -> str:
        """A readable status: method and status, then per task its priority and residual with its unit, the binding
        rows by kind (position, velocity or acceleration limit of a joint; a collision pair with its distance when
        ``state`` is given) and what was relaxed, unprotected, damped or scaled."""
        lines = [f"method {self.method}: {self.status}, |q̇| = {np.linalg.norm(self.qdot):.3g} rad/s, "
                 f"{self.solve_time * 1e6:.0f} µs"]
        if self.info.get("compile_seconds"):
            lines[0] += f" (first call: excludes {self.info['compile_seconds']:.1f} s of kernel compilation)"
        elif self.info.get("first_call"):
            lines[0] += " (first call of this process: includes loading the compiled kernels from the cache)"
        priority = {}
        if stack is not None:
            for level, tasks in enumerate(normalize_stack(stack)):
                for task in tasks:
                    priority[task.name] = level
        for name, r in self.residuals.items():
            lines.append(f"  [{priority.get(name, '-')}] {name:<28s} residual {r:.3e} {self.units.get(name, '')}")
        if self.active:
            lines.append(f"  binding: {', '.join(binding_label(name, state) for name in self.active)}")
        if self.info.get("relaxed"):
            lines.append(f"  relaxed (least violation): {', '.join(map(str, self.info['relaxed']))}")
        for point in self.info.get("breached", []):
            lines.append(f"  inside the safety distance: {point.get('link', '?')}-{point.get('obstacle', '?')} at "
                         f"{float(point.get('distance', float('nan'))):.3f} m")
        for point in self.info.get("unprotected", []):
            rate = f", moving away at {point['rate']:.3g} m/s" if "rate" in point else ""
            lines.append(f"  UNPROTECTED {point.get('link', '?')}-{point.get('obstacle', '?')}: "
                         f"d = {float(point.get('distance', float('nan'))):.3f} m{rate}")
        for term in self.info.get("singular", []):
            where = term.get("point") or ", ".join(term["tasks"])
            lines.append(f"  singular {where}: σ_min = {term['sigma_min']:.2e}, lost {term['lost']:.3g}")
        if "over_limits" in self.info:
            worst = max(self.info["over_limits"].items(), key=lambda kv: kv[1])
            lines.append(f"  over velocity limits: {len(self.info['over_limits'])} joints, {worst[0]} "
                         f"at {worst[1]:.3g} x v_max")
        if "scaled" in self.info:
            lines.append(f"  scaled into the velocity limits: q̇ divided by {self.info['scaled']:.3g}")
        if "rate_limited" in self.info:
            lines.append(f"  limited in acceleration: {self.info['rate_limited']:.3g} of the change from the "
                         "previous q̇ applied")
        return "\n".join(lines)


def solve(state: State, stack: Sequence[Any], method: str = "hqp", constraints: Sequence[Constraint] = (),
          damping: float | None = None, backend: str | None = None, dt: float = 0.01,
          qdot_previous: np.ndarray | None = None, compensating: bool = False, reuse: bool = True,
          robust: bool | cf.VariableDamping = True, scale_to_limits: bool = False) -> Solution:
    """Joint velocities for ``stack`` at ``state`` with ``method`` (see ``METHODS``).

    ``damping`` λ adds λ²‖q̇‖² (default 0 for the exact forms, ``DEFAULT_DAMPING`` for "dls", "pwdls",
    "wqp", "hqp"); ``constraints`` (QP methods only) use ``dt`` (s) and ``qdot_previous`` (rad/s);
    ``compensating=True`` makes "primary" the compensating form instead of the printed (25). When the hard
    constraints cannot all hold, "wqp" and "hqp" relax the rows to their least violation (status "relaxed",
    ``info["relaxed"]``); contradictory bounds give "infeasible" with ``info["level"]`` and ``info["rows"]`` and
    the zero velocity. The QP levels of "hqp" keep λ² ≥ 1e-10·‖A‖²_F to stay strictly convex, so with
    inequalities a damping of 0 is minimum-norm only to about 1e-6 relative. ``reuse=False`` builds the problem
    (layout, buffers, solver workspaces) afresh instead of reusing the one kept for this State and stack: the
    same computation without warm starts.

    Closed forms and paper controllers: ``robust=True`` (default) damps every inverse near a singularity
    (``cf.ROBUST``, variable damping: ``cf.VariableDamping``; pass one to choose ε and λ_max), ``robust=False``
    gives the exact forms of the paper. ``scale_to_limits=True`` divides q̇ uniformly (same direction) into the
    robot's velocity limits (status "scaled"); given ``qdot_previous`` (the last command, rad/s), the command
    then moves from it toward that q̇ only as far as the acceleration limits ``robot.a_max`` allow over ``dt``
    (``info["rate_limited"]``: the fraction of the change applied; see ``taskqp.safety``). See ``Solution``
    for the statuses.
    """
    start = time.perf_counter()
    compiled = _jit.compile_seconds()
    if method not in METHODS:
        raise UnknownNameError("method", method, list(METHODS))
    if not isinstance(state, State):
        raise InvalidInputError(f"solve: expected a taskqp State, received {type(state).__name__}")
    if damping is None:
        lam = DEFAULT_DAMPING if method in _LEAST_SQUARES else 0.0
    elif type(damping) is float and 0.0 <= damping < math.inf:
        lam = damping
    else:
        lam = positive(damping, "damping", allow_zero=True)
    if not (type(dt) is float and 0.0 < dt < math.inf):
        dt = positive(dt, "dt")
    if type(constraints) is not list and type(constraints) is not tuple:
        constraints = list(_check_constraints(constraints))
    if constraints and method not in QP:
        raise UnsupportedStackError(f"method {method!r} is a closed form and cannot honour constraints; "
                                    f"use 'wqp' or 'hqp'")
    previous = None
    if scale_to_limits and qdot_previous is not None and method not in QP:
        previous = as_vector(qdot_previous, state.robot.nv, "qdot_previous (rad/s)")
    if method == "dls":
        fast = _dls_on_rows(state, stack, lam, robust, reuse, scale_to_limits, start, previous, dt)
        if fast is not None:
            return fast
    elif method in QP:
        problem = problem_for(state, stack, constraints, method, backend, reuse)
        x, qp_status, qp_residuals, active, halted, qp_info = problem.solve(state, lam, dt, qdot_previous)
        if not all_finite(x):  # pragma: no cover - the solvers never return NaN
            raise FloatingPointError(f"{method}: non-finite joint velocity; this is a bug, please report it")
        tasks = problem.task_list
        return Solution(x, qp_status, qp_residuals, active, method, halted, _elapsed(start, compiled, qp_info),
                        qp_info, lambda: {task.name: residual_unit(task) for task in tasks})
    levels = normalize_stack(stack)
    terms = [[task.evaluate(state) for task in level] for level in levels]
    _check_terms(state, levels, terms)
    info: dict[str, Any] = {}
    qdot, status = _explicit(state, method, levels, terms, lam, compensating, robust, scale_to_limits, info,
                             previous, dt)
    if not math.isfinite(qdot.sum()):
        qdot, status = np.zeros(state.robot.nv), "failed"
        info["reason"] = "non-finite joint velocity replaced by zero"

    def residuals() -> dict[str, float]:
        return {task.name: float(np.linalg.norm(t.jacobian @ qdot - t.velocity))
                for level, level_terms in zip(levels, terms, strict=True)
                for task, t in zip(level, level_terms, strict=True)}

    halted = any(isinstance(task, AvoidanceTask) and task.halts(state) for level in levels for task in level)
    return Solution(qdot, status, residuals, [], method, halted, _elapsed(start, compiled, info), info,
                    lambda: {task.name: residual_unit(task) for level in levels for task in level})


# -- helpers ---------------------------------------------------------------------------------------------------
#: True until the first solve of this process: its time includes loading the kernels from numba's cache.
_FIRST_CALL = True


def _elapsed(start: float, compiled: float, info: dict[str, Any]) -> float:
    """Seconds since ``start`` without the kernel compilation of this call (noted in ``info["compile_seconds"]``)."""
    global _FIRST_CALL
    total = time.perf_counter() - start
    spent = _jit.compile_seconds() - compiled
    if _FIRST_CALL:
        _FIRST_CALL = False
        info["first_call"] = True
    if spent > 0.0:
        info["compile_seconds"] = spent
        return max(total - spent, 0.0)
    return total


#: Residual unit of a task from the unit of its error (``Task.unit``).
_RATE_UNITS = {"m": "m/s", "rad": "rad/s", "m|rad": "m/s, rad/s"}


def residual_unit(task: Task) -> str:
    """Unit of ‖J q̇ − ẋ‖ of ``task``: "m/s", "rad/s", "m/s, rad/s" (a frame task with both kinds of rows)."""
    unit = getattr(task, "unit", "")
    rows = getattr(task, "_rows", None)
    if unit == "m|rad" and rows is not None and len(rows):  # a frame task with translation or rotation rows only
        unit = "rad" if np.all(np.asarray(rows) >= 3) else ("m" if np.all(np.asarray(rows) < 3) else unit)
    return _RATE_UNITS.get(unit, f"{unit}/s" if unit else "task units/s")


def binding_label(name: str, state: State | None = None) -> str:
    """A binding row's name for people: "velocity limit lwr_joint_3", "collision pair link–obstacle (d = …)"."""
    kind, _, what = name.partition(":")
    if not what:
        return name
    if kind == "collision":
        label = f"collision pair {what}"
        if state is not None:
            distance = _pair_distance(state, what)
            if distance is not None:
                label += f" (d = {distance:.3f} m)"
        return label
    return f"{kind} {what}"


def _pair_distance(state: State, pair: str) -> float | None:
    """Distance (m) of the (link, obstacle) pair named "link-obstacle" at ``state``, None when not found."""
    for point in state.critical_points():
        if f"{point.link}-{point.obstacle}" == pair:
            return float(point.distance)
    return None


def _check_terms(state: State, levels: list[list[Task]], terms: list[list[TaskTerms]]) -> None:
    nv = state.robot.nv
    for level, level_terms in zip(levels, terms, strict=True):
        for task, t in zip(level, level_terms, strict=True):
            if t.jacobian.ndim != 2 or t.jacobian.shape[1] != nv or t.velocity.shape != (t.jacobian.shape[0],):
                raise InvalidInputError(f"task {task.name!r}: Jacobian {t.jacobian.shape} and velocity "
                                        f"{t.velocity.shape} do not fit nv = {nv}")
            if not math.isfinite(t.jacobian.sum() + t.velocity.sum()):
                raise InvalidInputError(f"task {task.name!r}: NaN or inf in its Jacobian or velocity rows")


def _check_constraints(constraints: Sequence[Constraint]) -> list[Constraint]:
    out = list(constraints)
    for c in out:
        if not isinstance(c, Constraint):
            raise InvalidInputError(f"constraints: expected taskqp constraints, received {type(c).__name__}")
    return out


def weighted_level(level_terms: list[TaskTerms]) -> tuple[np.ndarray, np.ndarray]:
    """One level stacked with rows scaled by √weight (weighted least squares inside the level)."""
    if len(level_terms) == 1 and np.all(level_terms[0].weights == 1.0):
        return level_terms[0].jacobian, level_terms[0].velocity
    scale = [np.sqrt(t.weights) for t in level_terms]
    J = np.vstack([s[:, None] * t.jacobian for s, t in zip(scale, level_terms, strict=True)])
    x = np.concatenate([s * t.velocity for s, t in zip(scale, level_terms, strict=True)])
    return J, x


def _dls(J: np.ndarray, x: np.ndarray, lam: float, robust: cf.VariableDamping | None = None,
         report: list[dict[str, Any]] | None = None) -> np.ndarray:
    """J^T (J J^T + λ² I)^-1 x. Robust (variable damping on top of λ, see ``cf.VariableDamping``): one SVD.
    Exact: a Cholesky-sized solve in the smaller dimension when λ ≥ 1e-3 (the normal equations are then well
    conditioned), the SVD form of ``dls_pinv`` otherwise."""
    if robust is not None:
        return cf.level_solve(J, x, lam, robust, report)
    if lam < _NORMAL_EQUATIONS:
        return cf.dls_pinv(J, lam) @ x
    m, n = J.shape
    if m >= n:
        N = J.T @ J
        N.flat[:: n + 1] += lam * lam
        return np.linalg.solve(N, J.T @ x)
    M = J @ J.T
    M.flat[:: m + 1] += lam * lam
    return J.T @ np.linalg.solve(M, x)


def _dls_on_rows(state: State, stack: Sequence[Any], lam: float, robust: bool | cf.VariableDamping, reuse: bool,
                 scale_to_limits: bool, start: float, qdot_previous: np.ndarray | None, dt: float
                 ) -> Solution | None:
    """"dls" on the kept problem's row buffers in one compiled call (``_dls_kernel.weighted_dls``), or None when
    the general path must answer. Robust: only when the rows certify every σ > ε (then the variable-damping
    inverse is this DLS, so q̇ and status are those of the general path) and no AvoidanceTask asks for the
    unprotected check. Exact (``robust=False``, λ ≥ 1e-3): the Cholesky normal equations, numpy's solve if not
    positive definite."""
    if robust is False:
        if lam < _NORMAL_EQUATIONS:
            return None
        eps2 = 0.0
    else:
        eps2 = safety.robust_policy(robust).sigma_threshold ** 2  # type: ignore[union-attr]
    problem = problem_for(state, stack, (), "dls", None, reuse)
    if eps2 and problem.avoidance:
        return None
    _no_inequalities(problem.levels, "dls")
    problem.write_task_rows(state)
    qdot = np.zeros(problem.nv)
    if problem.Jr.shape[0]:
        code = weighted_dls(problem.Jr, problem.vel, problem.w, lam * lam, eps2, qdot)
        if code == DLS_NOT_FINITE:
            bad = [t.name for t, _ in problem.tasks if not np.isfinite(t.evaluate(state).jacobian).all()]
            raise InvalidInputError(f"dls: NaN or inf in the rows of the tasks {bad}")
        if code != DLS_SOLVED and eps2:  # weak directions: the SVD path damps and reports them
            return None
        if code != DLS_SOLVED:
            qdot = _dls(*problem.weighted_rows(), lam)
    info: dict[str, Any] = {}
    qdot, status = safety.speed_status(state, qdot, scale_to_limits, info, "ok", qdot_previous, dt)
    halted = any(task.halts(state) for task in problem.avoidance)
    return Solution(qdot, status, problem.residual_getter(qdot), [], "dls", halted, time.perf_counter() - start,
                    info)


def _no_inequalities(levels: list[list[Task]], method: str) -> None:
    for level in levels:
        for task in level:
            if isinstance(task, AvoidanceTask) and task.inequality:
                raise UnsupportedStackError(f"method {method!r} cannot take the inequality task {task.name!r}; "
                                            "use 'wqp' or 'hqp', or an equality AvoidanceTask")


def _explicit(state: State, method: str, levels: list[list[Task]], terms: list[list[TaskTerms]], lam: float,
              compensating: bool, robust: bool | cf.VariableDamping, scale_to_limits: bool,
              info: dict[str, Any], qdot_previous: np.ndarray | None, dt: float) -> tuple[np.ndarray, str]:
    """A closed form or paper controller, then the safety checks of ``taskqp.safety`` (status and ``info``)."""
    policy = safety.robust_policy(robust)
    report: list[dict[str, Any]] = []
    if method in CLOSED_FORM:
        qdot, names = _closed_form(method, levels, terms, lam, policy, report, info)
    else:
        qdot, names = _paper(method, levels, terms, lam, compensating, policy, report)
    return safety.assess(state, qdot, levels, terms, report, names, scale_to_limits, info, qdot_previous, dt)


def _closed_form(method: str, levels: list[list[Task]], terms: list[list[TaskTerms]], lam: float,
                 robust: cf.VariableDamping | None, report: list[dict[str, Any]], info: dict[str, Any]
                 ) -> tuple[np.ndarray, list[list[str]]]:
    """q̇ of a closed form and, per level index used in ``report``, the names of its tasks."""
    _no_inequalities(levels, method)
    everything = [[task.name for level in levels for task in level]]
    if method in ("pinv", "dls", "extended"):
        J, x = weighted_level([t for level in terms for t in level])
        if J.shape[0] == 0:
            return np.zeros(J.shape[1]), everything
        if method == "pinv" and robust is None:  # the exact pseudo-inverse, truncated at SINGULAR_RCOND
            s = np.linalg.svd(J, compute_uv=False)
            info["sigma_min"] = float(s[min(J.shape) - 1]) if s.size else 0.0
            singular = s.size and (s[min(J.shape) - 1] < SINGULAR_RCOND * s[0] or s[0] == 0)
            if singular:
                report.append({"level": 0, "sigma_min": info["sigma_min"], "lost": float("nan")})
            return cf.pinv(J, rcond=SINGULAR_RCOND if singular else cf.RCOND) @ x, everything
        if method == "extended" and robust is None:
            return cf.extended_solve([J], [x], lam), everything
        return _dls(J, x, lam if method != "pinv" else 0.0, robust, report), everything
    if method == "pwdls":  # priority factors p = 1/weight per row (39); rows of weight 0 do not count
        flat = [t for level in terms for t in level]
        w = np.concatenate([t.weights for t in flat])
        keep = w > 0
        if not keep.any():
            return np.zeros(flat[0].jacobian.shape[1]), everything
        J_E = np.vstack([t.jacobian for t in flat])[keep]
        x_E = np.concatenate([t.velocity for t in flat])[keep]
        if robust is None:
            return cf.pwdls_inverse(J_E, 1.0 / w[keep], lam) @ x_E, everything
        return cf.pwdls_core(J_E, 1.0 / w[keep], lam, x_E, robust, report), everything
    stacked = [(weighted_level(level), [task.name for task in tasks])
               for level, tasks in zip(terms, levels, strict=True)]
    stacked = [(Jx, names) for Jx, names in stacked if Jx[0].shape[0]]
    if not stacked:
        return np.zeros(terms[0][0].jacobian.shape[1]), everything
    Js = [Jx[0] for Jx, _ in stacked]
    xs = [Jx[1] for Jx, _ in stacked]
    qdot = cf.nullspace_core(Js, xs, lam, method == "nullspace", robust, report)
    return qdot, [names for _, names in stacked]


def _paper(method: str, levels: list[list[Task]], terms: list[list[TaskTerms]], lam: float,
           compensating: bool, robust: cf.VariableDamping | None, report: list[dict[str, Any]]
           ) -> tuple[np.ndarray, list[list[str]]]:
    """q̇ of a paper controller; report levels: 0/1 = [main, avoidance] for ex/ap, [avoidance, main] else."""
    _no_inequalities(levels, method)
    avoid_at = 1 if method in ("ex", "ap") else 0
    order = "[main task(s), AvoidanceTask]" if avoid_at == 1 else "[AvoidanceTask, main task(s)]"
    if len(levels) != 2 or len(levels[avoid_at]) != 1 or not isinstance(levels[avoid_at][0], AvoidanceTask):
        raise UnsupportedStackError(f"method {method!r} takes exactly two levels {order}; received "
                                    f"{[[t.name for t in lv] for lv in levels]}")
    if any(isinstance(t, AvoidanceTask) for t in levels[1 - avoid_at]):
        raise UnsupportedStackError(f"method {method!r}: the main level must not hold an AvoidanceTask")
    avoid: AvoidanceTerms = terms[avoid_at][0]  # type: ignore[assignment]
    # an AvoidanceTask's terms always carry these (``AvoidanceTask.evaluate``)
    assert avoid.alpha_h is not None and avoid.obstacle_weights is not None and avoid.critical is not None
    if avoid.rows_per_point != 1:
        raise UnsupportedStackError(f"method {method!r} uses the 1-D avoidance task (eq. 14); the 3-D task "
                                    f"(mode='3d') can be solved with 'nullspace' or 'hqp'")
    names = [[task.name for task in level] for level in levels]
    J, x = weighted_level(terms[1 - avoid_at])
    R, xo = avoid.jacobian, avoid.velocity
    if R.shape[0] == 0:  # no critical point within d_i: every controller reduces to J# ẋ
        main = [names[1 - avoid_at]]
        if robust is None:
            return (_dls(J, x, lam) if lam else cf.pinv(J) @ x), main
        return cf.level_solve(J, x, lam, robust, report), main
    if method == "ex":  # the arrays are validated task terms: the cores, without re-validation
        return ex_core(J, x, R, xo, avoid.alpha_h * avoid.obstacle_weights, lam, robust, report), names
    if method == "ap":
        return ap_core(J, x, R, xo, avoid.alpha_h, lam, robust, report), names
    task: AvoidanceTask = levels[0][0]  # type: ignore[assignment]
    if method == "primary":  # the strict form acts on the points inside the critical distance d_m
        inside = avoid.critical.distance <= task.d_m
        return primary_solve(R[inside], xo[inside], J, x, lam, compensating, robust, report), names
    return smooth_core(R, xo, avoid.alpha_h, J, x, lam, True, robust, report), names
