"""Strict task hierarchy solved lexicographically (the ``"hqp"`` method).

Level k (0 = highest priority) minimises ::

    Σ_i w_i ‖A_i x − b_i‖²  +  ‖s‖²  +  λ² ‖x‖²        over x and the slacks s of its inequality rows
    subject to  the hard constraints (rows and bounds);
                lower_k ≤ G_k x − s ≤ upper_k                       (its own inequalities, soft);
                A_j x = A_j x*_j            for every j < k          (higher equality rows kept at the
                                                                      values found at level j);
                G_j x within [lower_j, upper_j] widened by the optimal slack of level j, for every j < k.

Higher equality rows are not handed to the QP solver: x is parametrised as ``x = x_k + Z_k z`` with ``Z_k`` an
orthonormal basis of the null space of the stacked higher equality rows, from the SVD of each level restricted
to the directions still free, ``√W A Z = U S Vᵀ``. Singular values at or below ``rank_tol``·‖√W A‖_F count as
zero: a level locks exactly its numerical rank, so rank-deficient and dependent levels are handled exactly and
every QP is small and strictly convex (λ² ≥ ``MIN_QP_REGULARIZATION``·max(1, ‖√W A‖²_F) in the QP levels).
Without hard constraints and inequalities at or above a level, it is solved in closed form,
``z = V diag(σ/(σ² + λ²)) Uᵀ √W (b − A x)``; with λ = 0 that is the truncated pseudo-inverse (the minimum-norm
lexicographic solution).

The levels run in one compiled kernel (``_kernels.hqp_run``); the solver is called only for a level whose
unconstrained minimiser violates a row or bound. A level whose QP the solver fails on although it is feasible
is retried with more regularization, then with every other installed backend, then with its rows and bounds
widened by 1e-7 relative (``RETRY_WIDENING``), before it counts as ``"failed"`` (``info["retried"]`` says what
was tried). Only the hard constraints can make the hierarchy infeasible (every later level is feasible at z = 0
by construction): then x = 0 and the rows involved are named.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..exceptions import InfeasibleError, InvalidInputError, ShapeError
from . import _kernels as kern
from ._kernels import MIN_QP_REGULARIZATION
from .backends import (
    DEFAULT_BACKEND,
    FAILED,
    INFEASIBLE,
    OPTIMAL,
    Backend,
    QPProblem,
    QPResult,
    WorkspaceCache,
    available_backends,
    get_backend,
)
from .qp import DEFAULT_DAMPING, LinearConstraints, LSQTerm, check_damping, diagnose_infeasibility, into_bounds

__all__ = ["HARD_LEVEL", "MIN_QP_REGULARIZATION", "HQPResult", "HierarchySolver", "Level", "solve_hierarchy"]

#: ``HQPResult.failed_level`` when the hard constraints themselves are infeasible.
HARD_LEVEL = -1
#: λ² floor of the retry of a feasible level the solver failed on, relative to max(1, ‖√W A‖²_F).
RETRY_REGULARIZATION = 1e-7
#: Relative widening of a level's rows and bounds for its last retry: the rows of the levels above are pinned at
#: their optimum, and rounding can leave z = 0 (feasible by construction) outside them by more than the
#: solvers' tolerance.
RETRY_WIDENING = 1e-7
_PATHS = ("closed_form", "qp", "fixed")
_NO_ZS = np.zeros(0)


@dataclass(slots=True)
class Level:
    """One priority level.

    Attributes:
        terms: equality objective rows ``w ‖A x − b‖²`` (several terms = weighted inside the level).
        inequalities: rows ``lower ≤ G x ≤ upper`` (its bounds are treated as rows too) that are soft at this
            level (their slacks are minimised together with the terms) and hard for every lower level (relaxed
            by the optimal slack).
        name: label used in reports.
    """

    terms: list[LSQTerm] = field(default_factory=list)
    inequalities: LinearConstraints | None = None
    name: str = ""


@dataclass
class HierarchyRun:
    """Outcome of :meth:`HierarchySolver.run` (arrays, no names)."""

    x: np.ndarray
    status: str
    failed_level: int | None
    problem: QPProblem | None
    levels_solved: int
    info: dict[str, Any]


class HierarchySolver:
    """The buffers and solver workspaces of one hierarchy shape (kept across control steps: warm starts)."""

    def __init__(self, n: int, n_levels: int, cache: WorkspaceCache) -> None:
        self.n, self.n_levels, self.cache = n, n_levels, cache
        self.x = np.zeros(n)
        self.Z = np.zeros((n, n))
        self.Vt = np.zeros((n, n))
        self.meta = np.zeros(kern.META_SIZE, dtype=np.int64)
        self.paths = np.zeros(n_levels, dtype=np.int64)
        self.ranks = np.zeros(n_levels, dtype=np.int64)
        self.level_res = np.zeros(n_levels)
        self._qp: tuple[np.ndarray, ...] | None = None

    def _buffers(self, n_rows: int, n_vars: int, mi: int) -> tuple[np.ndarray, ...]:
        q = self._qp
        if q is None or q[3].shape[0] != n_rows or q[1].shape[0] != n_vars:
            n = self.n
            q = self._qp = (np.empty(n_vars * n_vars), np.empty(n_vars), np.empty(n_rows * n_vars),
                            np.empty(n_rows), np.empty(n_rows), np.empty(n_vars), np.empty(n_vars),
                            np.empty((mi, n)), np.empty(mi), np.empty(mi))
        return q

    def run(self, Jr: np.ndarray, vel: np.ndarray, w: np.ndarray, starts: np.ndarray, lam2: float,
            rank_tol: float, lb: np.ndarray, ub: np.ndarray, has_box: bool, G: np.ndarray, lower: np.ndarray,
            upper: np.ndarray, Gi: np.ndarray, lower_i: np.ndarray, upper_i: np.ndarray, istarts: np.ndarray
            ) -> HierarchyRun:
        """Solve the levels (rows ``starts[k]:starts[k+1]`` of Jr, vel, w; inequality rows ``istarts[k]:
        istarts[k+1]`` of Gi) under the bounds and hard rows. Raises InvalidInputError on NaN or inf rows."""
        n, K = self.n, self.n_levels
        mi = Gi.shape[0]
        has_hard = has_box or G.shape[0] > 0
        q = self._buffers(G.shape[0] + n + 2 * mi, n + mi, mi)
        qH, qg, qC, qlo, qhi, qlb, qub, RG, Rlo, Rhi = q
        meta = self.meta
        args = (Jr, vel, w, starts, lam2, rank_tol, lb, ub, has_hard, has_box, G, lower, upper, Gi, lower_i,
                upper_i, istarts, RG, Rlo, Rhi, self.x, self.Z, self.Vt, meta, self.paths, self.ranks, qH, qg, qC,
                qlo, qhi, qlb, qub)
        info: dict[str, Any] = {}
        code = kern.hqp_run(*args, 0, _NO_ZS)
        while 0 <= code < K:
            nq, nS, boxz = int(meta[kern.M_NQ]), int(meta[kern.M_NS]), bool(meta[kern.M_BOXZ])
            # copies: daqp keeps pointers to the arrays it was set up with, and the buffers are reused
            H = qH[:nq * nq].reshape(nq, nq).copy()
            g = qg[:nq].copy()
            C = qC[:nS * nq].reshape(nS, nq).copy()
            hi, lo = qhi[:nS].copy(), qlo[:nS].copy()
            lbz, ubz = (qlb[:nq].copy(), qub[:nq].copy()) if boxz else (None, None)
            res = self.cache.get(code, nq, nS, 0, boxz).solve(H, g, C, hi, lo, lbz, ubz, check=False)
            if not res.ok:
                if meta[kern.M_HARDOK] == 0:  # the first QP level: are the hard constraints feasible at all?
                    hard = _hard_constraints(G, lower, upper, lb, ub, has_box)
                    rows, _ = diagnose_infeasibility(hard, backend=self.cache.backend)
                    if rows:
                        info.update(rows=rows, solver_status=res.info.get("solver_status"))
                        return HierarchyRun(np.zeros(n), INFEASIBLE, HARD_LEVEL, QPProblem(H, g, C, hi, lo, lbz, ubz),
                                            0, self._info(info, code))
                res = self._retry(code, H, g, C, hi, lo, lbz, ubz, info)
                if not res.ok:
                    info["solver_status"] = res.info.get("solver_status")
                    info["Z"] = self.Z[:, :int(meta[kern.M_R])].copy()
                    info["x_base"] = self.x.copy()
                    return HierarchyRun(self.x.copy(), FAILED, code, QPProblem(H, g, C, hi, lo, lbz, ubz), code,
                                        self._info(info, code))
            code = kern.hqp_run(*args, code + 1, res.x)
        if code != K:
            raise InvalidInputError("hqp: NaN or inf in the task rows")
        x = self.x.copy()  # self.x is reused
        if has_box:
            x = into_bounds(x, lb, ub, info)
        kern.residual_norms(Jr, vel, starts, x, self.level_res)
        info["level_residuals"] = self.level_res.tolist()
        return HierarchyRun(x, OPTIMAL, None, None, K, self._info(info, K))

    def _info(self, info: dict[str, Any], solved: int) -> dict[str, Any]:
        info["paths"] = [_PATHS[p] for p in self.paths[:solved].tolist()]
        info["ranks"] = self.ranks[:solved].tolist()
        return info

    def _retry(self, k: int, H: np.ndarray, g: np.ndarray, C: np.ndarray, hi: np.ndarray, lo: np.ndarray,
               lbz: np.ndarray | None, ubz: np.ndarray | None, info: dict[str, Any]) -> QPResult:
        """A feasible level the solver failed on: more regularization (cold start), then the other installed
        backends on that problem. Appends what was tried to ``info["retried"]``."""
        meta = self.meta
        r = int(meta[kern.M_R])
        delta = RETRY_REGULARIZATION * max(1.0, 0.5 * float(np.trace(H[:r, :r])))
        H[np.arange(r), np.arange(r)] += 2.0 * delta  # λ² ‖x + Z z‖² grows by δ‖z‖² + 2δ (Zᵀx)ᵀz
        if not meta[kern.M_XZERO]:
            g[:r] += 2.0 * delta * (self.x if meta[kern.M_ZID] else self.Z[:, :r].T @ self.x)
        ws = self.cache.get(k, H.shape[0], C.shape[0], 0, lbz is not None)
        ws.reset()
        res = ws.solve(H, g, C, hi, lo, lbz, ubz, check=False)
        tried = info.setdefault("retried", [])
        tried.append({"level": k, "regularization": delta, "backend": self.cache.backend.name, "ok": res.ok})

        def first_solved(result: QPResult, names: list[str], hi: np.ndarray, lo: np.ndarray, lbz: np.ndarray | None,
                         ubz: np.ndarray | None, **note: float) -> QPResult:
            for name in names:
                if result.ok:
                    break
                result = get_backend(name).solve_once(H, g, C, hi, lo, lbz, ubz, check=False)
                tried.append({"level": k, "regularization": delta, "backend": name, **note, "ok": result.ok})
            return result

        others = [name for name in available_backends() if name != self.cache.backend.name]
        res = first_solved(res, others, hi, lo, lbz, ubz)
        if not res.ok:  # the same problem with its rows and bounds widened by rounding's margin, every backend
            res = first_solved(res, [self.cache.backend.name, *others], _widened(hi, 1.0), _widened(lo, -1.0),
                               None if lbz is None else _widened(lbz, -1.0),
                               None if ubz is None else _widened(ubz, 1.0), widened=RETRY_WIDENING)
        return res


def _widened(bound: np.ndarray, side: float) -> np.ndarray:
    """``bound`` moved outward (side +1: up, −1: down) by RETRY_WIDENING · (1 + |bound|); infinite entries stay."""
    return bound + side * RETRY_WIDENING * (1.0 + np.abs(np.where(np.isfinite(bound), bound, 0.0)))


def _hard_constraints(G: np.ndarray, lower: np.ndarray, upper: np.ndarray, lb: np.ndarray, ub: np.ndarray,
                      has_box: bool) -> LinearConstraints:
    return LinearConstraints.checked(G, lower, upper, *((lb, ub) if has_box else (None, None)))


class HQPResult:
    """Outcome of :func:`solve_hierarchy`.

    Attributes:
        x: solution (n,); never NaN (zero velocity when the hard constraints are infeasible, the solution of the
            levels above when a later QP fails).
        status: ``"optimal"``, ``"infeasible"`` (hard constraints contradictory) or ``"failed"`` (a QP failed
            numerically at ``failed_level``, after the retries).
        failed_level: index of the failing level, ``HARD_LEVEL`` (-1) for the hard constraints, else None.
        failed_rows: names of the rows and bounds involved in the infeasibility (least-violation analysis).
        problem: the QP that failed (in that level's variables (z, s)), kept for inspection; None when optimal.
        levels_solved: number of levels solved (all of them when optimal).
        info: ``"paths"`` (per level ``"closed_form"``/``"qp"``/``"fixed"``), ``"ranks"`` (directions each level
            locks; -1 for a last level solved without SVD), ``"level_residuals"``, ``"retried"`` when a level
            was retried; on failure ``"Z"``, ``"x_base"``, ``"solver_status"``.

    Computed on first access, at x: ``residuals`` (per level ‖A x − b‖, unweighted), ``violations`` (per level,
    norm of the violation of its inequality rows), ``active`` (per level, its inequality rows at or beyond a
    bound), ``active_hard`` (hard rows and bounds at or beyond a bound).
    """

    __slots__ = ("_active", "_active_hard", "_hard", "_ineqs", "_levels", "_residuals", "_violations",
                 "failed_level", "failed_rows", "info", "levels_solved", "problem", "status", "x")

    def __init__(self, x: np.ndarray, status: str, levels: Sequence[Level],
                 ineqs: Sequence[LinearConstraints | None], hard: LinearConstraints | None,
                 failed_level: int | None = None, failed_rows: list[str] | None = None,
                 problem: QPProblem | None = None, levels_solved: int = 0,
                 info: dict[str, Any] | None = None) -> None:
        self.x = x
        self.status = status
        self.failed_level = failed_level
        self.failed_rows = failed_rows or []
        self.problem = problem
        self.levels_solved = levels_solved
        self.info = info or {}
        self._levels = levels
        self._ineqs = ineqs
        self._hard = hard
        self._residuals: list[float] | None = None
        self._violations: list[float] | None = None
        self._active: list[list[str]] | None = None
        self._active_hard: list[str] | None = None

    def __repr__(self) -> str:
        return (f"HQPResult(status={self.status!r}, x={self.x!r}, residuals={self.residuals!r}, "
                f"failed_level={self.failed_level!r}, failed_rows={self.failed_rows!r})")

    @property
    def ok(self) -> bool:
        """True when every level was solved."""
        return self.status == OPTIMAL

    @property
    def residuals(self) -> list[float]:
        """Per level, ‖A x − b‖ of its stacked equality rows at x (unweighted)."""
        if self._residuals is None:
            self._residuals = [math.sqrt(sum(float(np.sum((t.A @ self.x - t.b) ** 2)) for t in lv.terms))
                               for lv in self._levels]
        return self._residuals

    @property
    def violations(self) -> list[float]:
        """Per level, the norm of the violation of its inequality rows at x."""
        if self._violations is None:
            self._violations = [0.0 if c is None else float(np.linalg.norm(c.violation(self.x)[0]))
                                for c in self._ineqs[: len(self._levels)]]
        return self._violations

    @property
    def active(self) -> list[list[str]]:
        """Per level, names of its inequality rows at or beyond a bound at x."""
        if self._active is None:
            self._active = [[] if c is None else c.active(self.x) for c in self._ineqs[: len(self._levels)]]
        return self._active

    @property
    def active_hard(self) -> list[str]:
        """Names of the hard rows and bounds at or beyond a bound at x."""
        if self._active_hard is None:
            self._active_hard = [] if self._hard is None else self._hard.active(self.x)
        return self._active_hard

    def raise_for_status(self) -> None:
        """Raise :class:`~taskqp.exceptions.InfeasibleError` unless the status is optimal."""
        if self.status == OPTIMAL:
            return
        where = "the hard constraints" if self.failed_level == HARD_LEVEL else f"level {self.failed_level}"
        raise InfeasibleError(f"hierarchy {self.status} at {where}; rows involved: {self.failed_rows}",
                              level=self.failed_level, rows=self.failed_rows, problem=self.problem)


def as_rows(c: LinearConstraints | None, n: int, what: str) -> LinearConstraints | None:
    """The constraints with bounds turned into identity rows (None when nothing is there)."""
    if c is None:
        return None
    if c.n != n:
        raise ShapeError(f"{what} matrix G", (c.m, n), c.G.shape)
    if c.lb is None:
        return c if c.m else None
    return LinearConstraints(np.concatenate([c.G, np.eye(n)]),
                             np.concatenate([c.lower, c.lb]),
                             np.concatenate([c.upper, c.ub]),
                             names=c.row_names() + c.variable_names())


def solve_hierarchy(levels: Sequence[Level], n: int, damping: float = DEFAULT_DAMPING,
                    hard: LinearConstraints | None = None,
                    backend: str | Backend | None = DEFAULT_BACKEND,
                    cache: WorkspaceCache | None = None, rank_tol: float = 1e-9) -> HQPResult:
    """Solve a strict hierarchy of levels lexicographically (see the module docstring).

    Args:
        levels: the levels, highest priority first.
        n: number of variables.
        damping: λ ≥ 0, λ² ‖x‖² enters every level (λ → 0: minimum-norm lexicographic solution).
        hard: constraints every level must satisfy (rows and bounds), or None.
        backend: QP backend name or Backend for the QP levels (ignored when ``cache`` is given).
        cache: a :class:`~taskqp.solvers.backends.WorkspaceCache` kept across calls (warm starts).
        rank_tol: relative singular-value threshold that decides which directions a level locks.

    Raises:
        ShapeError: a term or constraint has not n columns.
        InvalidInputError: bad damping, NaN or inf in a term.
    """
    lam = check_damping(damping)
    if hard is not None:
        if hard.G.shape[1] != n:
            raise ShapeError("hard constraints matrix G", (hard.m, n), hard.G.shape)
        if hard.is_empty:
            hard = None
    if cache is None:
        cache = WorkspaceCache(get_backend(backend))
    ineqs = [as_rows(lv.inequalities, n, f"level {k} inequalities") for k, lv in enumerate(levels)]
    run_levels = list(levels) if levels or hard is None else [Level()]  # only hard rows: min-norm feasible x
    K = len(run_levels)
    A, b, w, starts = [], [], [], np.zeros(K + 1, dtype=np.int64)
    for k, lv in enumerate(run_levels):
        for t in lv.terms:
            if t.A.shape[1] != n:
                raise ShapeError(f"level {k} term {t.name!r} matrix A", (t.A.shape[0], n), t.A.shape)
            A.append(t.A)
            b.append(t.b)
            w.append(t.row_weights())
        starts[k + 1] = starts[k] + sum(t.m for t in lv.terms)
    Jr = np.ascontiguousarray(np.concatenate(A)) if A else np.zeros((0, n))
    vel = np.concatenate(b) if b else np.zeros(0)
    wr = np.concatenate(w) if w else np.zeros(0)
    istarts = np.zeros(K + 1, dtype=np.int64)
    Gi_parts: list[np.ndarray] = []
    lo_parts: list[np.ndarray] = []
    hi_parts: list[np.ndarray] = []
    for k in range(K):
        c = ineqs[k] if k < len(ineqs) else None
        istarts[k + 1] = istarts[k] + (0 if c is None else c.m)
        if c is not None and c.lower is not None and c.upper is not None:  # row bounds: filled at construction
            Gi_parts.append(c.G)
            lo_parts.append(c.lower)
            hi_parts.append(c.upper)
    Gi = np.ascontiguousarray(np.concatenate(Gi_parts)) if Gi_parts else np.zeros((0, n))
    lower_i = np.concatenate(lo_parts) if lo_parts else np.zeros(0)
    upper_i = np.concatenate(hi_parts) if hi_parts else np.zeros(0)
    if hard is not None and hard.lb is not None and hard.ub is not None:
        has_box, lb, ub = True, hard.lb, hard.ub
    else:
        has_box, lb, ub = False, np.full(n, -math.inf), np.full(n, math.inf)
    if hard is not None and hard.m and hard.lower is not None and hard.upper is not None:
        G, lower, upper = np.ascontiguousarray(hard.G), hard.lower, hard.upper
    else:
        G, lower, upper = np.zeros((0, n)), np.zeros(0), np.zeros(0)
    run = HierarchySolver(n, K, cache).run(Jr, vel, wr, starts, lam * lam, rank_tol, lb, ub, has_box, G,
                                           lower, upper, Gi, lower_i, upper_i, istarts)
    failed_rows: list[str] = []
    if run.status == INFEASIBLE and hard is not None:  # name the rows with the caller's labels
        failed_rows, _ = diagnose_infeasibility(hard, backend=cache.backend)
    return HQPResult(run.x, run.status, levels, ineqs, hard, run.failed_level, failed_rows, run.problem,
                     min(run.levels_solved, len(levels)), run.info)
