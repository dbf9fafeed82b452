"""Dense linear algebra on the small blocks of a control step (a few rows, up to a few dozen columns) in compiled
loops: products and the singular value decomposition.

From compiled code, ``A @ B`` and ``np.linalg.svd`` call BLAS and LAPACK, which for a 3 x 7 block cost more in
set-up (Fortran-order copies, workspace queries) than in arithmetic, and take seconds more to compile; the loops
here do the arithmetic only, on the leading blocks of the caller's buffers (no strided views, so every call site
shares one compiled specialisation). The
SVD is one-sided Jacobi (Hestenes): plane rotations orthogonalise the columns of B (or of Bᵀ when B is wide, so
that only min(m, n) columns rotate). Its singular values have small relative error (Demmel & Veselić, "Jacobi's
method is more accurate than QR", 1992), which the rank decisions of ``hqp`` rely on.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import kernel

#: Sweeps before giving up (a sweep visits every column pair; a few suffice at these sizes).
_MAX_SWEEPS = 60
_EPS = 2.220446049250313e-16


# -- products (on leading blocks, so that callers pass their buffers and never a strided view) -----------------
@kernel
def matmul(A: np.ndarray, B: np.ndarray, n: int) -> np.ndarray:
    """A B[:, :n]."""
    m, k = A.shape
    C = np.zeros((m, n))
    for i in range(m):
        for a in range(k):
            v = A[i, a]
            if v != 0.0:
                for j in range(n):
                    C[i, j] += v * B[a, j]
    return C


@kernel
def tmatvec(A: np.ndarray, x: np.ndarray, m: int) -> np.ndarray:
    """A[:m]ᵀ x[:m]."""
    k = A.shape[1]
    y = np.zeros(k)
    for i in range(m):
        v = x[i]
        for a in range(k):
            y[a] += A[i, a] * v
    return y


@kernel
def weighted_gram(A: np.ndarray, d: np.ndarray, m: int, shift: float) -> np.ndarray:
    """A[:m]ᵀ diag(d[:m]) A[:m] + shift I."""
    k = A.shape[1]
    N = np.zeros((k, k))
    for i in range(m):
        for a in range(k):
            v = A[i, a] * d[i]
            if v != 0.0:
                for b in range(k):
                    N[a, b] += v * A[i, b]
    for a in range(k):
        N[a, a] += shift
    return N


# -- Cholesky -------------------------------------------------------------------------------------------------
@kernel
def cholesky_in_place(A: np.ndarray, n: int) -> bool:
    """In place: the lower Cholesky factor of the leading n x n block of A; False when not positive definite."""
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= A[j, k] * A[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        A[j, j] = d
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= A[i, k] * A[j, k]
            A[i, j] = t / d
    return True


@kernel
def cholesky_solve_in_place(L: np.ndarray, n: int, b: np.ndarray) -> None:
    """b ← (L Lᵀ)⁻¹ b with L the lower factor of :func:`cholesky_in_place` (leading n x n block)."""
    for i in range(n):
        t = b[i]
        for k in range(i):
            t -= L[i, k] * b[k]
        b[i] = t / L[i, i]
    for i in range(n - 1, -1, -1):
        t = b[i]
        for k in range(i + 1, n):
            t -= L[k, i] * b[k]
        b[i] = t / L[i, i]


# -- SVD -------------------------------------------------------------------------------------------------------
@kernel
def _orthogonalize_columns(A: np.ndarray, V: np.ndarray, tol: float) -> bool:
    """Rotate the columns of A (and of V alongside) until every pair's cosine is at most ``tol``; columns shorter
    than eps·‖A‖_F are zero and left alone. False when the sweeps did not converge."""
    m, n = A.shape
    fro2 = 0.0
    for i in range(m):
        for j in range(n):
            fro2 += A[i, j] * A[i, j]
    negligible = _EPS * _EPS * fro2
    for _ in range(_MAX_SWEEPS):
        rotated = False
        for p in range(n - 1):
            for q in range(p + 1, n):
                alpha = 0.0
                beta = 0.0
                gamma = 0.0
                for i in range(m):
                    alpha += A[i, p] * A[i, p]
                    beta += A[i, q] * A[i, q]
                    gamma += A[i, p] * A[i, q]
                if (gamma == 0.0 or alpha <= negligible or beta <= negligible
                        or abs(gamma) <= tol * math.sqrt(alpha * beta)):
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                t = math.copysign(1.0, zeta) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                c = 1.0 / math.sqrt(1.0 + t * t)
                sn = c * t
                for i in range(m):
                    a_p, a_q = A[i, p], A[i, q]
                    A[i, p] = c * a_p - sn * a_q
                    A[i, q] = sn * a_p + c * a_q
                for i in range(V.shape[0]):
                    v_p, v_q = V[i, p], V[i, q]
                    V[i, p] = c * v_p - sn * v_q
                    V[i, q] = sn * v_p + c * v_q
        if not rotated:
            return True
    return False


@kernel
def _column_norms(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The column norms of A and the column order by decreasing norm (insertion sort, stable: a handful of
    columns)."""
    m, n = A.shape
    norms = np.empty(n)
    order = np.empty(n, dtype=np.int64)
    for j in range(n):
        total = 0.0
        for i in range(m):
            total += A[i, j] * A[i, j]
        norms[j] = math.sqrt(total)
        a = j
        while a > 0 and norms[order[a - 1]] < norms[j]:
            order[a] = order[a - 1]
            a -= 1
        order[a] = j
    return norms, order


@kernel
def _complete_rows(Vh: np.ndarray, k: int) -> None:
    """Fill rows k.. of Vh (n x n) so that all rows are orthonormal, given orthonormal rows 0..k−1: each time the
    unit vector with the largest part outside the rows so far, orthogonalised twice (Gram–Schmidt)."""
    n = Vh.shape[0]
    v = np.empty(n)
    for row in range(k, n):
        best, best_norm = 0, -1.0
        for e in range(n):  # the unit vector e farthest from the span: 1 − Σ Vh[r, e]²
            inside = 0.0
            for r in range(row):
                inside += Vh[r, e] * Vh[r, e]
            if 1.0 - inside > best_norm:
                best, best_norm = e, 1.0 - inside
        for i in range(n):
            v[i] = 1.0 if i == best else 0.0
        for _ in range(2):
            for r in range(row):
                d = 0.0
                for i in range(n):
                    d += Vh[r, i] * v[i]
                for i in range(n):
                    v[i] -= d * Vh[r, i]
        norm = 0.0
        for i in range(n):
            norm += v[i] * v[i]
        norm = math.sqrt(norm)
        for i in range(n):
            Vh[row, i] = v[i] / norm


@kernel
def _orthogonalize(A: np.ndarray, V: np.ndarray) -> None:
    """:func:`_orthogonalize_columns` to working precision (cosines ≤ eps); should the rounding of the pair sums
    keep that from converging, the sweeps go on to LAPACK's threshold (√m·eps, dgesvj) times 8."""
    if _orthogonalize_columns(A, V, _EPS):
        return
    if _orthogonalize_columns(A, V, 8.0 * _EPS * math.sqrt(A.shape[0])):
        return
    raise ArithmeticError("small_svd: the Jacobi rotations did not converge (non-finite entries?)")


@kernel
def small_svd(B: np.ndarray, U: np.ndarray, s: np.ndarray, Vh: np.ndarray) -> None:
    """B (m x n) = U diag(s) Vh[:k] with k = min(m, n), into the buffers: s (k,) descending, U (m x k) and Vh
    (n x n) with orthonormal columns and rows; rows k..n−1 of Vh (and the rows of zero singular values) span the
    null space of B. B must be finite (the callers check)."""
    m, n = B.shape
    if m >= n:  # rotate the n columns of B: B V = A, A's columns σ_j u_j
        A = B.copy()
        V = np.zeros((n, n))
        for j in range(n):
            V[j, j] = 1.0
        _orthogonalize(A, V)
        norms, order = _column_norms(A)
        for a in range(n):
            j = order[a]
            for i in range(n):
                Vh[a, i] = V[i, j]
            s[a] = norms[j]
            for i in range(m):
                U[i, a] = A[i, j] / norms[j] if norms[j] > 0.0 else 0.0
        return
    # wide: rotate the m columns of Bᵀ: Bᵀ W = P, so B = W Pᵀ with W orthogonal (m x m), P's columns σ_j v_j
    P = np.empty((n, m))
    for i in range(m):
        for j in range(n):
            P[j, i] = B[i, j]
    W = np.zeros((m, m))
    for j in range(m):
        W[j, j] = 1.0
    _orthogonalize(P, W)
    norms, order = _column_norms(P)
    fro = 0.0
    for j in range(m):
        fro += norms[j] * norms[j]
    tiny = _EPS * math.sqrt(fro)
    kept = np.int64(0)  # not the literal 0: numba would compile a second _complete_rows for it
    for a in range(m):
        j = order[a]
        s[a] = norms[j]
        for i in range(m):
            U[i, a] = W[i, j]
        if norms[j] > tiny:  # its right singular vector is P's column, normalised; the others are completed
            for i in range(n):
                Vh[kept, i] = P[i, j] / norms[j]
            kept += 1
    _complete_rows(Vh, kept)
