"""Compiled kernels of the QP methods: the "wqp" normal equations and the "hqp" levels, each one numba call
instead of dozens of numpy calls (the one implementation of both; ``weighted.py`` and ``hierarchy.py`` drive
them and call the QP solvers). Units follow the callers: task rows in task units/s, q̇ in rad/s.

The QP kernels first try the unconstrained minimiser (Cholesky): a strictly convex QP whose unconstrained
minimiser satisfies every row and bound has that point as its solution, so no solver call is needed. Only when
it violates a row or bound (or the data are not finite) do they hand the QP back to the caller.
"""

from __future__ import annotations

import math

import numpy as np
from numba import types

from .._jit import kernel
from ._small_linalg import cholesky_in_place, cholesky_solve_in_place, matmul, small_svd, tmatvec, weighted_gram

_WIDEN = 1e-12  # a bound not containing the current point (by solver tolerance) is widened to it
_SKIP_SVD = 1e-8  # last level: no SVD when λ² ≥ _SKIP_SVD ‖√W A‖²_F (truncation changes at most ~1e-7 relative)
#: Floor of λ² in the QP levels, relative to max(1, ‖√W A‖²_F): keeps each QP well enough conditioned for the
#: active-set solvers (daqp reports false infeasibility below ~1e-11).
MIN_QP_REGULARIZATION = 1e-10

#: Result codes of the QP kernels.
SOLVED = 0  # x holds the solution
NEED_QP = 1  # the caller must solve the QP left in the buffers
NOT_PD = -1  # the normal matrix is not positive definite (λ = 0 and rank-deficient rows)
NOT_FINITE = -2  # NaN or inf in the task rows

# indices into the integer state array ``meta`` of :func:`hqp_run`
M_R, M_XZERO, M_ZID, M_HARDOK, M_BOXPEND, M_RANK, M_NS, M_BOXZ, M_NREL, M_CLOSED, M_NQ = range(11)
META_SIZE = 11
#: path codes of the hqp levels (taskqp.solvers.hqp names them "closed_form", "qp", "fixed")
P_CLOSED, P_QP, P_FIXED = 0, 1, 2


# -- checks --------------------------------------------------------------------------------------------------
@kernel
def rows_finite(G: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> bool:
    """No NaN or inf in G and no NaN in the row bounds."""
    s = 0.0
    for i in range(G.shape[0]):
        for j in range(G.shape[1]):
            s += G[i, j]
        if lower[i] != lower[i] or upper[i] != upper[i]:
            return False
    return math.isfinite(s)


#: What :func:`box_state` finds.
BOX_NONE, BOX_OK, BOX_EMPTY = 0, 1, 2


@kernel
def box_state(lb: np.ndarray, ub: np.ndarray) -> int:
    """BOX_NONE when every bound is infinite, BOX_EMPTY when some lb > ub or a bound is NaN, else BOX_OK."""
    state = BOX_NONE
    for i in range(lb.shape[0]):
        if not lb[i] <= ub[i]:
            return BOX_EMPTY
        if lb[i] > -math.inf or ub[i] < math.inf:
            state = BOX_OK
    return state


# -- linear algebra --------------------------------------------------------------------------------------------
@kernel
def _cholesky_solve(H: np.ndarray, b: np.ndarray, x: np.ndarray) -> bool:
    """x = H⁻¹ b for symmetric positive definite H (n x n, leading block of the buffers); False otherwise."""
    n = b.shape[0]
    L = np.empty((n, n))
    for i in range(n):
        for j in range(i + 1):
            L[i, j] = H[i, j]
    if not cholesky_in_place(L, n):
        return False
    for i in range(n):
        x[i] = b[i]
    cholesky_solve_in_place(L, n, x)
    return True


@kernel
def _feasible(x: np.ndarray, lb: np.ndarray, ub: np.ndarray, has_box: bool, C: np.ndarray, lo: np.ndarray,
              hi: np.ndarray) -> bool:
    """lb ≤ x ≤ ub (when ``has_box``) and lo ≤ C x ≤ hi, exactly (no tolerance); False on NaN."""
    n = x.shape[0]
    if has_box:
        for i in range(n):
            if not (lb[i] <= x[i] <= ub[i]):
                return False
    for i in range(C.shape[0]):
        v = 0.0
        for j in range(n):
            v += C[i, j] * x[j]
        if not (lo[i] <= v <= hi[i]):
            return False
    return True


# -- "wqp" -----------------------------------------------------------------------------------------------------
@kernel
def wqp_solve(Jr: np.ndarray, vel: np.ndarray, w: np.ndarray, lam2: float, lb: np.ndarray, ub: np.ndarray,
              has_box: bool, G: np.ndarray, lower: np.ndarray, upper: np.ndarray, H: np.ndarray, f: np.ndarray,
              x: np.ndarray) -> int:
    """``H = Σ w JᵀJ + λ² I``, ``f = −Σ w Jᵀẋ`` (the QP ½xᵀHx + fᵀx of one weighted level), then the
    unconstrained minimiser x = −H⁻¹ f: SOLVED when it satisfies the bounds and rows, NEED_QP when not
    (H, f left for the solver), NOT_PD when H is not positive definite, NOT_FINITE on NaN or inf."""
    nv = H.shape[0]
    for a in range(nv):
        f[a] = 0.0
        for b in range(nv):
            H[a, b] = 0.0
    for r in range(Jr.shape[0]):
        wr = w[r]
        for a in range(nv):
            ja = Jr[r, a] * wr
            if ja != 0.0:
                f[a] -= ja * vel[r]
                for b in range(nv):
                    H[a, b] += ja * Jr[r, b]
    s = 0.0
    for a in range(nv):
        H[a, a] += lam2
        s += f[a]
        for b in range(nv):
            s += H[a, b]
    if not math.isfinite(s):
        return NOT_FINITE
    minus_f = np.empty(nv)
    for a in range(nv):
        minus_f[a] = -f[a]
    if not _cholesky_solve(H, minus_f, x):
        return NOT_PD
    if _feasible(x, lb, ub, has_box, G, lower, upper):
        return SOLVED
    return NEED_QP


@kernel
def feasible(x: np.ndarray, lb: np.ndarray, ub: np.ndarray, has_box: bool, C: np.ndarray, lo: np.ndarray,
             hi: np.ndarray) -> bool:
    """lb ≤ x ≤ ub (when ``has_box``) and lo ≤ C x ≤ hi exactly; False on NaN."""
    return _feasible(x, lb, ub, has_box, C, lo, hi)


@kernel
def residual_norms(Jr: np.ndarray, vel: np.ndarray, starts: np.ndarray, x: np.ndarray, out: np.ndarray) -> None:
    """out[k] = ‖J x − ẋ‖ over the rows starts[k]:starts[k+1] (unweighted)."""
    for k in range(out.shape[0]):
        s = 0.0
        for r in range(starts[k], starts[k + 1]):
            v = -vel[r]
            for j in range(x.shape[0]):
                v += Jr[r, j] * x[j]
            s += v * v
        out[k] = math.sqrt(s)


# -- "hqp" -----------------------------------------------------------------------------------------------------
@kernel
def hqp_run(Jr: np.ndarray, vel: np.ndarray, w: np.ndarray, starts: np.ndarray, lam2: float, rank_tol: float,
            lb: np.ndarray, ub: np.ndarray, has_hard: bool, has_box: bool, G: np.ndarray, lower: np.ndarray,
            upper: np.ndarray, Gi: np.ndarray, lower_i: np.ndarray, upper_i: np.ndarray, istarts: np.ndarray,
            RG: np.ndarray, Rlo: np.ndarray, Rhi: np.ndarray, x: np.ndarray, Z: np.ndarray, Vt: np.ndarray,
            meta: np.ndarray, paths: np.ndarray, ranks: np.ndarray, qH: np.ndarray, qg: np.ndarray, qC: np.ndarray,
            qlo: np.ndarray, qhi: np.ndarray, qlb: np.ndarray, qub: np.ndarray, k0: int, zs: np.ndarray) -> int:
    """The lexicographic hierarchy of ``taskqp.solvers.hqp.solve_hierarchy`` for levels of equality rows
    (rows starts[k]:starts[k+1], weighted by √w) and soft inequality rows (Gi rows istarts[k]:istarts[k+1],
    one slack each) under hard bounds and rows, from level ``k0``.

    ``k0 == 0`` starts afresh; ``k0 > 0`` resumes after the caller solved the QP of level k0 − 1 (``zs`` its
    solution in (z, s)). Returns the number of levels when done (x holds q̇), ``k`` when the QP of level k must
    be solved by the caller (its data in ``qH`` (nq x nq flat), ``qg``, ``qC`` (nS x nq flat), ``qlo``, ``qhi``,
    ``qlb``, ``qub``; sizes in ``meta``), or NOT_FINITE (NaN or inf in the rows). The inequality rows
    of the levels solved so far, relaxed by their optimal slack, are kept in RG / Rlo / Rhi for the levels
    below.
    """
    n = x.shape[0]
    K = starts.shape[0] - 1
    mh = G.shape[0]
    if k0 == 0:
        for i in range(n):
            x[i] = 0.0
        meta[M_R] = n
        meta[M_XZERO] = 1
        meta[M_ZID] = 1
        meta[M_HARDOK] = 0 if has_hard else 1
        meta[M_BOXPEND] = 1 if has_box else 0
        meta[M_NREL] = 0
        meta[M_CLOSED] = 0 if has_hard else 1
    else:  # finish level k0 - 1 with the solver's zs
        _hqp_accept(x, Z, Vt, meta, zs, k0 - 1 == K - 1)
        _hqp_relax(Gi, lower_i, upper_i, istarts[k0 - 1], istarts[k0], x, RG, Rlo, Rhi, meta)
    for k in range(k0, K):
        last = k == K - 1
        i0, i1 = istarts[k], istarts[k + 1]
        ns = i1 - i0
        r = meta[M_R]
        if r == 0:  # every direction is locked: x is fixed; keep this level's inequalities for the levels below
            _hqp_relax(Gi, lower_i, upper_i, i0, i1, x, RG, Rlo, Rhi, meta)
            paths[k] = P_FIXED
            ranks[k] = 0
            continue
        zid = meta[M_ZID] == 1
        x_zero = meta[M_XZERO] == 1
        r0, r1 = starts[k], starts[k + 1]
        mk = r1 - r0
        # the level's rows weighted by √w (W A) and what is left of their targets, rhs = W b − W A x
        WA = np.empty((mk, n))
        rhs = np.empty(mk)
        unit = np.empty(mk)
        fro2 = 0.0
        bb = 0.0
        for i in range(mk):
            sw = math.sqrt(w[r0 + i])
            for j in range(n):
                WA[i, j] = Jr[r0 + i, j] * sw
                fro2 += WA[i, j] * WA[i, j]
            rhs[i] = vel[r0 + i] * sw
            bb += rhs[i] * rhs[i]
            unit[i] = 1.0
            if not x_zero:
                t = 0.0
                for j in range(n):
                    t += WA[i, j] * x[j]
                rhs[i] -= t
        B = WA if zid else matmul(WA, Z, r)  # the rows in the free directions z (x = x + Z z)
        rank = 0
        truncated = True
        U = np.zeros((0, 0))
        s = np.zeros(0)
        V = np.zeros((0, 0))
        if mk:
            if not math.isfinite(fro2 + bb):
                return NOT_FINITE
            if last and lam2 > 0.0 and lam2 >= _SKIP_SVD * fro2:
                truncated = False
                rank = -1
            else:
                kk = min(mk, r)
                U = np.empty((mk, kk))
                s = np.empty(kk)
                V = np.empty((r, r))
                small_svd(B, U, s, V)
                tol = rank_tol * math.sqrt(fro2)
                for i in range(kk):
                    if s[i] > tol:
                        rank += 1
                for i in range(r):
                    for j in range(r):
                        Vt[i, j] = V[i, j]
        meta[M_RANK] = rank
        if meta[M_CLOSED] == 1 and ns == 0:
            # ---- closed form (no hard constraints and no inequalities at this level or above) ----------------
            if not truncated:
                N = weighted_gram(B, unit, mk, lam2)
                z = np.empty(r)
                if not _cholesky_solve(N, tmatvec(B, rhs, mk), z):  # λ² > 0 makes N positive definite; if
                    kk = min(mk, r)  # rounding says otherwise, the damped solution through the SVD of B
                    U = np.empty((mk, kk))
                    s = np.empty(kk)
                    V = np.empty((r, r))
                    small_svd(B, U, s, V)
                    z = _damped_solve(U, s, V, rhs, lam2, kk)
                _hqp_shift(x, Z, z, zid)
                meta[M_XZERO] = 0
            elif rank:
                _hqp_shift(x, Z, _damped_solve(U, s, V, rhs, lam2, rank), zid)
                meta[M_XZERO] = 0
                if not last:
                    _hqp_lock(Z, Vt, meta, rank)
                    r = meta[M_R]
                    if r:  # x ← x − Z Zᵀ x: x keeps no part in the directions still free
                        zx = tmatvec(Z, x, n)
                        for i in range(n):
                            t = 0.0
                            for j in range(r):
                                t += Z[i, j] * zx[j]
                            x[i] -= t
            paths[k] = P_CLOSED
            ranks[k] = rank
            continue
        # ---- QP level in (z, s) -------------------------------------------------------------------------------
        meta[M_CLOSED] = 0
        nq = r + ns
        qlam2 = max(lam2, MIN_QP_REGULARIZATION * max(1.0, fro2))
        gz = np.zeros(r)
        if not truncated:  # ‖B z − rhs‖² + λ² ‖z‖²
            Hz = weighted_gram(B, unit, mk, qlam2)
            Btr = tmatvec(B, rhs, mk)
            for i in range(r):
                gz[i] = -2.0 * Btr[i]
                for j in range(r):
                    Hz[i, j] *= 2.0
        elif rank:  # the rows truncated to their rank: ‖diag(s) V z − c‖², c = diag(s) Uᵀ rhs
            Utr = tmatvec(U, rhs, mk)
            d = np.empty(rank)
            cs = np.empty(rank)
            for a in range(rank):
                d[a] = 2.0 * s[a] * s[a]
                cs[a] = s[a] * Utr[a]
            Hz = weighted_gram(V, d, rank, 2.0 * qlam2)
            Vc = tmatvec(V, cs, rank)
            for i in range(r):
                gz[i] = -2.0 * Vc[i]
        else:
            Hz = np.zeros((r, r))
            for i in range(r):
                Hz[i, i] = 2.0 * qlam2
        if not x_zero:  # λ² ‖x + Z z‖²
            zx = x if zid else tmatvec(Z, x, n)
            for i in range(r):
                gz[i] += (2.0 * qlam2) * zx[i]
        if meta[M_BOXPEND] == 1 and not zid:  # the bounds become rows once x is parametrised
            meta[M_BOXPEND] = 0
        box_rows = has_box and meta[M_BOXPEND] == 0
        nb = n if box_rows else 0
        nrel = meta[M_NREL]
        nS = mh + nb + nrel
        hard_ok = meta[M_HARDOK] == 1
        C = np.empty((nS + ns, r))
        lo = np.empty(nS + ns)
        hi = np.empty(nS + ns)
        for i in range(nS + ns):
            # the stacked rows [G; I; relaxed rows above; this level's inequality rows] in x-space, through Z
            if i < mh:
                row, li, ui = G[i], lower[i], upper[i]
            elif i < mh + nb:
                row, li, ui = x, lb[i - mh], ub[i - mh]  # an identity row (``row`` unused)
            elif i < nS:
                row, li, ui = RG[i - mh - nb], Rlo[i - mh - nb], Rhi[i - mh - nb]
            else:
                row, li, ui = Gi[i0 + i - nS], lower_i[i0 + i - nS], upper_i[i0 + i - nS]
            identity = mh <= i < mh + nb
            v = 0.0
            for j in range(r):
                c = 0.0
                if identity:
                    c = (1.0 if i - mh == j else 0.0) if zid else Z[i - mh, j]
                elif zid:
                    c = row[j]
                else:
                    for a in range(n):
                        c += row[a] * Z[a, j]
                C[i, j] = c
            if not x_zero:
                if identity:
                    v = x[i - mh]
                else:
                    for a in range(n):
                        v += row[a] * x[a]
            lo[i] = li - v
            hi[i] = ui - v
            if hard_ok and i < nS:
                lo[i] = min(lo[i], -_WIDEN)
                hi[i] = max(hi[i], _WIDEN)
        boxz = has_box and meta[M_BOXPEND] == 1  # Z is the identity: the bounds stay simple bounds on z
        lbz = np.empty(r)
        ubz = np.empty(r)
        if boxz:
            for i in range(r):
                lbz[i] = lb[i] if x_zero else lb[i] - x[i]
                ubz[i] = ub[i] if x_zero else ub[i] - x[i]
                if hard_ok:
                    lbz[i] = min(lbz[i], -_WIDEN)
                    ubz[i] = max(ubz[i], _WIDEN)
        z = np.empty(r)
        minus_g = np.empty(r)
        for i in range(r):
            minus_g[i] = -gz[i]
        # slacks 0 at the unconstrained minimiser: no solver call
        if _cholesky_solve(Hz, minus_g, z) and _feasible(z, lbz, ubz, boxz, C, lo, hi):
            meta[M_HARDOK] = 1
            _hqp_accept(x, Z, Vt, meta, z, last)
            _hqp_relax(Gi, lower_i, upper_i, i0, i1, x, RG, Rlo, Rhi, meta)
            paths[k] = P_QP
            ranks[k] = rank
            continue
        # hand the QP in (z, s) to the caller: H = diag(Hz, 2 I), g = (gz, 0), rows [C_z, −I on the slacks]
        for i in range(nq):
            qg[i] = gz[i] if i < r else 0.0
            qlb[i] = lbz[i] if i < r else -math.inf
            qub[i] = ubz[i] if i < r else math.inf
            for j in range(nq):
                qH[i * nq + j] = Hz[i, j] if (i < r and j < r) else (2.0 if i == j else 0.0)
        for i in range(nS + ns):
            qlo[i] = lo[i]
            qhi[i] = hi[i]
            for j in range(nq):
                if j < r:
                    qC[i * nq + j] = C[i, j]
                else:
                    qC[i * nq + j] = -1.0 if i >= nS and j - r == i - nS else 0.0
        meta[M_NS] = nS + ns
        meta[M_NQ] = nq
        meta[M_BOXZ] = 1 if boxz else 0
        paths[k] = P_QP
        ranks[k] = rank
        return k
    return K


def hqp_run_argument_types() -> tuple[types.Type, ...]:
    """The argument types ``taskqp.solvers.hqp`` calls :func:`hqp_run` with (C-contiguous writable float64 and
    int64 arrays, float64 scalars, two flags, an int64 level): what a second process compiles ahead on a cold
    cache (taskqp/_jit.py); tests/test_parallel_compile.py checks that the library calls exactly this one."""
    f1, f2, i1 = types.float64[::1], types.float64[:, ::1], types.int64[::1]
    f, flag = types.float64, types.boolean
    return (f2, f1, f1, i1, f, f, f1, f1, flag, flag, f2, f1, f1, f2, f1, f1, i1,  # Jr .. istarts
            f2, f1, f1, f1, f2, f2, i1, i1, i1, f1, f1, f1, f1, f1, f1, f1,  # RG .. qub
            types.int64, f1)  # k0, zs


@kernel
def _hqp_relax(Gi: np.ndarray, lower_i: np.ndarray, upper_i: np.ndarray, i0: int, i1: int, x: np.ndarray,
               RG: np.ndarray, Rlo: np.ndarray, Rhi: np.ndarray, meta: np.ndarray) -> None:
    """Keep a solved level's inequality rows for the levels below, relaxed by their optimal slack:
    [min(lower, G x), max(upper, G x)]."""
    nrel = meta[M_NREL]
    for i in range(i0, i1):
        v = 0.0
        for a in range(x.shape[0]):
            v += Gi[i, a] * x[a]
            RG[nrel, a] = Gi[i, a]
        Rlo[nrel] = min(lower_i[i], v)
        Rhi[nrel] = max(upper_i[i], v)
        nrel += 1
    meta[M_NREL] = nrel


@kernel
def _hqp_shift(x: np.ndarray, Z: np.ndarray, z: np.ndarray, zid: bool) -> None:
    """x += Z z (Z the identity when ``zid``)."""
    r = z.shape[0]
    if zid:
        for i in range(r):
            x[i] += z[i]
        return
    for i in range(x.shape[0]):
        s = 0.0
        for j in range(r):
            s += Z[i, j] * z[j]
        x[i] += s


@kernel
def _hqp_lock(Z: np.ndarray, Vt: np.ndarray, meta: np.ndarray, rank: int) -> None:
    """Z ← Z V_n with V_n = Vt[rank:r, :r]ᵀ: lock the level's row space (Z the identity when meta says so)."""
    r = meta[M_R]
    n = Z.shape[0]
    free = r - rank
    Znew = np.empty((n, free))
    zid = meta[M_ZID] == 1
    for i in range(n):
        for j in range(free):
            if zid:
                Znew[i, j] = Vt[rank + j, i]
            else:
                t = 0.0
                for a in range(r):
                    t += Z[i, a] * Vt[rank + j, a]
                Znew[i, j] = t
    for i in range(n):
        for j in range(free):
            Z[i, j] = Znew[i, j]
    meta[M_R] = free
    meta[M_ZID] = 0


@kernel
def _damped_solve(U: np.ndarray, s: np.ndarray, V: np.ndarray, rhs: np.ndarray, lam2: float, rank: int
                  ) -> np.ndarray:
    """z = Σ_{a < rank} V[a] s_a (u_aᵀ rhs) / (s_a² + λ²): the damped least-squares solution from the SVD
    B = U diag(s) V (the leading ``rank`` singular triplets)."""
    Utr = tmatvec(U, rhs, U.shape[0])
    d = np.empty(rank)
    for a in range(rank):
        d[a] = s[a] * Utr[a] / (s[a] * s[a] + lam2)
    return tmatvec(V, d, rank)


@kernel
def _hqp_accept(x: np.ndarray, Z: np.ndarray, Vt: np.ndarray, meta: np.ndarray, zs: np.ndarray, last: bool) -> None:
    """After a level's QP: x += Z z, and lock the level's directions unless it is the last."""
    r = meta[M_R]
    _hqp_shift(x, Z, zs[:r], meta[M_ZID] == 1)
    meta[M_XZERO] = 0
    meta[M_HARDOK] = 1
    rank = meta[M_RANK]
    if not last and rank > 0:
        _hqp_lock(Z, Vt, meta, rank)
