"""daqp called directly: one-shot ``daqp.solve`` and a ``daqp.Model`` workspace kept across control steps."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...exceptions import InvalidInputError, ShapeError
from .base import (
    _F64,
    _INF,
    DAQP_SETTINGS,
    FAILED,
    INFEASIBLE,
    OPTIMAL,
    QPProblem,
    QPResult,
    QPWorkspace,
    _copy_into,
    fallback_x,
)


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
