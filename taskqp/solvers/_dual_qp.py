"""A dual active-set QP solver (Goldfarb–Idnani) for one strictly convex QP with general inequality rows and
bounds, in compiled scalar loops: the fused "wqp" step's solver when collision rows or bounds bind.

The problem is ``min ½ xᵀHx + fᵀx`` subject to ``lower ≤ G x ≤ upper`` (rows of G; ±inf sides are absent) and,
with ``has_box``, ``lb ≤ x ≤ ub``, H symmetric positive definite. Every side is a constraint ``n_jᵀx ≥ b_j``:

- j < n: ``x_j ≥ lb_j``; n ≤ j < 2n: ``−x_{j−n} ≥ −ub_{j−n}``;
- 2n ≤ j < 2n + m: ``G_r x ≥ lower_r``; 2n + m ≤ j < 2n + 2m: ``−G_r x ≥ −upper_r`` (r the row).

The method (D. Goldfarb and A. Idnani, "A numerically stable dual method for solving strictly convex quadratic
programs", Math. Programming 27, 1983) starts from the unconstrained minimiser x = −H⁻¹f, which is dual feasible,
and adds the most violated constraint p at a time: with the active normals N (linearly independent) and
H = L Lᵀ, V = L⁻¹N, it steps the primal point along z = H⁻¹(n_p − N r), r = (NᵀH⁻¹N)⁻¹NᵀH⁻¹n_p, and the dual
multipliers along (−r, 1), by the smaller of the full step (p becomes active) and the partial step at which an
active multiplier reaches 0 (that constraint is dropped). z = 0 with no multiplier to drop proves the problem
infeasible. Every iterate keeps the multipliers ≥ 0 and the active constraints tight, so the point returned
satisfies the KKT conditions: H x + f = Σ λ_j n_j, λ ≥ 0, λ_j (n_jᵀx − b_j) = 0, n_jᵀx ≥ b_j − tol. The factors
are formed again at each step from V (n ≤ a few dozen: O(n³) per step, no updating to go stale).
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import kernel
from ._small_linalg import cholesky_in_place, cholesky_solve_in_place

#: Result codes of :func:`dual_qp`.
DUAL_SOLVED = 0  # x is the minimiser; ``multipliers`` hold λ
DUAL_INFEASIBLE = -1  # no x satisfies every constraint (the last added one contradicts the active set)
DUAL_UNDECIDED = -2  # H not positive definite, a singular active set, or the iteration cap: no answer

#: A constraint counts as violated below −VIOLATION_TOL (1 + |b_j| + |n_jᵀx|).
VIOLATION_TOL = 1e-12
#: A new normal whose part outside the active normals' span (in the H⁻¹ metric) is below this fraction of its
#: length is treated as dependent on them (the primal step is zero).
DEPENDENCE_TOL = 1e-10


@kernel
def _bound(j: int, n: int, m: int, lb: np.ndarray, ub: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """b_j of constraint j (−inf: the side is absent)."""
    if j < n:
        return lb[j]
    if j < 2 * n:
        return -ub[j - n]
    r = j - 2 * n
    if r < m:
        return lower[r]
    return -upper[r - m]


@kernel
def _normal_dot(j: int, n: int, m: int, G: np.ndarray, v: np.ndarray) -> float:
    """n_jᵀ v."""
    if j < n:
        return v[j]
    if j < 2 * n:
        return -v[j - n]
    r = j - 2 * n
    sign = 1.0
    if r >= m:
        r -= m
        sign = -1.0
    s = 0.0
    for c in range(n):
        s += G[r, c] * v[c]
    return sign * s


@kernel
def _whitened_normal(j: int, n: int, m: int, G: np.ndarray, L: np.ndarray, out: np.ndarray) -> None:
    """out = L⁻¹ n_j (forward substitution with the lower Cholesky factor L of H)."""
    for c in range(n):
        out[c] = 0.0
    if j < n:
        out[j] = 1.0
    elif j < 2 * n:
        out[j - n] = -1.0
    else:
        r = j - 2 * n
        sign = 1.0
        if r >= m:
            r -= m
            sign = -1.0
        for c in range(n):
            out[c] = sign * G[r, c]
    for i in range(n):
        t = out[i]
        for k in range(i):
            t -= L[i, k] * out[k]
        out[i] = t / L[i, i]


@kernel
def dual_qp(H: np.ndarray, x: np.ndarray, G: np.ndarray, lower: np.ndarray, upper: np.ndarray, lb: np.ndarray,
            ub: np.ndarray, has_box: bool, multipliers: np.ndarray, max_iter: int) -> int:
    """Minimise ½xᵀHx + fᵀx subject to lower ≤ G x ≤ upper and (``has_box``) lb ≤ x ≤ ub, in place on x.

    On entry x must be the unconstrained minimiser −H⁻¹f (f itself is not needed). Returns DUAL_SOLVED (x the
    minimiser, ``multipliers`` (2n + 2m) the λ_j of the constraints in the module docstring's numbering),
    DUAL_INFEASIBLE or DUAL_UNDECIDED (after ``max_iter`` primal or dual steps, or on a factor that is not
    positive definite); x is then not a solution."""
    n = x.shape[0]
    m = G.shape[0]
    total = 2 * n + 2 * m
    first = 0 if has_box else 2 * n
    for j in range(total):
        multipliers[j] = 0.0
    scratch = np.empty(3 * n * n + 4 * n)  # one allocation: L, V, S (n x n), u, r, vp, w (n)
    L = scratch[:n * n].reshape((n, n))
    for i in range(n):
        for k in range(n):
            L[i, k] = H[i, k]
    if not cholesky_in_place(L, n):
        return DUAL_UNDECIDED
    active = np.empty(n, dtype=np.int64)  # at most n independent active normals
    V = scratch[n * n:2 * n * n].reshape((n, n))  # row i: L⁻¹ n_{active[i]}
    S = scratch[2 * n * n:3 * n * n].reshape((n, n))
    u = scratch[3 * n * n:3 * n * n + n]  # the active normals' multipliers
    r = scratch[3 * n * n + n:3 * n * n + 2 * n]
    vp = scratch[3 * n * n + 2 * n:3 * n * n + 3 * n]
    w = scratch[3 * n * n + 3 * n:]
    q = 0
    steps = 0
    while True:
        p, worst = -1, 0.0  # the most violated constraint
        for j in range(first, total):
            b = _bound(j, n, m, lb, ub, lower, upper)
            if not b > -math.inf:
                continue
            nx = _normal_dot(j, n, m, G, x)
            s = nx - b
            if s < -VIOLATION_TOL * (1.0 + abs(b) + abs(nx)) and s < worst:
                p, worst = j, s
        if p < 0:
            for i in range(q):
                multipliers[active[i]] = u[i]
            return DUAL_SOLVED
        _whitened_normal(p, n, m, G, L, vp)
        vp2 = 0.0
        for c in range(n):
            vp2 += vp[c] * vp[c]
        u_p = 0.0  # the multiplier of p while it is being added
        while True:
            steps += 1
            if steps > max_iter:
                return DUAL_UNDECIDED
            for a in range(q):  # S = V Vᵀ = Nᵀ H⁻¹ N of the active set, r = S⁻¹ V vp
                t = 0.0
                for c in range(n):
                    t += V[a, c] * vp[c]
                r[a] = t
                for b2 in range(a + 1):
                    s2 = 0.0
                    for c in range(n):
                        s2 += V[a, c] * V[b2, c]
                    S[a, b2] = s2
                    S[b2, a] = s2
            if q and not cholesky_in_place(S, q):
                return DUAL_UNDECIDED
            if q:
                cholesky_solve_in_place(S, q, r)
            d = 0.0  # w = vp − Vᵀ r: L⁻¹ times the part of n_p the active normals do not span; d = n_pᵀ z
            for c in range(n):
                t = vp[c]
                for a in range(q):
                    t -= V[a, c] * r[a]
                w[c] = t
                d += t * t
            t1, k = math.inf, -1  # partial step: the first active multiplier to reach 0
            for a in range(q):
                if r[a] > 0.0:
                    t = u[a] / r[a]
                    if t < t1:
                        t1, k = t, a
            dependent = not d > DEPENDENCE_TOL * DEPENDENCE_TOL * vp2
            t2 = math.inf
            if not dependent:
                s = _normal_dot(p, n, m, G, x) - _bound(p, n, m, lb, ub, lower, upper)
                t2 = max(-s, 0.0) / d
            if t1 == math.inf and t2 == math.inf:
                return DUAL_INFEASIBLE
            step = min(t1, t2)
            if not dependent:
                for i in range(n - 1, -1, -1):  # z = L⁻ᵀ w, written into w
                    t = w[i]
                    for c in range(i + 1, n):
                        t -= L[c, i] * w[c]
                    w[i] = t / L[i, i]
                for c in range(n):
                    x[c] += step * w[c]
            for a in range(q):
                u[a] -= step * r[a]
            u_p += step
            if not dependent and t2 <= t1:  # full step: p joins the active set
                if q == n:  # n independent normals are active already: round-off, no answer
                    return DUAL_UNDECIDED
                active[q] = p
                u[q] = u_p
                for c in range(n):
                    V[q, c] = vp[c]
                q += 1
                break
            for a in range(k, q - 1):  # partial step: drop constraint k, keep adding p
                active[a] = active[a + 1]
                u[a] = u[a + 1]
                for c in range(n):
                    V[a, c] = V[a + 1, c]
            q -= 1


__all__ = ["DEPENDENCE_TOL", "DUAL_INFEASIBLE", "DUAL_SOLVED", "DUAL_UNDECIDED", "VIOLATION_TOL", "dual_qp"]
