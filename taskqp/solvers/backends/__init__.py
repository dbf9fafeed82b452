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
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...exceptions import BackendNotInstalledError, UnknownNameError
from .base import (
    DAQP_SETTINGS,
    DEFAULT_BACKEND,
    FAILED,
    INFEASIBLE,
    OPTIMAL,
    QPProblem,
    QPResult,
    QPWorkspace,
    _size,
    fallback_x,
)
from .daqp import DaqpWorkspace, _daqp_once
from .generic import (
    GenericWorkspace,
    _classify_failure,
    _generic_failure_status,
    _generic_iterations,
    _generic_status_text,
    _qpsolvers_inequalities,
)
from .proxqp import ProxqpWorkspace

__all__ = [
    "DAQP_SETTINGS",
    "DEFAULT_BACKEND",
    "FAILED",
    "INFEASIBLE",
    "OPTIMAL",
    "Backend",
    "DaqpWorkspace",
    "GenericWorkspace",
    "ProxqpWorkspace",
    "QPProblem",
    "QPResult",
    "QPWorkspace",
    "WorkspaceCache",
    "available_backends",
    "fallback_x",
    "get_backend",
]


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
    backend = _BACKENDS.get(name)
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
