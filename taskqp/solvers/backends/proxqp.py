"""proxsuite's dense proxqp called directly: a QP object initialised once and warm-started every step."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...exceptions import InvalidInputError, ShapeError
from .base import (
    _INF,
    FAILED,
    INFEASIBLE,
    OPTIMAL,
    QPProblem,
    QPResult,
    QPWorkspace,
    _check_order,
    _copy_into,
    fallback_x,
)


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
