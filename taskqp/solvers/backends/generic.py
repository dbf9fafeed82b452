"""The generic path through ``qpsolvers.solve_problem`` (every backend; osqp, clarabel and quadprog use only
this), and its workspace that passes the previous solution as the initial guess."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ...exceptions import InvalidInputError, ShapeError
from .base import _INF, FAILED, INFEASIBLE, QPProblem, QPResult, QPWorkspace

if TYPE_CHECKING:
    from . import Backend

def _qpsolvers_inequalities(p: QPProblem) -> tuple[np.ndarray | None, np.ndarray | None,
                                                   np.ndarray | None, np.ndarray | None]:
    """Turn two-sided rows and partly infinite bounds into qpsolvers' ``G x ≤ h`` plus finite box."""
    G_parts: list[np.ndarray] = []
    h_parts: list[np.ndarray] = []
    if p.C is not None:
        up = np.isfinite(p.u)  # type: ignore[arg-type]
        lo = np.isfinite(p.l)  # type: ignore[arg-type]
        if up.any():
            G_parts.append(p.C[up])
            h_parts.append(p.u[up])  # type: ignore[index]
        if lo.any():
            G_parts.append(-p.C[lo])
            h_parts.append(-p.l[lo])  # type: ignore[index]
    lb, ub = p.lb, p.ub
    if lb is not None and ub is not None and not (np.isfinite(lb).all() and np.isfinite(ub).all()):
        # qpsolvers hands box bounds to some solvers (quadprog, clarabel) as rows with inf right-hand
        # sides: pass the finite ones as rows instead.
        eye = np.eye(p.n)
        fu, fl = np.isfinite(ub), np.isfinite(lb)
        if fu.any():
            G_parts.append(eye[fu])
            h_parts.append(ub[fu])
        if fl.any():
            G_parts.append(-eye[fl])
            h_parts.append(-lb[fl])
        lb = ub = None
    if not G_parts:
        return None, None, lb, ub
    return np.vstack(G_parts), np.concatenate(h_parts), lb, ub


def _generic_iterations(extras: dict[str, Any]) -> int | None:
    info = extras.get("info")
    for obj, attr in ((info, "iter"), (info, "iter_count")):
        if obj is not None and hasattr(obj, attr):
            return int(getattr(obj, attr))
    if "iterations" in extras:
        it = extras["iterations"]
        return int(it[0]) if np.ndim(it) else int(it)
    return None


def _generic_status_text(extras: dict[str, Any]) -> str:
    info = extras.get("info")
    if info is not None:
        return str(getattr(info, "status", info))
    return str(extras.get("status", "not found"))


def _generic_failure_status(name: str, extras: dict[str, Any]) -> str | None:
    """INFEASIBLE/FAILED when the solver says why it stopped, None when it does not tell."""
    text = _generic_status_text(extras).lower().replace("_", " ")
    if "infeasible" in text and "dual" not in text:
        return INFEASIBLE
    if text in ("not found", ""):
        return None
    return FAILED


def _classify_failure(problem: QPProblem) -> str:
    """Decide between "infeasible" and "failed" with an LP feasibility check (only run on failures)."""
    try:
        from scipy.optimize import linprog
    except ImportError:  # pragma: no cover - scipy comes with qpsolvers
        return FAILED
    n = problem.n
    A_ub_parts, b_ub_parts = [], []
    if problem.C is not None:
        up, lo = np.isfinite(problem.u), np.isfinite(problem.l)  # type: ignore[arg-type]
        A_ub_parts += [problem.C[up], -problem.C[lo]]
        b_ub_parts += [problem.u[up], -problem.l[lo]]  # type: ignore[index]
    A_ub = np.vstack(A_ub_parts) if A_ub_parts else None
    b_ub = np.concatenate(b_ub_parts) if b_ub_parts else None
    lo = problem.lb if problem.lb is not None else np.full(n, -_INF)
    hi = problem.ub if problem.ub is not None else np.full(n, _INF)
    bounds = [(None if not np.isfinite(a) else a, None if not np.isfinite(b) else b) for a, b in zip(lo, hi,
                                                                                                   strict=True)]
    try:
        res = linprog(np.zeros(n), A_ub=A_ub, b_ub=b_ub, A_eq=problem.A_eq, b_eq=problem.b_eq,
                      bounds=bounds, method="highs")
    except Exception:
        return FAILED
    return INFEASIBLE if res.status == 2 else FAILED


class GenericWorkspace(QPWorkspace):
    """Workspace for backends without a direct path: the generic qpsolvers call, initial guess = last x."""

    def __init__(self, backend: Backend, n: int, n_in: int, n_eq: int, box: bool) -> None:
        super().__init__(n, n_in, n_eq, box)
        self._backend = backend
        self.backend = backend.name
        self._x0: np.ndarray | None = None
        self._last: QPProblem | None = None

    def reset(self) -> None:
        """Forget the initial guess."""
        self._x0 = None

    def solve(self, H: np.ndarray, g: np.ndarray, C: np.ndarray | None = None,
              u: np.ndarray | None = None, l: np.ndarray | None = None, lb: np.ndarray | None = None,
              ub: np.ndarray | None = None, A_eq: np.ndarray | None = None, b_eq: np.ndarray | None = None,
              *, check: bool = True) -> QPResult:
        """Solve through qpsolvers; see :class:`QPWorkspace`."""
        self._fill_cost(H, g)
        if self.n_in and C is None:
            raise ShapeError("QP inequality matrix C", (self.n_in, self.n), None)
        if self.n_eq and A_eq is None:
            raise ShapeError("QP equality matrix A_eq", (self.n_eq, self.n), None)
        if not self.box and (lb is not None or ub is not None):
            raise InvalidInputError("this workspace was made with box=False: lb/ub not accepted")
        if not self.n_in:
            C = u = l = None
        if not self.n_eq:
            A_eq = b_eq = None
        p = QPProblem.build(H, g, C, u, l, lb, ub, A_eq, b_eq)
        if p.C is not None and p.C.shape[0] != self.n_in:
            raise ShapeError("QP inequality matrix C", (self.n_in, self.n), p.C.shape)
        if p.A_eq is not None and p.A_eq.shape[0] != self.n_eq:
            raise ShapeError("QP equality matrix A_eq", (self.n_eq, self.n), p.A_eq.shape)
        self._last = p
        res = self._backend.solve_problem(p, x0=self._x0)
        self._x0 = res.x if res.ok else None
        return res

    def problem(self) -> QPProblem:
        """The data of the last solve."""
        if self._last is None:
            raise InvalidInputError("no problem solved yet")
        return self._last
