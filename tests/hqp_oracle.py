"""A plain numpy reference of the strict hierarchy (the test oracle of ``taskqp.solvers.hqp``).

The same lexicographic problem as the compiled hierarchy of taskqp, written level by level with numpy and
LAPACK, kept independent of the library's kernels: the tests compare what is unique (level residuals, their
lexicographic order, feasibility), not q̇ where several velocities are optimal to the tolerance.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.linalg.lapack import dgesvd as _dgesvd

from taskqp.exceptions import InfeasibleError, InvalidInputError, ShapeError
from taskqp.solvers.backends import (
    DEFAULT_BACKEND,
    FAILED,
    INFEASIBLE,
    OPTIMAL,
    Backend,
    QPProblem,
    WorkspaceCache,
    get_backend,
)
from taskqp.solvers.qp import DEFAULT_DAMPING, LinearConstraints, LSQTerm, diagnose_infeasibility
from taskqp.solvers.qp import check_damping as _check_damping


def _spd_solve(N: np.ndarray, r: np.ndarray) -> np.ndarray:
    """N x = r for symmetric N: Cholesky when positive definite, else minimum-norm least squares."""
    try:
        return np.linalg.solve(np.linalg.cholesky(N).T, np.linalg.solve(np.linalg.cholesky(N), r))
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(N, r, rcond=1e-12)[0]


def _raise_if_nan(rows: Sequence[LSQTerm], what: str) -> None:
    bad = [t.name or f"term {i}" for i, t in enumerate(rows) if not (np.isfinite(t.A).all() and np.isfinite(t.b).all())]
    if bad:
        raise InvalidInputError(f"{what}: NaN or inf in the objective terms {bad}")


#: ``HQPResult.failed_level`` when the hard constraints themselves are infeasible.
HARD_LEVEL = -1
#: Floor of λ² in the QP levels, relative to max(1, ‖√W A‖²_F): keeps each QP well enough conditioned
#: for the active-set solvers (daqp reports false infeasibility below ~1e-11).
MIN_QP_REGULARIZATION = 1e-10
_RETRY_REGULARIZATION = 1e-7  # floor used when a feasible level's QP failed once
_WIDEN = 1e-12  # a bound not containing the current point (by solver tolerance) is widened to it
_SKIP_SVD = 1e-8  # last level: no SVD when λ² ≥ _SKIP_SVD ‖√W A‖²_F


@dataclass(slots=True)
class Level:
    """One priority level.

    Attributes:
        terms: equality objective rows ``w ‖A x − b‖²`` (several terms = weighted inside the level).
        inequalities: rows ``lower ≤ G x ≤ upper`` (its bounds are treated as rows too) that are soft at
            this level (their slacks are minimised together with the terms) and hard for every lower
            level (relaxed by the optimal slack).
        name: label used in reports.
    """

    terms: list[LSQTerm] = field(default_factory=list)
    inequalities: LinearConstraints | None = None
    name: str = ""


class HQPResult:
    """Outcome of :func:`solve_hierarchy`.

    Attributes:
        x: solution (n,); never NaN (zero velocity when the hard constraints are infeasible, the solution
            of the last level solved when a later QP fails).
        status: ``"optimal"``, ``"infeasible"`` (hard constraints contradictory) or ``"failed"``
            (a QP failed numerically at ``failed_level``).
        failed_level: index of the failing level, ``HARD_LEVEL`` (-1) for the hard constraints, else None.
        failed_rows: names of the rows and bounds involved in the infeasibility (least-violation analysis).
        problem: the QP that failed (in that level's variables (z, s), x = info["x_base"] + info["Z"] z),
            kept for inspection; None when optimal.
        levels_solved: number of levels solved (all of them when optimal).
        info: ``"paths"`` (per level ``"closed_form"``/``"qp"``/``"fixed"``), ``"ranks"`` (directions each
            level locks; -1 for a last level solved without SVD), on failure ``"Z"``, ``"x_base"``,
            ``"solver_status"``.

    Computed on first access, at x:
        residuals: per level, ‖A x − b‖ of its stacked equality rows (unweighted).
        violations: per level, norm of the violation of its inequality rows.
        active: per level, names of its inequality rows at or beyond a bound.
        active_hard: names of the hard rows and bounds at or beyond a bound.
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
            out = []
            for lv in self._levels:
                out.append(math.sqrt(sum(float(np.sum((t.A @ self.x - t.b) ** 2)) for t in lv.terms)))
            self._residuals = out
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


def _as_rows(c: LinearConstraints | None, n: int, what: str) -> LinearConstraints | None:
    """The constraints with bounds turned into identity rows (None when nothing is there)."""
    if c is None:
        return None
    if c.n != n:
        raise ShapeError(f"{what} matrix G", (c.m, n), c.G.shape)
    if c.lb is None:
        return c if c.m else None
    return LinearConstraints(np.concatenate([c.G, np.eye(n)]),
                             np.concatenate([c.lower, c.lb]),  # type: ignore[list-item]
                             np.concatenate([c.upper, c.ub]),  # type: ignore[list-item]
                             names=c.row_names() + c.variable_names())


def _stack_terms(terms: Sequence[LSQTerm], n: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(√W A, √W b) stacked over the terms of a level."""
    if len(terms) == 1:
        t = terms[0]
        if t.A.shape[1] != n:
            raise ShapeError(f"level {k} term {t.name!r} matrix A", (t.A.shape[0], n), t.A.shape)
        w = t.weight
        if type(w) is float:
            if w == 1.0:
                return t.A, t.b
            sw: Any = math.sqrt(w)
            return t.A * sw, t.b * sw
        sw = np.sqrt(w)
        return t.A * sw[:, None], t.b * sw
    for t in terms:
        if t.A.shape[1] != n:
            raise ShapeError(f"level {k} term {t.name!r} matrix A", (t.A.shape[0], n), t.A.shape)
    if not terms:
        return np.zeros((0, n)), np.zeros(0)
    sw = np.sqrt(np.concatenate([t.row_weights() for t in terms]))
    return (np.concatenate([t.A for t in terms]) * sw[:, None], np.concatenate([t.b for t in terms]) * sw)


def _svd(B: np.ndarray, full: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if _dgesvd is not None:
        u, s, vt, info = _dgesvd(B, compute_uv=1, full_matrices=1 if full else 0)
        if info == 0:
            return u, s, vt
    return np.linalg.svd(B, full_matrices=full)  # type: ignore[return-value]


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
        backend: QP backend name or Backend for the QP levels (ignored when ``cache`` is given: the
            cache's backend is used).
        cache: a :class:`~taskqp.solvers.backends.WorkspaceCache` kept across control steps (one
            warm-started workspace per level and size); None → one-shot direct solves.
        rank_tol: relative singular-value threshold that decides which directions a level locks.

    Raises:
        ShapeError: a term or constraint has not n columns.
        InvalidInputError: bad damping, NaN or inf in a term.
    """
    lam = _check_damping(damping)
    lam2 = lam * lam
    K = len(levels)
    if hard is not None:
        if hard.G.shape[1] != n:
            raise ShapeError("hard constraints matrix G", (hard.m, n), hard.G.shape)
        if hard.is_empty:
            hard = None
    has_hard = hard is not None
    stacked = [_stack_terms(lv.terms, n, k) for k, lv in enumerate(levels)]
    ineqs = [None if lv.inequalities is None else _as_rows(lv.inequalities, n, f"level {k} inequalities")
             for k, lv in enumerate(levels)]
    if not K and has_hard:  # only the hard constraints: the minimum-norm feasible point
        stacked.append((np.zeros((0, n)), np.zeros(0)))
        ineqs.append(None)
    n_solve = len(stacked)
    be = cache.backend if cache is not None else (get_backend(backend) if has_hard or any(
        c is not None for c in ineqs) else None)

    x = np.zeros(n)
    x_zero = True  # x is still exactly zero (skips the shifts of the first level)
    Z: np.ndarray | None = None  # None = identity (nothing locked yet)
    r = n
    closed = not has_hard
    hard_ok = not has_hard
    # x-space stack of the rows every QP level must satisfy: hard rows, bounds as rows once Z ≠ I,
    # relaxed inequalities of the levels above
    if hard is not None and hard.m:
        SG, Slo, Shi = hard.G, hard.lower, hard.upper
    else:
        SG, Slo, Shi = np.zeros((0, n)), np.zeros(0), np.zeros(0)
    box_pending = hard is not None and hard.lb is not None  # bounds not yet moved into the row stack
    paths: list[str] = []
    ranks: list[int] = []
    status, failed_level, failed_rows, problem = OPTIMAL, None, [], None
    info: dict[str, Any] = {"paths": paths, "ranks": ranks}
    solved = 0
    for k in range(n_solve):
        WA, Wb = stacked[k]
        ineq = ineqs[k]
        last = k == n_solve - 1
        if r == 0:  # every direction is locked: x is fixed; record this level's inequalities
            if ineq is not None:
                v = ineq.G @ x
                SG = np.concatenate([SG, ineq.G])
                Slo = np.concatenate([Slo, np.minimum(ineq.lower, v)])  # type: ignore[arg-type]
                Shi = np.concatenate([Shi, np.maximum(ineq.upper, v)])  # type: ignore[arg-type]
            paths.append("fixed")
            ranks.append(0)
            solved += 1
            continue
        mk = WA.shape[0]
        B = WA if Z is None else WA @ Z
        rhs = Wb if x_zero else Wb - WA @ x
        # ---- the level's numerical rank in the free directions (shared by both paths) --------------
        rank = 0
        truncated = True
        fro2 = 0.0
        if mk:
            fro2 = float(np.vdot(WA, WA))
            if not math.isfinite(fro2 + float(np.vdot(Wb, Wb))):
                _raise_if_nan(levels[k].terms, f"solve_hierarchy level {k}")
            if last and lam2 >= _SKIP_SVD * fro2:
                truncated = False
                rank = -1
            else:
                U, s, Vt = _svd(B, not last)
                rank = int(np.count_nonzero(s > rank_tol * math.sqrt(fro2)))
                if rank:
                    sr = s[:rank]
                    Vr = Vt[:rank]
                    cr = sr * (U[:, :rank].T @ rhs)  # Vr Btᵀ rhs, Bt = Ur Sr Vr the truncated level
        if closed and ineq is None:
            # ---- closed form (x ⟂ span(Z) is kept, so the damping term reduces to λ²‖z‖²) ----------
            if not truncated:
                N = B.T @ B
                N.flat[:: r + 1] += lam2
                z = _spd_solve(N, B.T @ rhs)
                x = x + (z if Z is None else Z @ z)
                x_zero = False
            elif rank:
                z = Vr.T @ (cr / (sr * sr + lam2))
                x = x + (z if Z is None else Z @ z)
                x_zero = False
                if not last:
                    Vn = Vt[rank:].T
                    Z = Vn if Z is None else Z @ Vn
                    r = Z.shape[1]
                    if r:
                        x = x - Z @ (Z.T @ x)
            paths.append("closed_form")
            ranks.append(rank)
            solved += 1
            continue

        # ---- QP level in (z, s) --------------------------------------------------------------------
        closed = False
        ns = ineq.G.shape[0] if ineq is not None else 0
        nv = r + ns
        qlam2 = max(lam2, MIN_QP_REGULARIZATION * max(1.0, fro2))
        if not truncated:
            Hz = B.T @ B
            Hz.flat[:: r + 1] += qlam2
            Hz *= 2.0
            gz = -2.0 * (B.T @ rhs)
        elif rank:
            Hz = (Vr.T * (2.0 * sr * sr)) @ Vr
            Hz.flat[:: r + 1] += 2.0 * qlam2
            gz = -2.0 * (Vr.T @ cr)
        else:
            Hz = np.zeros((r, r))
            Hz.flat[:: r + 1] = 2.0 * qlam2
            gz = np.zeros(r)
        if not x_zero:
            gz += (2.0 * qlam2) * (x if Z is None else Z.T @ x)
        if box_pending and Z is not None:  # bounds become rows once x is parametrised
            SG = np.concatenate([SG, np.eye(n)])
            Slo = np.concatenate([Slo, hard.lb])  # type: ignore[union-attr]
            Shi = np.concatenate([Shi, hard.ub])  # type: ignore[union-attr]
            box_pending = False
        nS = SG.shape[0]
        if nS:
            R = SG if Z is None else SG @ Z
            if x_zero:  # (first level) no shift; copy only when widening writes into the bounds
                lo, hi = (Slo.copy(), Shi.copy()) if hard_ok else (Slo, Shi)
            else:
                v = SG @ x
                lo = Slo - v
                hi = Shi - v
            if hard_ok:
                np.minimum(lo, -_WIDEN, out=lo)
                np.maximum(hi, _WIDEN, out=hi)
        lbz = ubz = None
        if box_pending:  # Z is None: the hard bounds stay simple bounds on z
            if x_zero:
                lbz, ubz = (hard.lb.copy(), hard.ub.copy()) if hard_ok else (hard.lb, hard.ub)  # type: ignore
            else:
                lbz = hard.lb - x  # type: ignore[union-attr,operator]
                ubz = hard.ub - x  # type: ignore[union-attr,operator]
            if hard_ok:
                np.minimum(lbz, -_WIDEN, out=lbz)
                np.maximum(ubz, _WIDEN, out=ubz)
            if ns:
                lbz = np.concatenate([lbz, np.full(ns, -math.inf)])
                ubz = np.concatenate([ubz, np.full(ns, math.inf)])
        if ns:
            H = np.zeros((nv, nv))
            H[:r, :r] = Hz
            H.flat[r * nv + r:: nv + 1] = 2.0
            g = np.zeros(nv)
            g[:r] = gz
            C = np.zeros((nS + ns, nv))
            Gk = ineq.G  # type: ignore[union-attr]
            vk = Gk @ x
            if nS:
                C[:nS, :r] = R
                lo = np.concatenate([lo, ineq.lower - vk])  # type: ignore[union-attr,operator]
                hi = np.concatenate([hi, ineq.upper - vk])  # type: ignore[union-attr,operator]
            else:
                lo = ineq.lower - vk  # type: ignore[union-attr,operator]
                hi = ineq.upper - vk  # type: ignore[union-attr,operator]
            C[nS:, :r] = Gk if Z is None else Gk @ Z
            C[nS:, r:].flat[:: ns + 1] = -1.0
        else:
            H, g = Hz, gz
            if nS:
                C = R
            else:
                C, lo, hi = np.zeros((0, r)), np.zeros(0), np.zeros(0)
        n_rows = C.shape[0]
        if cache is not None:
            ws = cache.get(k, nv, n_rows, 0, lbz is not None)
            res = ws.solve(H, g, C, hi, lo, lbz, ubz, check=False)  # bounds derived from validated data
        else:
            ws = None
            res = be.solve_once(H, g, C, hi, lo, lbz, ubz, check=False)  # type: ignore[union-attr]
        if not res.ok:
            _raise_if_nan([t for lv in levels for t in lv.terms], "solve_hierarchy")
            rows: list[str] = []
            if not hard_ok:
                rows, _ = diagnose_infeasibility(hard, backend=be)  # type: ignore[arg-type]
            if not rows:
                # the level is feasible (z = 0 is, or the hard constraints are): a numerical failure,
                # typically a nearly singular H at tiny damping; retry once with a stronger regulariser
                q2 = max(qlam2 * 1e3, _RETRY_REGULARIZATION * max(1.0, fro2))
                H.flat[: r * (nv + 1): nv + 1] += 2.0 * (q2 - qlam2)
                g[:r] += (2.0 * (q2 - qlam2)) * (x if Z is None else Z.T @ x)
                if ws is not None:
                    ws.reset()
                    res = ws.solve(H, g, C, hi, lo, lbz, ubz, check=False)
                else:
                    res = be.solve_once(H, g, C, hi, lo, lbz, ubz, check=False)  # type: ignore[union-attr]
                info.setdefault("regularized", []).append(k)
        if not res.ok:
            problem = QPProblem(H, g, C if n_rows else None, hi if n_rows else None, lo if n_rows else None,
                                lbz, ubz)
            info["Z"] = np.eye(n) if Z is None else Z
            info["x_base"] = x
            info["solver_status"] = res.info.get("solver_status")
            if rows:
                status, failed_level, failed_rows = INFEASIBLE, HARD_LEVEL, rows
                x = np.zeros(n)
            else:
                status, failed_level = FAILED, k
            break
        hard_ok = True
        zs = res.x
        x = x + (zs[:r] if Z is None else Z @ zs[:r])
        x_zero = False
        if ineq is not None:  # relax this level's rows by their optimal slack, for the levels below
            v = ineq.G @ x
            SG = np.concatenate([SG, ineq.G])
            Slo = np.concatenate([Slo, np.minimum(ineq.lower, v)])  # type: ignore[arg-type]
            Shi = np.concatenate([Shi, np.maximum(ineq.upper, v)])  # type: ignore[arg-type]
        if not last and rank > 0:
            Vn = Vt[rank:].T
            Z = Vn if Z is None else Z @ Vn
            r = Z.shape[1]
        paths.append("qp")
        ranks.append(rank)
        solved += 1
    if not math.isfinite(x.sum()):
        _raise_if_nan([t for lv in levels for t in lv.terms], "solve_hierarchy")
        x = np.zeros(n)  # pragma: no cover - defensive: never hand out NaN
        status = FAILED
    return HQPResult(x, status, levels, ineqs, hard, failed_level, failed_rows, problem, solved, info)
