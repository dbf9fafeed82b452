"""The compiled normal equations of ``"dls"`` on a problem's row buffers, certified above the robust threshold.

One call forms the weighted Gram matrix of the rows written by ``Problem.write_task_rows`` (√w J, task units/s
per rad/s), proves by a Cholesky factorisation of Gram − ε² I that every singular value exceeds ε (where the
variable-damping inverse of ``closed_form.VariableDamping`` is the plain DLS inverse, so both give the same q̇),
and solves ``q̇ = Jᵀ(J Jᵀ + λ² I)⁻¹ ẋ`` with the rows weighted by √w, in the smaller dimension. The caller takes
the SVD path of ``closed_form.level_solve`` (which damps and reports the weak directions) when it returns
``UNCERTIFIED``.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import kernel
from ._small_linalg import cholesky_solve_in_place

SOLVED = 0  # q holds the DLS solution, every σ > ε
UNCERTIFIED = 1  # some σ ≤ ε (or the normal matrix is not positive definite): q undefined
NOT_FINITE = 2  # NaN or inf in the rows: q undefined


@kernel
def _factor(A: np.ndarray, shift: float, L: np.ndarray) -> bool:
    """L Lᵀ = A + shift I (lower triangle of A read); False when A + shift I is not positive definite."""
    k = A.shape[0]
    for j in range(k):
        d = A[j, j] + shift
        for c in range(j):
            d -= L[j, c] * L[j, c]
        if not d > 0.0:
            return False
        L[j, j] = math.sqrt(d)
        for i in range(j + 1, k):
            t = A[i, j]
            for c in range(j):
                t -= L[i, c] * L[j, c]
            L[i, j] = t / L[j, j]
    return True


@kernel
def weighted_dls(Jr: np.ndarray, vel: np.ndarray, w: np.ndarray, lam2: float, eps2: float, q: np.ndarray) -> int:
    """q = (√W J)ᵀ(√W J (√W J)ᵀ + λ² I)⁻¹ √W ẋ (``lam2`` = λ², ``eps2`` = ε²) when every singular value of √W J
    exceeds ε: SOLVED; UNCERTIFIED when one does not (ε = 0: only a positive definite normal matrix is asked
    for), NOT_FINITE on NaN or inf in the rows. Gram matrix JᵀWJ (n x n) when m ≥ n, else √W J Jᵀ √W (m x m)."""
    m, n = Jr.shape
    tall = m >= n
    k = n if tall else m
    s = np.empty(m)
    total = 0.0
    for r in range(m):
        s[r] = math.sqrt(w[r])
        total += s[r] + vel[r]
        for j in range(n):
            total += Jr[r, j]
    if not math.isfinite(total):
        return NOT_FINITE
    A = np.empty((k, k))
    b = np.empty(k)
    if tall:
        for i in range(n):
            t = 0.0
            for r in range(m):
                t += w[r] * Jr[r, i] * vel[r]
            b[i] = t
            for j in range(i + 1):
                t = 0.0
                for r in range(m):
                    t += w[r] * Jr[r, i] * Jr[r, j]
                A[i, j] = t
    else:
        for i in range(m):
            b[i] = s[i] * vel[i]
            for j in range(i + 1):
                t = 0.0
                for c in range(n):
                    t += Jr[i, c] * Jr[j, c]
                A[i, j] = s[i] * s[j] * t
    L = np.empty((k, k))
    if eps2 > 0.0 and not _factor(A, -eps2, L):  # the certificate: Gram − ε² I ≻ 0 ⇔ every σ > ε
        return UNCERTIFIED
    if not _factor(A, lam2, L):
        return UNCERTIFIED
    cholesky_solve_in_place(L, k, b)  # L y = b, then Lᵀ z = y (in b)
    if tall:
        for i in range(n):
            q[i] = b[i]
    else:
        for j in range(n):
            t = 0.0
            for r in range(m):
                t += s[r] * Jr[r, j] * b[r]
            q[j] = t
    return SOLVED
