"""The array-level QP interface shared by every backend: problem, result, fallback, workspace base class.

Every backend solves the same dense convex QP ``min ½ xᵀ H x + gᵀ x`` subject to ``l ≤ C x ≤ u``,
``lb ≤ x ≤ ub`` and ``A_eq x = b_eq`` (see :mod:`taskqp.solvers.backends`).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ...exceptions import InvalidInputError, ShapeError

OPTIMAL = "optimal"
INFEASIBLE = "infeasible"
FAILED = "failed"

#: Backend used when none is named: daqp called directly (dual active set, exact on these small dense
#: problems; the fastest path measured: ≈ 7 µs one-shot, ≈ 8–9 µs through a warm workspace including the
#: Python copies, for a 7-variable QP with 14 bounds and 20 rows; proxqp ≈ 70 µs, osqp/clarabel ≈ 1 ms).
DEFAULT_BACKEND = "daqp"
#: daqp's primal tolerance is 1e-6 by default: a joint on its limit would creep past it by ~1e-7 rad per step.
DAQP_SETTINGS = {"primal_tol": 1e-12}

_INF = math.inf
_F64 = np.dtype(np.float64)


# ---------------------------------------------------------------------------------------------------
# Problem and result
# ---------------------------------------------------------------------------------------------------
@dataclass(slots=True)
class QPResult:
    """Outcome of one QP solve.

    Attributes:
        x: solution (n,); never NaN: the fallback of :func:`fallback_x` unless ``status == "optimal"``.
        status: ``"optimal"``, ``"infeasible"`` or ``"failed"``.
        iterations: solver iterations when the solver reports them, else None.
        objective: ½ xᵀ H x + gᵀ x at ``x`` (of the problem the backend solved; NaN when not optimal).
        info: backend details: ``"backend"``, raw ``"solver_status"``, and whatever the caller adds
            (for example ``"rows"``: names of the rows involved in an infeasibility, ``"problem"``).
    """

    x: np.ndarray
    status: str
    iterations: int | None = None
    objective: float = math.nan
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when the solver found an optimal point."""
        return self.status == OPTIMAL


@dataclass(slots=True)
class QPProblem:
    """A QP in the form of this module, kept for inspection (for example after an infeasibility).

    ``C``/``l``/``u`` are the two-sided inequality rows, ``lb``/``ub`` the simple bounds and
    ``A_eq``/``b_eq`` the equality rows; absent parts are None.
    """

    H: np.ndarray
    g: np.ndarray
    C: np.ndarray | None = None
    u: np.ndarray | None = None
    l: np.ndarray | None = None
    lb: np.ndarray | None = None
    ub: np.ndarray | None = None
    A_eq: np.ndarray | None = None
    b_eq: np.ndarray | None = None

    @property
    def n(self) -> int:
        """Number of variables."""
        return int(self.g.shape[0])

    @classmethod
    def build(cls, H: Any, g: Any, C: Any = None, u: Any = None, l: Any = None, lb: Any = None,
              ub: Any = None, A_eq: Any = None, b_eq: Any = None) -> QPProblem:
        """Validate and normalise arrays into a problem (float64, shapes checked, l ≤ u, lb ≤ ub).

        Raises:
            ShapeError: an array has the wrong shape.
            InvalidInputError: NaN in the data, or a lower bound above its upper bound.
        """
        g = _vec(g, None, "QP gradient g", finite=True)
        n = g.shape[0]
        H = _mat(H, (n, n), "QP Hessian H", finite=True)
        if C is not None:
            C = _mat(C, (None, n), "QP inequality matrix C", finite=True)
            m = C.shape[0]
            u = np.full(m, _INF) if u is None else _vec(u, m, "QP inequality upper bound u")
            l = np.full(m, -_INF) if l is None else _vec(l, m, "QP inequality lower bound l")
            _check_order(l, u, "QP inequality rows")
        elif u is not None or l is not None:
            raise InvalidInputError("QP: bounds u/l given without an inequality matrix C")
        if lb is not None or ub is not None:
            lb = np.full(n, -_INF) if lb is None else _vec(lb, n, "QP lower bound lb")
            ub = np.full(n, _INF) if ub is None else _vec(ub, n, "QP upper bound ub")
            _check_order(lb, ub, "QP variable bounds")
        if A_eq is not None:
            A_eq = _mat(A_eq, (None, n), "QP equality matrix A_eq", finite=True)
            b_eq = _vec(b_eq, A_eq.shape[0], "QP equality right-hand side b_eq", finite=True)
        elif b_eq is not None:
            raise InvalidInputError("QP: b_eq given without an equality matrix A_eq")
        return cls(H, g, C, u, l, lb, ub, A_eq, b_eq)

    def objective(self, x: np.ndarray) -> float:
        """½ xᵀ H x + gᵀ x."""
        return float(0.5 * x @ self.H @ x + self.g @ x)


def fallback_x(n: int, lb: np.ndarray | None = None, ub: np.ndarray | None = None) -> np.ndarray:
    """The documented fallback of a failed solve: the point of ``[lb, ub]`` closest to zero.

    This is the zero vector when there are no bounds, when zero lies within them, or when the bounds
    contradict each other (lb > ub somewhere).
    """
    x = np.zeros(n)
    if lb is None and ub is None:
        return x
    lo = np.full(n, -_INF) if lb is None else lb
    hi = np.full(n, _INF) if ub is None else ub
    if np.any(lo > hi):
        return x
    return np.clip(x, lo, hi)


# ---------------------------------------------------------------------------------------------------
# Validation helpers (shape checks are cheap; finite checks only where NaN cannot be meaningful)
# ---------------------------------------------------------------------------------------------------
def _mat(value: Any, shape: tuple[int | None, int | None], what: str, finite: bool = False) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 2 or any(e is not None and e != r for e, r in zip(shape, arr.shape, strict=True)):
        raise ShapeError(what, tuple("any" if e is None else e for e in shape), arr.shape)
    if finite and arr.size and not math.isfinite(arr.sum()):
        raise InvalidInputError(f"{what}: contains NaN or inf")
    return arr


def _vec(value: Any, size: int | None, what: str, finite: bool = False) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0 and size is not None:
        arr = np.full(size, float(arr))
    if arr.ndim != 1 or (size is not None and arr.shape[0] != size):
        raise ShapeError(what, (size if size is not None else "n",), arr.shape)
    if finite and arr.size and not math.isfinite(arr.sum()):
        raise InvalidInputError(f"{what}: contains NaN or inf")
    return arr


def _check_order(lo: np.ndarray, hi: np.ndarray, what: str) -> None:
    """lo ≤ hi everywhere (one comparison, which also rejects NaN bounds)."""
    if (lo <= hi).all():
        return
    nan = np.flatnonzero(np.isnan(lo) | np.isnan(hi))
    if nan.size:
        raise InvalidInputError(f"{what}: NaN bound at row(s) {nan.tolist()}")
    bad = np.flatnonzero(lo > hi)
    i = int(bad[0])
    raise InvalidInputError(
        f"{what}: lower bound above upper bound at row {i} ({lo[i]!r} > {hi[i]!r}); "
        f"{bad.size} such row(s)")


def _size(value: int, what: str, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InvalidInputError(f"{what}: expected an integer >= {minimum}, received {value!r}")
    return int(value)


# ---------------------------------------------------------------------------------------------------
# Workspaces (fast path)
# ---------------------------------------------------------------------------------------------------
class QPWorkspace(ABC):
    """Solver state kept across control steps for problems of one fixed size.

    ``solve`` takes the same arrays as :meth:`Backend.solve`; shapes are checked (ShapeError).  ``C`` is
    required when ``n_in > 0`` and ``A_eq``/``b_eq`` when ``n_eq > 0``; ``u``/``l``/``lb``/``ub`` default
    to ±inf.  To switch a row off at one step, set its bounds to ±inf.  With ``check=True`` (default)
    the bounds are checked for NaN and lower > upper (InvalidInputError; one vector comparison);
    callers whose bounds are already validated (``LinearConstraints``) pass ``check=False``.  H, g and C
    are not scanned for NaN: a NaN result is reported as ``"failed"`` with the fallback x.
    """

    backend: str = ""

    def __init__(self, n: int, n_in: int, n_eq: int, box: bool) -> None:
        self.n, self.n_in, self.n_eq, self.box = n, n_in, n_eq, bool(box)
        self._H = np.zeros((n, n))
        self._g = np.zeros(n)

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(n={self.n}, n_in={self.n_in}, n_eq={self.n_eq}, "
                f"box={self.box})")

    @abstractmethod
    def solve(self, H: np.ndarray, g: np.ndarray, C: np.ndarray | None = None,
              u: np.ndarray | None = None, l: np.ndarray | None = None, lb: np.ndarray | None = None,
              ub: np.ndarray | None = None, A_eq: np.ndarray | None = None, b_eq: np.ndarray | None = None,
              *, check: bool = True) -> QPResult:
        """Solve the QP of this size, warm-started from the previous solve when the backend can."""

    def reset(self) -> None:  # noqa: B027 - optional hook
        """Forget the warm start (the next solve starts cold)."""

    def problem(self) -> QPProblem:
        """Copy of the data of the last solve, as a :class:`QPProblem`."""
        raise NotImplementedError

    # shared buffer filling --------------------------------------------------------------------------
    def _fill_cost(self, H: np.ndarray, g: np.ndarray) -> None:
        if np.shape(H) != self._H.shape:
            raise ShapeError("QP Hessian H", self._H.shape, np.shape(H))
        if np.shape(g) != self._g.shape:
            raise ShapeError("QP gradient g", self._g.shape, np.shape(g))
        self._H[...] = H
        self._g[...] = g


def _copy_into(dst: np.ndarray, src: Any, default: float, what: str) -> None:
    """Copy ``src`` into ``dst`` (``default`` when None; a scalar fills), raising ShapeError on a mismatch."""
    if src is None:
        dst.fill(default)
        return
    if type(src) is np.ndarray:
        if src.shape != dst.shape and src.ndim:
            raise ShapeError(what, dst.shape, src.shape)
    elif np.ndim(src) and np.shape(src) != dst.shape:
        raise ShapeError(what, dst.shape, np.shape(src))
    dst[...] = src
