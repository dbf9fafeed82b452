"""Registry of QP backends and the array-level QP interface of taskqp.

Every backend solves the same dense convex QP::

    minimise    ½ xᵀ H x + gᵀ x
    subject to  l ≤ C x ≤ u          (two-sided rows; ±inf switches a side off)
                lb ≤ x ≤ ub          (simple bounds; ±inf allowed)
                A_eq x = b_eq

Two ways to solve it:

* :meth:`Backend.solve` — the generic one-shot path through ``qpsolvers.solve_problem``; it works for
  every backend and is the reference the fast paths are tested against.  It validates and converts the
  data on every call: ≈ 55 µs for daqp on a 7-variable QP with 14 bounds and 20 rows (``daqp.solve``
  itself ≈ 7 µs, ``qpsolvers.solve_qp`` ≈ 16 µs), ≈ 1–2 ms for osqp/clarabel (sparse setup per call).
* :meth:`Backend.workspace` — a :class:`QPWorkspace` kept alive across control steps for a fixed problem
  size (n variables, fixed numbers of inequality and equality rows).  ``daqp`` and ``proxqp`` call the
  solver directly (``daqp.Model`` set up once then ``update``/``solve``, ≈ 8–9 µs on the problem above
  with ≈ 1 active-set iteration per step instead of ≈ 8.5 cold; ``proxsuite.proxqp.dense.QP``
  initialised once, warm-started from the previous result, preconditioner kept, ≈ 70–90 µs).  The other
  backends fall back to the generic path with the previous solution as initial guess.  A row that is
  inactive at a step is *relaxed* (its bound set to ±inf), never removed, so the size stays fixed.
* :meth:`Backend.solve_once` — the fastest stateless call (daqp: one ``daqp.solve``), used by the
  weighted and hierarchical solvers when no workspace is kept.

Statuses are ``"optimal"``, ``"infeasible"`` and ``"failed"``.  A result never holds NaN: when the solver
does not return an optimal point, ``x`` is the *fallback*: the point of the bound box ``[lb, ub]`` closest
to zero (the zero vector when there are no bounds or zero lies within them, which is the case for joint
velocity limits; the zero vector when the bounds themselves are contradictory).
"""

from __future__ import annotations

import importlib.util
import math
import warnings
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..exceptions import BackendNotInstalledError, InvalidInputError, ShapeError, UnknownNameError

__all__ = [
    "DEFAULT_BACKEND",
    "FAILED",
    "INFEASIBLE",
    "OPTIMAL",
    "Backend",
    "QPProblem",
    "QPResult",
    "QPWorkspace",
    "WorkspaceCache",
    "available_backends",
    "fallback_x",
    "get_backend",
]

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


# ---------------------------------------------------------------------------------------------------
# Registry
# ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class _Spec:
    name: str
    module: str  # import name of the solver package
    pip: str  # what to install when it is missing
    options: tuple[tuple[str, Any], ...]  # qpsolvers options for the generic path (tight tolerances)


_SPECS: dict[str, _Spec] = {
    "daqp": _Spec("daqp", "daqp", "pip install daqp  (a core dependency of taskqp: reinstall taskqp)", ()),
    "proxqp": _Spec("proxqp", "proxsuite",
                    "pip install proxsuite  (a core dependency of taskqp: reinstall taskqp)",
                    (("eps_abs", 1e-9), ("eps_rel", 0.0), ("check_duality_gap", True),
                     ("eps_duality_gap_abs", 1e-9), ("eps_duality_gap_rel", 0.0))),
    "osqp": _Spec("osqp", "osqp", "pip install osqp  (a core dependency of taskqp: reinstall taskqp)",
                  (("eps_abs", 1e-10), ("eps_rel", 1e-10), ("polishing", True), ("max_iter", 200000))),
    "clarabel": _Spec("clarabel", "clarabel",
                      "pip install clarabel  (a core dependency of taskqp: reinstall taskqp)",
                      (("tol_gap_abs", 1e-10), ("tol_gap_rel", 1e-10), ("tol_feas", 1e-10))),
    "quadprog": _Spec("quadprog", "quadprog", "pip install taskqp[quadprog]", ()),
}
# preference order of available_backends(): the direct paths first, then by measured speed
_ORDER = ("daqp", "proxqp", "quadprog", "clarabel", "osqp")
_BACKENDS: dict[str, Backend] = {}


def available_backends() -> list[str]:
    """Names of the known backends whose solver package is installed, in order of preference (daqp first)."""
    return [name for name in _ORDER if importlib.util.find_spec(_SPECS[name].module) is not None]


def get_backend(name: str | Backend | None = None) -> Backend:
    """The backend called ``name`` (``DEFAULT_BACKEND`` when None); a Backend is passed through.

    Raises:
        UnknownNameError: the name is not a known backend (the message lists the valid names).
        BackendNotInstalledError: the backend is known but its package is missing (names what to install).
    """
    if isinstance(name, Backend):
        return name
    if name is None:
        name = DEFAULT_BACKEND
    backend = _BACKENDS.get(name)  # type: ignore[arg-type]
    if backend is not None:
        return backend
    spec = _SPECS.get(name) if isinstance(name, str) else None
    if spec is None:
        raise UnknownNameError("backend", name, list(_SPECS))
    if importlib.util.find_spec(spec.module) is None:
        raise BackendNotInstalledError(
            f"QP backend {name!r} needs the Python package {spec.module!r}, which is not installed: "
            f"{spec.pip}")
    backend = Backend(spec)
    _BACKENDS[name] = backend
    return backend


# ---------------------------------------------------------------------------------------------------
# Backend: generic path through qpsolvers, factory of fast workspaces
# ---------------------------------------------------------------------------------------------------
class Backend:
    """One QP solver: :meth:`solve` (generic, through qpsolvers) and :meth:`workspace` (fast path)."""

    __slots__ = ("_options", "name", "package")

    def __init__(self, spec: _Spec) -> None:
        self.name: str = spec.name
        self.package: str = spec.module
        self._options: dict[str, Any] = dict(spec.options)

    def __repr__(self) -> str:
        return f"Backend({self.name!r})"

    def workspace(self, n: int, n_in: int = 0, n_eq: int = 0, box: bool = True) -> QPWorkspace:
        """A workspace for repeated solves of problems of one size.

        Args:
            n: number of variables.
            n_in: number of two-sided inequality rows ``l ≤ C x ≤ u`` (fixed; relax unused rows to ±inf).
            n_eq: number of equality rows.
            box: whether the problems have simple bounds ``lb ≤ x ≤ ub``.
        """
        n, n_in, n_eq = _size(n, "n", 1), _size(n_in, "n_in"), _size(n_eq, "n_eq")
        if self.name == "daqp":
            return DaqpWorkspace(n, n_in, n_eq, box)
        if self.name == "proxqp":
            return ProxqpWorkspace(n, n_in, n_eq, box)
        return GenericWorkspace(self, n, n_in, n_eq, box)

    def solve_once(self, H: np.ndarray, g: np.ndarray, C: np.ndarray | None = None,
                   u: np.ndarray | None = None, l: np.ndarray | None = None, lb: np.ndarray | None = None,
                   ub: np.ndarray | None = None, *, check: bool = True) -> QPResult:
        """One QP by the fastest direct path, without keeping state (no equality rows).

        daqp: one ``daqp.solve`` call on stacked bounds (≈ setup + solve in C, no workspace to allocate);
        proxqp and the others: a workspace made for this call.  Same arguments, checks and results as
        :meth:`QPWorkspace.solve`.
        """
        if self.name != "daqp":
            n = int(np.shape(g)[0])
            m = 0 if C is None else int(np.shape(C)[0])
            return self.workspace(n, m, 0, lb is not None or ub is not None).solve(
                H, g, C, u, l, lb, ub, check=check)
        return _daqp_once(H, g, C, u, l, lb, ub, check)

    def solve(self, H: Any, g: Any, C: Any = None, u: Any = None, l: Any = None, lb: Any = None,
              ub: Any = None, A_eq: Any = None, b_eq: Any = None, *, x0: np.ndarray | None = None
              ) -> QPResult:
        """Solve one QP through ``qpsolvers.solve_problem`` (the generic path).

        Args:
            H, g: cost ½ xᵀ H x + gᵀ x (H symmetric positive semidefinite).
            C, u, l: rows ``l ≤ C x ≤ u`` (u, l default to ±inf; rows infinite on both sides are dropped).
            lb, ub: bounds on x (±inf allowed).
            A_eq, b_eq: equality rows.
            x0: initial guess handed to the solver.

        Raises:
            ShapeError, InvalidInputError: malformed data, or a lower bound above its upper bound.
        """
        return self.solve_problem(QPProblem.build(H, g, C, u, l, lb, ub, A_eq, b_eq), x0=x0)

    def solve_problem(self, problem: QPProblem, *, x0: np.ndarray | None = None) -> QPResult:
        """Generic path on an already validated :class:`QPProblem`."""
        import qpsolvers

        n = problem.n
        G, h, lb, ub = _qpsolvers_inequalities(problem)
        qp = qpsolvers.Problem(problem.H, problem.g, G, h, problem.A_eq, problem.b_eq, lb, ub)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                sol = qpsolvers.solve_problem(qp, solver=self.name, initvals=x0, **self._options)
        except Exception as exc:  # solvers raise a zoo of errors on degenerate input: report, never crash
            return QPResult(fallback_x(n, problem.lb, problem.ub), _classify_failure(problem),
                            info={"backend": self.name, "solver_status": repr(exc), "path": "generic"})
        x = sol.x
        iterations = _generic_iterations(sol.extras)
        if sol.found and x is not None and np.isfinite(x).all():
            return QPResult(np.array(x, dtype=float), OPTIMAL, iterations, problem.objective(x),
                            {"backend": self.name, "solver_status": "solved", "path": "generic"})
        status = _generic_failure_status(self.name, sol.extras)
        if status is None:
            status = _classify_failure(problem)
        return QPResult(fallback_x(n, problem.lb, problem.ub), status, iterations,
                        info={"backend": self.name, "solver_status": _generic_status_text(sol.extras),
                              "path": "generic"})


def _daqp_once(H: Any, g: Any, C: Any, u: Any, l: Any, lb: Any, ub: Any, check: bool) -> QPResult:
    """``daqp.solve`` on [bounds; rows] stacked (the one-shot direct path)."""
    import daqp

    H = np.asarray(H, dtype=float)
    g = np.asarray(g, dtype=float)
    n = g.shape[0] if g.ndim == 1 else -1
    if g.ndim != 1 or H.shape != (n, n):
        raise ShapeError("QP Hessian H / gradient g", "(n, n) / (n,)", (H.shape, g.shape))
    if C is None:
        C = np.zeros((0, n))
        m = 0
    else:
        C = np.asarray(C, dtype=float)
        m = C.shape[0] if C.ndim == 2 else -1
        if C.ndim != 2 or C.shape[1] != n:
            raise ShapeError("QP inequality matrix C", ("m", n), C.shape)
    box = lb is not None or ub is not None
    nb = n if box else 0
    bu = np.empty(nb + m)
    bl = np.empty(nb + m)
    try:
        if box:
            bu[:nb] = _INF if ub is None else ub
            bl[:nb] = -_INF if lb is None else lb
        bu[nb:] = _INF if u is None else u
        bl[nb:] = -_INF if l is None else l
    except ValueError:
        raise ShapeError("QP bounds (lb, ub: n; l, u: rows of C)", (n, m),
                         tuple(np.shape(v) for v in (lb, ub, l, u))) from None
    if check and not (bl <= bu).all():
        bad = int(np.flatnonzero(~(bl <= bu))[0])
        raise InvalidInputError(f"QP: NaN bound or lower bound above upper bound at constraint {bad} "
                                f"(lower {float(bl[bad])}, upper {float(bu[bad])}; the bounds on x come "
                                f"first, then the rows)")
    x, fval, exitflag, info = daqp.solve(H, g, C, bu, bl, np.zeros(nb + m, dtype=np.intc), **DAQP_SETTINGS)
    if exitflag > 0 and math.isfinite(fval):
        return QPResult(x, OPTIMAL, info["iterations"], fval, {"backend": "daqp", "solver_status": exitflag})
    status = INFEASIBLE if exitflag == -1 else FAILED
    xf = fallback_x(n, bl[:nb], bu[:nb]) if box else np.zeros(n)
    return QPResult(xf, status, info["iterations"], math.nan, {"backend": "daqp", "solver_status": int(exitflag)})


def _size(value: int, what: str, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InvalidInputError(f"{what}: expected an integer >= {minimum}, received {value!r}")
    return int(value)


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


class DaqpWorkspace(QPWorkspace):
    """Direct daqp (``daqp.Model``): set up once, then ``update`` + ``solve`` (active set warm start).

    Layout handed to daqp: ``n`` simple bounds (when ``box``), then the ``n_in`` inequality rows, then
    the ``n_eq`` equality rows (sense 5).  ``H``, ``g`` and (without equality rows) ``C`` are handed to
    daqp without a copy when they are C-contiguous float64 arrays; the bounds are copied into
    preallocated buffers.  A non-optimal solve other than an infeasibility is retried once from a cold
    start; after any failure the next solve sets the model up afresh.  Lower bounds above upper bounds
    are detected (InvalidInputError) only when the solve fails, to keep the successful path short.
    """

    backend = "daqp"

    def __init__(self, n: int, n_in: int, n_eq: int, box: bool, **settings: float) -> None:
        super().__init__(n, n_in, n_eq, box)
        import daqp

        self._daqp = daqp
        nb = self._nb = n if box else 0
        m = nb + n_in + n_eq
        self._A = np.zeros((n_in + n_eq, n))
        self._Ain = self._A[:n_in]
        self._Aeq = self._A[n_in:]
        self._bu = np.full(m, _INF)
        self._bl = np.full(m, -_INF)
        self._bu_box, self._bl_box = self._bu[:nb], self._bl[:nb]
        self._bu_in, self._bl_in = self._bu[nb:nb + n_in], self._bl[nb:nb + n_in]
        self._bu_eq, self._bl_eq = self._bu[nb + n_in:], self._bl[nb + n_in:]
        self._sense0 = np.zeros(m, dtype=np.intc)
        self._sense0[nb + n_in:] = 5
        self._settings = {**DAQP_SETTINGS, **(settings or {})}
        self._model: Any = None
        self._Hs = (n, n)
        self._gs = (n,)
        self._Cs = (n_in, n)
        self._cur_A = self._A  # what daqp's A points to at the last solve

    def reset(self) -> None:
        """Drop the daqp model: the next solve sets it up from scratch (cold start)."""
        self._model = None

    def _setup(self) -> int:
        model = self._daqp.Model()
        if self._settings:
            model.settings = self._settings
        flag = model.setup(self._H, self._g, self._cur_A, self._bu, self._bl, self._sense0.copy())
        flag = flag[0] if isinstance(flag, tuple) else flag
        self._model = model
        return int(flag)

    def solve(self, H: np.ndarray, g: np.ndarray, C: np.ndarray | None = None,
              u: np.ndarray | None = None, l: np.ndarray | None = None, lb: np.ndarray | None = None,
              ub: np.ndarray | None = None, A_eq: np.ndarray | None = None, b_eq: np.ndarray | None = None,
              *, check: bool = True) -> QPResult:
        """Solve with daqp; see :class:`QPWorkspace`."""
        nd = np.ndarray
        if (type(H) is nd and type(g) is nd and type(C) is nd and type(u) is nd and type(l) is nd
                and type(lb) is nd and type(ub) is nd and A_eq is None and not self.n_eq and self._nb
                and H.shape == self._Hs and g.shape == self._gs and C.shape == self._Cs
                and u.shape == l.shape == self._bu_in.shape and lb.shape == ub.shape == self._gs
                and H.dtype == g.dtype == C.dtype == _F64):
            # fast path (the control loop): every array given with its exact shape
            self._take(H, g, C, u, l, lb, ub)
            if check and not (self._bl <= self._bu).all():
                self._raise_bounds()
            return self._run(True)
        H = np.asarray(H, dtype=float)
        g = np.asarray(g, dtype=float)
        if H.shape != self._Hs:
            raise ShapeError("QP Hessian H", self._Hs, H.shape)
        if g.shape != self._gs:
            raise ShapeError("QP gradient g", self._gs, g.shape)
        self._H, self._g = H, g
        if self._nb:
            if ub is None:
                self._bu_box.fill(_INF)
            else:
                _copy_into(self._bu_box, ub, _INF, "QP upper bound ub")
            if lb is None:
                self._bl_box.fill(-_INF)
            else:
                _copy_into(self._bl_box, lb, -_INF, "QP lower bound lb")
        elif lb is not None or ub is not None:
            raise InvalidInputError("this workspace was made with box=False: lb/ub not accepted")
        n_in = self.n_in
        if n_in:
            if C is None:
                raise ShapeError("QP inequality matrix C", self._Cs, None)
            if self.n_eq:
                _copy_into(self._Ain, C, 0.0, "QP inequality matrix C")
            else:
                C = np.asarray(C, dtype=float)
                if C.shape != self._Cs:
                    raise ShapeError("QP inequality matrix C", self._Cs, C.shape)
                self._cur_A = C
            if u is None:
                self._bu_in.fill(_INF)
            else:
                _copy_into(self._bu_in, u, _INF, "QP inequality upper bound u")
            if l is None:
                self._bl_in.fill(-_INF)
            else:
                _copy_into(self._bl_in, l, -_INF, "QP inequality lower bound l")
        elif C is not None and np.size(C):
            raise ShapeError("QP inequality matrix C", self._Cs, np.shape(C))
        if self.n_eq:
            if A_eq is None or b_eq is None:
                raise ShapeError("QP equality matrix A_eq", (self.n_eq, self.n), None)
            _copy_into(self._Aeq, A_eq, 0.0, "QP equality matrix A_eq")
            _copy_into(self._bu_eq, b_eq, 0.0, "QP equality right-hand side b_eq")
            self._bl_eq[...] = self._bu_eq
        if check and not (self._bl <= self._bu).all():
            self._raise_bounds()
        return self._run(True)

    def solve_optimum(self, H: np.ndarray, g: np.ndarray, C: np.ndarray, u: np.ndarray, l: np.ndarray,
                      lb: np.ndarray, ub: np.ndarray) -> np.ndarray | None:
        """The control-loop call of the cached solve plans: arrays of exactly this workspace's shapes (not
        checked), the warm-started optimum, or None when daqp reports anything else (the caller then takes the
        general path, which retries and says why)."""
        self._take(H, g, C, u, l, lb, ub)
        model, _ = self._load()
        if model is None:
            return None
        x, fval, exitflag, _ = model.solve()
        if exitflag > 0 and math.isfinite(fval):
            return x
        self._model = None  # never warm start from a failed state
        return None

    def _take(self, H: np.ndarray, g: np.ndarray, C: np.ndarray, u: np.ndarray, l: np.ndarray, lb: np.ndarray,
              ub: np.ndarray) -> None:
        """Hold H, g, C (daqp reads them in place) and copy the bounds into the preallocated buffers."""
        self._H, self._g, self._cur_A = H, g, C
        self._bu_box[...] = ub
        self._bl_box[...] = lb
        self._bu_in[...] = u
        self._bl_in[...] = l

    def _load(self) -> tuple[Any, int]:
        """(the daqp model holding the current data, set up on first use and updated after; its flag). The
        model is None when set-up or update failed (flag < 0)."""
        model = self._model
        if model is None:
            flag = self._setup()
        elif self._cur_A.shape[0]:
            flag = model.update(H=self._H, f=self._g, A=self._cur_A, bupper=self._bu, blower=self._bl)
        else:
            flag = model.update(H=self._H, f=self._g, bupper=self._bu, blower=self._bl)
        if flag < 0:
            self._model = None
            return None, flag
        return self._model, flag

    def _run(self, retry: bool) -> QPResult:
        fresh = self._model is None
        model, flag = self._load()
        if model is None:  # a failed update is retried once from a fresh set-up
            return self._run(False) if retry and not fresh else self._fail(flag, None)
        x, fval, exitflag, info = model.solve()
        if exitflag > 0 and math.isfinite(fval):
            return QPResult(x, OPTIMAL, info["iterations"], fval, {"backend": "daqp", "solver_status": exitflag})
        self._model = None  # never warm start from a failed state
        if exitflag != -1 and retry:
            return self._run(False)
        return self._fail(exitflag, info["iterations"])

    def _raise_bounds(self) -> None:
        bl, bu = self._bl, self._bu
        bad = np.flatnonzero(~(bl <= bu))
        if bad.size:
            i = int(bad[0])
            raise InvalidInputError(f"QP: NaN bound or lower bound above upper bound at constraint {i} "
                                    f"(lower {float(bl[i])}, upper {float(bu[i])}; the bounds on x come "
                                    f"first, then the rows)")

    def _fail(self, flag: int, iterations: int | None) -> QPResult:
        self._raise_bounds()
        nb = self._nb
        x = fallback_x(self.n, self._bl_box, self._bu_box) if nb else np.zeros(self.n)
        status = INFEASIBLE if flag == -1 else FAILED
        return QPResult(x, status, iterations, math.nan, {"backend": "daqp", "solver_status": int(flag)})

    def problem(self) -> QPProblem:
        """Copy of the data of the last solve (H, g, C as passed then; bounds as copied)."""
        nb, n_in = self._nb, self.n_in
        C = self._cur_A[:n_in].copy() if n_in else None
        return QPProblem(
            np.array(self._H), np.array(self._g), C,
            self._bu_in.copy() if n_in else None, self._bl_in.copy() if n_in else None,
            self._bl_box.copy() if nb else None, self._bu_box.copy() if nb else None,
            self._Aeq.copy() if self.n_eq else None, self._bu_eq.copy() if self.n_eq else None)


class ProxqpWorkspace(QPWorkspace):
    """Direct proxsuite (``proxqp.dense.QP``): ``init`` once, then ``update`` + ``solve``.

    ``initial_guess = WARM_START_WITH_PREVIOUS_RESULT`` is set *before* ``init`` (proxsuite 0.8.0
    segfaults when it is set between ``init`` and the first ``solve``), and updates keep the
    preconditioner of the first problem (``update_preconditioner=False``).  Tolerances: ``eps_abs``
    1e-9, ``eps_rel`` 0, duality gap checked at 1e-9.  After a failure the QP object is dropped and the
    next solve initialises a new one.
    """

    backend = "proxqp"

    def __init__(self, n: int, n_in: int, n_eq: int, box: bool, eps_abs: float = 1e-9,
                 max_iter: int = 10000) -> None:
        super().__init__(n, n_in, n_eq, box)
        from proxsuite import proxqp

        self._proxqp = proxqp
        self._eps_abs = eps_abs
        self._max_iter = max_iter
        # two-sided rows are handed to proxqp as one-sided pairs [C; −C] x ≤ [u; −l]: with two-sided
        # rows proxsuite 0.8.0 misses infeasibility (runs to max_iter) where the split form detects it
        self._C = np.zeros((2 * n_in, n)) if n_in else None
        self._u = np.full(2 * n_in, _INF) if n_in else None
        self._l = np.full(2 * n_in, -_INF) if n_in else None
        self._A = np.zeros((n_eq, n)) if n_eq else None
        self._b = np.zeros(n_eq) if n_eq else None
        self._lb = np.full(n, -_INF) if box else None
        self._ub = np.full(n, _INF) if box else None
        self._qp: Any = None
        self._solved = proxqp.QPSolverOutput.PROXQP_SOLVED
        self._infeasible = (proxqp.QPSolverOutput.PROXQP_PRIMAL_INFEASIBLE,
                            proxqp.QPSolverOutput.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE)

    def reset(self) -> None:
        """Drop the proxqp object: the next solve initialises it again (new preconditioner)."""
        self._qp = None

    def solve(self, H: np.ndarray, g: np.ndarray, C: np.ndarray | None = None,
              u: np.ndarray | None = None, l: np.ndarray | None = None, lb: np.ndarray | None = None,
              ub: np.ndarray | None = None, A_eq: np.ndarray | None = None, b_eq: np.ndarray | None = None,
              *, check: bool = True) -> QPResult:
        """Solve with proxqp; see :class:`QPWorkspace`."""
        self._fill_cost(H, g)
        if self._C is not None:
            if C is None:
                raise ShapeError("QP inequality matrix C", (self.n_in, self.n), None)
            m = self.n_in
            Cu, uu = self._C[:m], self._u[:m]  # type: ignore[index]
            _copy_into(Cu, C, 0.0, "QP inequality matrix C")
            np.negative(Cu, out=self._C[m:])
            _copy_into(uu, u, _INF, "QP inequality upper bound u")
            ul = self._u[m:]  # type: ignore[index]
            _copy_into(ul, l, -_INF, "QP inequality lower bound l")
            if check:
                _check_order(ul, uu, "QP inequality rows")
            np.negative(ul, out=ul)
        elif C is not None and np.size(C):
            raise ShapeError("QP inequality matrix C", (0, self.n), np.shape(C))
        if self._A is not None:
            if A_eq is None or b_eq is None:
                raise ShapeError("QP equality matrix A_eq", (self.n_eq, self.n), None)
            _copy_into(self._A, A_eq, 0.0, "QP equality matrix A_eq")
            _copy_into(self._b, b_eq, 0.0, "QP equality right-hand side b_eq")  # type: ignore[arg-type]
        if self._lb is not None:
            _copy_into(self._lb, lb, -_INF, "QP lower bound lb")
            _copy_into(self._ub, ub, _INF, "QP upper bound ub")  # type: ignore[arg-type]
            if check:
                _check_order(self._lb, self._ub, "QP variable bounds")  # type: ignore[arg-type]
        elif lb is not None or ub is not None:
            raise InvalidInputError("this workspace was made with box=False: lb/ub not accepted")
        return self._run(retry=True)

    def _new_qp(self) -> Any:
        proxqp = self._proxqp
        qp = proxqp.dense.QP(self.n, self.n_eq, 2 * self.n_in, self.box)
        s = qp.settings
        s.eps_abs = self._eps_abs
        s.eps_rel = 0.0
        s.check_duality_gap = True  # without it the objective can be off by ~1e-6 at eps_abs = 1e-9
        s.eps_duality_gap_abs = self._eps_abs
        s.eps_duality_gap_rel = 0.0
        s.max_iter = self._max_iter
        s.verbose = False
        s.compute_timings = False
        # BEFORE init: setting it between init() and the first solve() segfaults in proxsuite 0.8.0
        s.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        if self.box:
            qp.init(self._H, self._g, self._A, self._b, self._C, self._l, self._u, self._lb, self._ub)
        else:
            qp.init(self._H, self._g, self._A, self._b, self._C, self._l, self._u)
        return qp

    def _run(self, retry: bool) -> QPResult:
        qp = self._qp
        if qp is None:
            qp = self._qp = self._new_qp()
        elif self.box:
            qp.update(self._H, self._g, self._A, self._b, self._C, self._l, self._u, self._lb, self._ub,
                      update_preconditioner=False)
        else:
            qp.update(self._H, self._g, self._A, self._b, self._C, self._l, self._u,
                      update_preconditioner=False)
        qp.solve()
        res = qp.results
        status = res.info.status
        x = res.x
        if status == self._solved and math.isfinite(x.sum()):
            x = x.copy()  # results.x is a view into proxsuite's memory, overwritten by the next solve
            return QPResult(x, OPTIMAL, int(res.info.iter), float(0.5 * x @ self._H @ x + self._g @ x),
                            {"backend": "proxqp", "solver_status": str(status)})
        self._qp = None
        if status not in self._infeasible and retry:
            return self._run(False)
        return QPResult(fallback_x(self.n, self._lb, self._ub),
                        INFEASIBLE if status in self._infeasible else FAILED, int(res.info.iter),
                        math.nan, {"backend": "proxqp", "solver_status": str(status)})

    def problem(self) -> QPProblem:
        """Copy of the data of the last solve."""
        def c(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a.copy()
        m = self.n_in
        C = u = l = None
        if self._C is not None:
            C, u, l = self._C[:m].copy(), self._u[:m].copy(), -self._u[m:]  # type: ignore[index]
        return QPProblem(self._H.copy(), self._g.copy(), C, u, l, c(self._lb), c(self._ub), c(self._A),
                         c(self._b))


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


class WorkspaceCache:
    """Workspaces of one backend keyed by (slot, size): reuse across control steps when sizes repeat.

    ``get(slot, n, n_in, n_eq, box)`` returns the workspace last used for that slot when its size
    matches, else makes a new one (sizes may change when a level's rank changes; warm starts then
    restart).  Used by :func:`taskqp.solvers.hqp.solve_hierarchy`, one slot per level.
    """

    __slots__ = ("_slots", "backend")

    def __init__(self, backend: str | Backend | None = None) -> None:
        self.backend = get_backend(backend)
        self._slots: dict[Any, QPWorkspace] = {}

    def get(self, slot: Any, n: int, n_in: int = 0, n_eq: int = 0, box: bool = True) -> QPWorkspace:
        """The workspace of ``slot`` for this size (made on first use or when the size changed)."""
        ws = self._slots.get(slot)
        if ws is None or ws.n != n or ws.n_in != n_in or ws.n_eq != n_eq or ws.box != box:
            ws = self._slots[slot] = self.backend.workspace(n, n_in, n_eq, box)
        return ws

    def put(self, slot: Any, workspace: QPWorkspace) -> None:
        """Use ``workspace`` for ``slot`` (e.g. one the caller keeps)."""
        self._slots[slot] = workspace

    def clear(self) -> None:
        """Drop every workspace."""
        self._slots.clear()

