"""One weighted least-squares level as a QP (the ``"wqp"`` method, and PWDLS (38) with weights 1/p_i).

``solve_weighted`` minimises ::

    Σ_i ‖diag(√w_i) (A_i x − b_i)‖²  +  λ² ‖x‖²
    subject to  lower ≤ G x ≤ upper,   lb ≤ x ≤ ub

that is the QP ``½ xᵀ H x + gᵀ x`` with ``H = 2 (Σ A_iᵀ W_i A_i + λ² I)`` and ``g = −2 Σ A_iᵀ W_i b_i``.
When the unconstrained minimiser ``x = (Σ AᵀWA + λ² I)⁻¹ Σ AᵀWb`` (the minimum-norm least-squares solution
when λ = 0) satisfies the constraints it is the answer, computed directly (Cholesky) and never handed to a QP
solver. ``WeightedSolver`` is the one implementation, for ``solve_weighted`` and for ``tq.solve``'s "wqp".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..exceptions import InvalidInputError, ShapeError
from . import _kernels as kern
from .backends import (
    DEFAULT_BACKEND,
    INFEASIBLE,
    OPTIMAL,
    Backend,
    QPProblem,
    QPResult,
    QPWorkspace,
    WorkspaceCache,
    available_backends,
    get_backend,
)

__all__ = [
    "DEFAULT_DAMPING",
    "LSQTerm",
    "LinearConstraints",
    "WeightedSolver",
    "check_damping",
    "diagnose_infeasibility",
    "solve_weighted",
]

#: Default damping λ of the least-squares methods (λ² ‖q̇‖² is added to the cost).
DEFAULT_DAMPING = 1e-3


@dataclass(slots=True)
class LSQTerm:
    """One least-squares objective term ``Σ_rows weight · (A x − b)²``.

    Attributes:
        A: (m, n) matrix (for example a task Jacobian); a 1-D array is one row.
        b: (m,) target (for example the commanded task velocity).
        weight: scalar, or (m,) vector of per-row weights; every weight ≥ 0.
        name: label used in reports.

    Raises (at construction):
        ShapeError: b or the weights do not match the rows of A.
        InvalidInputError: a negative or NaN weight.
    """

    A: np.ndarray
    b: np.ndarray
    weight: float | np.ndarray = 1.0
    name: str = ""

    def __post_init__(self) -> None:
        A = np.asarray(self.A, dtype=float)
        if A.ndim != 2:
            if A.ndim != 1:
                raise ShapeError(f"LSQTerm {self.name!r} matrix A", "(m, n)", A.shape)
            A = A.reshape(1, -1)
        b = np.asarray(self.b, dtype=float)
        if b.ndim == 0:
            b = b.reshape(1)
        if b.shape != (A.shape[0],):
            raise ShapeError(f"LSQTerm {self.name!r} target b", (A.shape[0],), b.shape)
        w = self.weight
        if type(w) is not float:
            w = np.asarray(w, dtype=float)
            if w.ndim == 0:
                w = float(w)
            elif w.shape != (A.shape[0],):
                raise ShapeError(f"LSQTerm {self.name!r} weights", (A.shape[0],), w.shape)
            elif w.size and not w.min() >= 0.0:  # also catches NaN
                raise InvalidInputError(f"LSQTerm {self.name!r}: weights must be >= 0, received {w}")
        if type(w) is float and not (w >= 0.0 and w != math.inf):
            raise InvalidInputError(f"LSQTerm {self.name!r}: weight must be finite and >= 0, received {w!r}")
        self.A, self.b, self.weight = A, b, w

    @property
    def m(self) -> int:
        """Number of rows."""
        return int(self.A.shape[0])

    def row_weights(self) -> np.ndarray:
        """The weights as an (m,) vector."""
        w = self.weight
        return np.full(self.m, w) if type(w) is float else w  # type: ignore[return-value]


@dataclass(slots=True)
class LinearConstraints:
    """Two-sided linear rows ``lower ≤ G x ≤ upper`` and simple bounds ``lb ≤ x ≤ ub``.

    Attributes:
        G: (m, n) row matrix; ``np.zeros((0, n))`` for none.
        lower, upper: (m,) row bounds (None = −inf / +inf; a scalar fills).  ±inf allowed: a row with
            both sides infinite is inactive (the way to switch a row off while keeping the size fixed).
        lb, ub: (n,) variable bounds, or both None (no bounds); ±inf entries allowed.
        names: m row labels naming the rows of an infeasibility; None = ``"row i"``
            (see :meth:`row_names`).
        bound_names: n labels of the variables for the bounds; None = ``"x[j]"``.

    Raises (at construction):
        ShapeError: mismatched shapes.
        InvalidInputError: NaN or inf in G, NaN in a bound, lower > upper or lb > ub (the message names
            the rows).
    """

    G: np.ndarray
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    lb: np.ndarray | None = None
    ub: np.ndarray | None = None
    names: Sequence[str] | None = None
    bound_names: Sequence[str] | None = None

    @classmethod
    def checked(cls, G: np.ndarray, lower: np.ndarray, upper: np.ndarray, lb: np.ndarray | None,
                ub: np.ndarray | None, names: Sequence[str] | None = None,
                bound_names: Sequence[str] | None = None) -> LinearConstraints:
        """Rows and bounds a solver has already checked (finite, matching shapes), taken as they are: no
        conversion or validation (``__post_init__`` is skipped)."""
        out = object.__new__(cls)
        out.G, out.lower, out.upper, out.lb, out.ub = G, lower, upper, lb, ub
        out.names, out.bound_names = names, bound_names
        return out

    def __post_init__(self) -> None:
        G = np.asarray(self.G, dtype=float)
        if G.ndim != 2:
            raise ShapeError("LinearConstraints matrix G", "(m, n)", G.shape)
        m, n = G.shape
        if m and not math.isfinite(G.sum()):
            raise InvalidInputError("LinearConstraints matrix G: contains NaN or inf")
        self.G = G
        lo = self.lower = _bound(self.lower, m, -math.inf, "LinearConstraints lower")
        hi = self.upper = _bound(self.upper, m, math.inf, "LinearConstraints upper")
        if self.names is not None and len(self.names) != m:
            raise ShapeError("LinearConstraints names", (m,), (len(self.names),))
        if self.bound_names is not None and len(self.bound_names) != n:
            raise ShapeError("LinearConstraints bound_names", (n,), (len(self.bound_names),))
        if m and not (lo <= hi).all():  # one comparison catches NaN and contradictory rows
            _raise_order(lo, hi, self.row_names(), "LinearConstraints rows")
        if self.lb is not None or self.ub is not None:
            lb = self.lb = _bound(self.lb, n, -math.inf, "LinearConstraints lb")
            ub = self.ub = _bound(self.ub, n, math.inf, "LinearConstraints ub")
            if not (lb <= ub).all():
                _raise_order(lb, ub, self.variable_names(), "LinearConstraints bounds")

    # ------------------------------------------------------------------------------------------------
    @classmethod
    def empty(cls, n: int) -> LinearConstraints:
        """No rows and no bounds for n variables."""
        return cls(np.zeros((0, n)))

    @classmethod
    def stack(cls, constraints: Sequence[LinearConstraints | None], n: int | None = None
              ) -> LinearConstraints:
        """Stack several constraint sets: rows concatenated, bounds intersected (max of lb, min of ub).

        None entries are skipped; ``n`` is needed only when every entry is None.  Names are kept (default
        names are made explicit when at least one set has names).  Intersected bounds may contradict
        each other (InvalidInputError naming the variables): report that as an infeasibility by putting
        one of the sets in rows instead.
        """
        items = [c for c in constraints if c is not None]
        if not items:
            if n is None:
                raise InvalidInputError("LinearConstraints.stack: nothing to stack and n not given")
            return cls.empty(n)
        n0 = items[0].n if n is None else n
        for c in items:
            if c.n != n0:
                raise ShapeError("LinearConstraints.stack: number of variables", (n0,), (c.n,))
        if len(items) == 1:
            return items[0]
        rows = [c for c in items if c.m]
        if rows:
            G = np.concatenate([c.G for c in rows])
            lower = np.concatenate([c.lower for c in rows])
            upper = np.concatenate([c.upper for c in rows])
        else:
            G, lower, upper = np.zeros((0, n0)), np.zeros(0), np.zeros(0)
        names = None
        if any(c.names is not None for c in rows):
            names = [s for c in rows for s in c.row_names()]
        lb = ub = None
        bound_names = None
        for c in items:
            if c.lb is not None and c.ub is not None:  # both or neither (__post_init__)
                lb = c.lb if lb is None else np.maximum(lb, c.lb)
                ub = c.ub if ub is None else np.minimum(ub, c.ub)
            if bound_names is None and c.bound_names is not None:
                bound_names = c.bound_names
        return cls(G, lower, upper, lb, ub, names, bound_names)

    @property
    def n(self) -> int:
        """Number of variables."""
        return int(self.G.shape[1])

    @property
    def m(self) -> int:
        """Number of rows."""
        return int(self.G.shape[0])

    @property
    def has_bounds(self) -> bool:
        """Whether simple bounds are present."""
        return self.lb is not None

    @property
    def is_empty(self) -> bool:
        """No rows and no bounds."""
        return self.G.shape[0] == 0 and self.lb is None

    def row_names(self) -> list[str]:
        """The labels of the rows (``names``, or ``"row i"``)."""
        if self.names is not None:
            return [str(s) for s in self.names]
        return [f"row {i}" for i in range(self.m)]

    def variable_names(self) -> list[str]:
        """The labels of the bounds (``bound_names``, or ``"x[j]"``)."""
        if self.bound_names is not None:
            return [str(s) for s in self.bound_names]
        return [f"x[{j}]" for j in range(self.n)]

    def violation(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed violations at x: rows (m,) and bounds (n,; zeros without bounds); 0 where satisfied."""
        v = self.G @ x
        rows = np.maximum(v - self.upper, 0.0) + np.minimum(v - self.lower, 0.0)
        if self.lb is None:
            return rows, np.zeros(self.n)
        bounds = np.maximum(x - self.ub, 0.0) + np.minimum(x - self.lb, 0.0)
        return rows, bounds

    def active(self, x: np.ndarray, tol: float = 1e-7) -> list[str]:
        """Names of the rows and bounds at (within ``tol``·(1+|bound|)) or beyond a finite bound at x."""
        out: list[str] = []
        if self.m:
            hit = _near(self.G @ x, self.lower, self.upper, tol)  # type: ignore[arg-type]
            if hit.any():
                names = self.row_names()
                out += [names[i] for i in np.flatnonzero(hit)]
        if self.lb is not None:
            hit = _near(x, self.lb, self.ub, tol)  # type: ignore[arg-type]
            if hit.any():
                names = self.variable_names()
                out += [names[j] for j in np.flatnonzero(hit)]
        return out


def _near(v: np.ndarray, lo: np.ndarray, hi: np.ndarray, tol: float) -> np.ndarray:
    """Mask of the entries of v at or beyond a finite bound (no inf − inf: |bounds| capped at 1e300)."""
    return (v >= hi - tol * (1.0 + np.minimum(np.abs(hi), 1e300))) | (
        v <= lo + tol * (1.0 + np.minimum(np.abs(lo), 1e300)))


def _bound(value: Any, size: int, default: float, what: str) -> np.ndarray:
    if value is None:
        return np.full(size, default)
    arr = np.asarray(value, dtype=float)
    if arr.shape != (size,):
        if arr.ndim:
            raise ShapeError(what, (size,), arr.shape)
        arr = np.full(size, float(arr))
    return arr


def _raise_order(lo: np.ndarray, hi: np.ndarray, names: list[str], what: str) -> None:
    nan = np.flatnonzero(np.isnan(lo) | np.isnan(hi))
    if nan.size:
        raise InvalidInputError(f"{what}: NaN bound for {[names[i] for i in nan]}")
    bad = np.flatnonzero(lo > hi)
    i = int(bad[0])
    raise InvalidInputError(f"{what}: lower bound above upper bound for {names[i]!r} "
                            f"({lo[i]!r} > {hi[i]!r}); all such: {[names[j] for j in bad]}")


# ---------------------------------------------------------------------------------------------------
def check_damping(damping: float) -> float:
    """λ as a float, finite and ≥ 0 (InvalidInputError otherwise)."""
    try:
        lam = float(damping)
    except (TypeError, ValueError):
        raise InvalidInputError(f"damping: expected a number, received {damping!r}") from None
    if not (lam >= 0.0 and lam != math.inf):
        raise InvalidInputError(f"damping: must be finite and >= 0, received {damping!r}")
    return lam


#: The largest excess (rad/s) of a QP solution over its joint bounds put down to the solvers' primal tolerance
#: (about 1e-6 rad/s) and clipped away without a word; a larger one is clipped too and reported.
BOUND_TOLERANCE = 1e-5


def into_bounds(x: np.ndarray, lb: np.ndarray, ub: np.ndarray, info: dict[str, Any]) -> np.ndarray:
    """x clipped into its hard joint bounds [lb, ub] (rad/s). The QP solvers meet them to their primal tolerance,
    so that one step could pass an acceleration limit by 1e-6 rad/s; the robot is sent the clipped command. An
    excess above ``BOUND_TOLERANCE`` is clipped too and reported in ``info["bound_excess"]`` (rad/s)."""
    excess = max(float(np.max(lb - x)), float(np.max(x - ub)))
    if not excess > 0.0:
        return x
    if excess > BOUND_TOLERANCE:
        info["bound_excess"] = excess
    return np.minimum(np.maximum(x, lb), ub)


class WeightedSolver:
    """One weighted level as a QP, with the buffers and workspace of one size kept across control steps.

    ``run`` forms ``H = Σ w JᵀJ + λ² I`` and ``f = −Σ w Jᵀẋ`` in one compiled call (``_kernels.wqp_solve``),
    takes the unconstrained minimiser when it satisfies every row and bound, and calls the QP solver only when it
    does not. A solver failure on a feasible problem is retried with more regularization, then with the other
    installed backends (``info["retried"]``); an infeasible one is diagnosed (``info["rows"]``,
    ``info["least_violating"]``, ``info["problem"]``).
    """

    def __init__(self, n: int, cache: WorkspaceCache) -> None:
        self.n, self.cache = n, cache
        self.H = np.zeros((n, n))
        self.f = np.zeros(n)

    def run(self, Jr: np.ndarray, vel: np.ndarray, w: np.ndarray, lam2: float, lb: np.ndarray, ub: np.ndarray,
            has_box: bool, G: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> QPResult:
        """Minimise Σ w (J x − ẋ)² + λ² ‖x‖² subject to lower ≤ G x ≤ upper and (when ``has_box``) lb ≤ x ≤ ub.

        ``objective`` is xᵀNx − 2 rᵀx (the least-squares cost minus its constant); ``info["path"]`` is
        ``"closed_form"`` or ``"qp"``. Raises InvalidInputError on NaN or inf in the rows.
        """
        n, H, f = self.n, self.H, self.f
        x: np.ndarray = np.empty(n)
        code = kern.wqp_solve(Jr, vel, w, lam2, lb, ub, has_box, G, lower, upper, H, f, x)
        if code == kern.NOT_FINITE:
            raise InvalidInputError("weighted QP: NaN or inf in the objective rows")
        if code == kern.NOT_PD:  # λ = 0 and rank-deficient rows: the minimum-norm least-squares point
            x = np.linalg.lstsq(H, -f, rcond=1e-12)[0]
            code = kern.SOLVED if kern.feasible(x, lb, ub, has_box, G, lower, upper) else kern.NEED_QP
        if code == kern.SOLVED:
            return QPResult(x, OPTIMAL, None, float(f @ x), {"path": "closed_form"})
        if not (has_box or G.shape[0]):  # no constraint at all: the minimiser is the answer
            return QPResult(x, OPTIMAL, None, float(f @ x), {"path": "closed_form"})
        blb, bub = (lb, ub) if has_box else (None, None)
        res = self.cache.get(0, n, G.shape[0], 0, has_box).solve(H, f, G, upper, lower, blb, bub, check=False)
        if not res.ok and res.status != INFEASIBLE:
            res = self._retry(H, f, G, upper, lower, blb, bub, res)
        res.objective *= 2.0
        res.info["path"] = "qp"
        if res.status == OPTIMAL and has_box:
            res.x = into_bounds(res.x, lb, ub, res.info)
        if res.status != OPTIMAL:
            hard = LinearConstraints.checked(G, lower, upper, blb, bub)
            if res.status == INFEASIBLE:
                names, x_lv = diagnose_infeasibility(hard, backend=self.cache.backend)
                res.info["rows"] = names
                res.info["least_violating"] = x_lv
            res.info["problem"] = QPProblem(2.0 * H, 2.0 * f, G, upper, lower, blb, bub)
        return res

    def _retry(self, H: np.ndarray, f: np.ndarray, G: np.ndarray, upper: np.ndarray, lower: np.ndarray,
               lb: np.ndarray | None, ub: np.ndarray | None, res: QPResult) -> QPResult:
        Hr = H.copy()
        delta = 1e-7 * max(1.0, float(np.trace(H)))
        Hr[np.diag_indices_from(Hr)] += delta
        tried = []
        ws = self.cache.get(0, self.n, G.shape[0], 0, lb is not None)
        ws.reset()
        out = ws.solve(Hr, f, G, upper, lower, lb, ub, check=False)
        tried.append({"level": 0, "regularization": delta, "backend": self.cache.backend.name, "ok": out.ok})
        for name in available_backends():
            if out.ok or out.status == INFEASIBLE:
                break
            if name != self.cache.backend.name:
                out = get_backend(name).solve_once(Hr, f, G, upper, lower, lb, ub, check=False)
                tried.append({"level": 0, "regularization": delta, "backend": name, "ok": out.ok})
        out.info["retried"] = tried
        return out if out.ok or out.status == INFEASIBLE else res


def stack_terms(rows: Sequence[LSQTerm], n: int, what: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, b, per-row weights) of the terms stacked (ShapeError when a term has not n columns)."""
    for t in rows:
        if t.A.shape[1] != n:
            raise ShapeError(f"{what} term {t.name!r} matrix A", (t.A.shape[0], n), t.A.shape)
    if not rows:
        return np.zeros((0, n)), np.zeros(0), np.zeros(0)
    return (np.ascontiguousarray(np.concatenate([t.A for t in rows])), np.concatenate([t.b for t in rows]),
            np.concatenate([t.row_weights() for t in rows]))


def solve_weighted(rows: Sequence[LSQTerm], n: int, damping: float = DEFAULT_DAMPING,
                   constraints: LinearConstraints | None = None,
                   backend: str | Backend | None = DEFAULT_BACKEND,
                   workspace: QPWorkspace | WorkspaceCache | None = None) -> QPResult:
    """Minimise ``Σ_i w_i ‖A_i x − b_i‖² + λ² ‖x‖²`` subject to ``constraints`` (one weighted
    level; the cost of eq. (40), corrected).

    Args:
        rows: the objective terms.
        n: number of variables.
        damping: λ ≥ 0 (enters as λ² ‖x‖², as in (38)).
        constraints: rows ``lower ≤ G x ≤ upper`` and bounds; None or empty → closed form, no QP.
        backend: QP backend name (or Backend) for the constrained case (ignored when ``workspace`` is given).
        workspace: a :class:`~taskqp.solvers.backends.QPWorkspace` of size ``(n, constraints.m, 0,
            constraints.has_bounds)`` or a ``WorkspaceCache``, kept across control steps (warm start).

    Returns:
        QPResult with ``objective`` = the least-squares cost minus the constant Σ w‖b‖² and ``info["path"]``
        ``"closed_form"`` or ``"qp"``. On infeasibility ``status`` is ``"infeasible"``, ``x`` the fallback of
        :func:`~taskqp.solvers.backends.fallback_x`, ``info["rows"]`` names the rows and bounds involved,
        ``info["least_violating"]`` is the least-violation point and ``info["problem"]`` the QP that failed.

    Raises:
        ShapeError: a term or the constraints do not have n columns.
        InvalidInputError: negative or non-finite damping, NaN or inf in the objective terms.
    """
    lam = check_damping(damping)
    A, b, w = stack_terms(rows, n, "solve_weighted")
    c = constraints if constraints is not None else LinearConstraints.empty(n)
    if c.G.shape[1] != n:
        raise ShapeError("constraints matrix G", (c.m, n), c.G.shape)
    if isinstance(workspace, QPWorkspace):
        box = c.lb is not None
        if workspace.n != n or workspace.n_in != c.m or workspace.n_eq != 0 or workspace.box != box:
            raise ShapeError("workspace size (n, n_in, n_eq, box)", (n, c.m, 0, box),
                             (workspace.n, workspace.n_in, workspace.n_eq, workspace.box))
        cache = WorkspaceCache(workspace.backend or backend)
        cache.put(0, workspace)
    else:
        cache = workspace if workspace is not None else WorkspaceCache(get_backend(backend))
    has_box = c.lb is not None
    lb = c.lb if has_box else np.full(n, -math.inf)
    ub = c.ub if has_box else np.full(n, math.inf)
    res = WeightedSolver(n, cache).run(A, b, w, lam * lam, lb, ub, has_box, np.ascontiguousarray(c.G),  # type: ignore[arg-type]
                                       c.lower, c.upper)  # type: ignore[arg-type]
    if res.status == INFEASIBLE and constraints is not None:  # name the rows with the caller's labels
        res.info["rows"], res.info["least_violating"] = diagnose_infeasibility(constraints, backend=cache.backend)
    return res


def diagnose_infeasibility(constraints: LinearConstraints, backend: str | Backend | None = DEFAULT_BACKEND,
                           tol: float = 1e-7) -> tuple[list[str], np.ndarray]:
    """Names of the rows and bounds involved in an infeasibility, and the least-violating point.

    Solves the always-feasible elastic problem ``min ½‖s‖² + ½‖t‖² + ½·1e-8‖x‖²`` subject to
    ``lower ≤ G x − s ≤ upper`` and ``lb ≤ x − t ≤ ub``; the rows and bounds whose slack exceeds
    ``tol``·(1 + |bound|) are the ones that cannot hold together.  Returns ``([], x)`` when nothing
    needs relaxing.
    """
    n, m = constraints.n, constraints.m
    box = constraints.has_bounds
    nt = n if box else 0
    nv = n + m + nt
    H = np.eye(nv)
    H.flat[: n * nv : nv + 1] = 1e-8
    C = np.zeros((m + nt, nv))
    C[:m, :n] = constraints.G
    C[:m, n:n + m] = -np.eye(m)
    lo = [constraints.lower]
    hi = [constraints.upper]
    if box:
        C[m:, :n] = np.eye(n)
        C[m:, n + m:] = -np.eye(n)
        lo.append(constraints.lb)
        hi.append(constraints.ub)
    lo_all: np.ndarray = np.concatenate(lo)  # type: ignore[arg-type]
    hi_all: np.ndarray = np.concatenate(hi)  # type: ignore[arg-type]
    res = get_backend(backend).solve_once(H, np.zeros(nv), C, hi_all, lo_all, check=False)
    if not res.ok:  # pragma: no cover - the elastic problem is always feasible
        return constraints.row_names() + (constraints.variable_names() if box else []), np.zeros(n)
    x = res.x[:n]
    slack = np.abs(res.x[n:])
    scale = np.maximum(np.where(np.isfinite(lo_all), np.abs(lo_all), 0.0),
                       np.where(np.isfinite(hi_all), np.abs(hi_all), 0.0))
    hit = slack > tol * (1.0 + scale)
    names: list[str] = []
    if hit[:m].any():
        rn = constraints.row_names()
        names += [rn[i] for i in np.flatnonzero(hit[:m])]
    if box and hit[m:].any():
        vn = constraints.variable_names()
        names += [vn[j] for j in np.flatnonzero(hit[m:])]
    return names, x
