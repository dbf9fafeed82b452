"""The paper's obstacle-avoidance controllers as pure array functions (Petrič et al., eq. 14-31).

No tasks and no robot: the inputs are the end-effector Jacobian ``J`` (m × n) and its commanded
velocity ``ẋ`` (m,), and per active obstacle i the 1 × n reduced Jacobian ``J_do,i = n_o^T J_o`` (14)
with its scalar avoidance velocity ``ẋ_o,i`` (15). ``damping=λ`` > 0 uses DLS inverses, 0 the
pseudo-inverse; null-space projectors are always exact (as in :mod:`taskqp.solvers.closed_form`).
``robust=VariableDamping(...)`` damps every singular value below ε, the scalar ``(J_do,i N)#`` of (17)
included (``tq.solve`` does by default); the cores append to ``report`` one dict per damped or truncated
term that costs part of its velocity: ``{"level": 0 | 1, "row": i or None, "sigma_min", "lost"}``.
Every controller returns ``q̇`` of shape (n,) and reduces to ``J# ẋ`` without obstacles.

For one obstacle, ``ex_solve`` equals ``nullspace_solve([J, J_do], ..., compensating=True)``,
``ap_solve`` the non-compensating one, and ``primary_solve`` is ``nullspace_solve([J_a, J_b], ...)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._checks import as_matrix, as_vector, positive
from ._jit import kernel
from .exceptions import InvalidInputError, ShapeError
from .solvers.closed_form import (
    LOST_TOLERANCE,
    RCOND,
    VariableDamping,
    _complement,
    _filter,
    _inverse,
    _matrix,
    _note,
    _nullspace,
    _ranked_svd,
    _robust,
    level_solve,
)

Array = NDArray[np.float64]

ALPHA_V_MIN_DISTANCE = 1e-3
"""α_v (16) clamps the distance to ``ALPHA_V_MIN_DISTANCE * d_m``, so α_v <= 10⁶ - 1 even at d <= 0."""

__all__ = [
    "ALPHA_V_MIN_DISTANCE",
    "alpha_h",
    "alpha_v",
    "ap_solve",
    "avoidance_velocity",
    "ex_solve",
    "obstacle_weights",
    "primary_solve",
    "smooth_solve",
]


# --------------------------------------------------------------------------- gains (15), (16), (18), (20)
def _scalar_or_array(x: Array) -> float | Array:
    return float(x) if x.ndim == 0 else x


def _distances(distance: ArrayLike, what: str = "distance") -> Array:
    d = np.asarray(distance, dtype=float)
    if not np.all(np.isfinite(d)):
        raise InvalidInputError(f"{what}: contains NaN or inf: {d}")
    return d


def alpha_h(distance: ArrayLike, d_m: float, d_i: float, printed: bool = False) -> float | Array:
    """Homogeneous-solution gain α_h eq. (18), corrected: 1 for d <= d_m, 0 for d >= d_i, and in between
    ``½(1 + cos(π (d - d_m)/(d_i - d_m)))`` (continuous, smooth). ``printed=True`` uses the printed
    ``½(1 - cos(...))`` in between (0 at d_m, 1 at d_i: discontinuous at both ends, see docs/equations.md).
    Accepts a scalar (returns a float) or an array of distances."""
    d = _distances(distance)
    d_m, d_i = positive(d_m, "d_m"), positive(d_i, "d_i")
    if not d_i > d_m:
        raise InvalidInputError(f"d_i: must be > d_m = {d_m}, received {d_i!r}")
    t = np.clip((d - d_m) / (d_i - d_m), 0.0, 1.0)
    if not printed:
        return _scalar_or_array(0.5 * (1.0 + np.cos(np.pi * t)))
    inside = 0.5 * (1.0 - np.cos(np.pi * t))
    return _scalar_or_array(np.where(d <= d_m, 1.0, np.where(d >= d_i, 0.0, inside)))


def alpha_v(distance: ArrayLike, d_m: float) -> float | Array:
    """Avoidance gain α_v eq. (16): ``(d_m/d)² - 1`` for d < d_m, else 0 (so 0 at d_m, continuous).

    Distances below ``ALPHA_V_MIN_DISTANCE * d_m``, penetration (d <= 0) included, are clamped to
    it: α_v stays finite (<= 10⁶ - 1) and keeps growing as the robot goes deeper."""
    d = _distances(distance)
    d_m = positive(d_m, "d_m")
    ratio = d_m / np.maximum(d, ALPHA_V_MIN_DISTANCE * d_m)
    return _scalar_or_array(np.where(d < d_m, ratio * ratio - 1.0, 0.0))


def avoidance_velocity(distance: ArrayLike, d_m: float, v_o: float) -> float | Array:
    """Desired critical-point velocity away from the obstacle ``ẋ_o = α_v v_o`` eq. (15)."""
    return _scalar_or_array(np.asarray(alpha_v(distance, d_m)) * positive(v_o, "v_o", allow_zero=True))


def obstacle_weights(distances: ArrayLike, d_i: float) -> Array:
    """Weights eq. (20) of the active obstacles' homogeneous solutions, ``w_i ∝ d_i - ‖d_o,i‖``, sum 1.

    An obstacle at or beyond d_i gets weight 0; when all are (nothing to weigh by), the weights are
    equal. ``distances`` has one entry per obstacle; an empty input gives an empty array."""
    d = as_vector(distances, None, "distances")
    slack = np.maximum(positive(d_i, "d_i") - d, 0.0)
    total = slack.sum()
    return slack / total if total > 0.0 else np.full(d.shape, 1.0 / max(d.size, 1))


# --------------------------------------------------------------------------- validation
def _task(J: ArrayLike, xdot: ArrayLike, what: str = "J") -> tuple[Array, Array]:
    J = _matrix(J, None, what)
    return J, as_vector(xdot, J.shape[0], f"xdot for {what}")


def _rows(J_a: ArrayLike, n: int, what: str) -> Array:
    """Stacked avoidance rows (k × n); a 1-D array is one row, an empty input is 0 × n."""
    return np.zeros((0, n)) if np.size(J_a) == 0 else _matrix(J_a, n, what)


def _obstacles(J_do_list: Sequence[ArrayLike], xdo_list: Sequence[ArrayLike] | ArrayLike, n: int
               ) -> tuple[Array, Array]:
    """One 1 × n row J_do,i and one scalar ẋ_o,i per obstacle, as a k × n matrix and a k vector."""
    k = len(J_do_list)
    try:  # rows given as (n,) or (1, n), velocities as scalars or 1-element arrays
        R = np.asarray(J_do_list, dtype=float).reshape(k, -1) if k else np.zeros((0, n))
        xo = np.asarray(xdo_list, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"J_do_list / xdo_list: expected k rows of length {n} and k scalars "
                                f"({exc})") from None
    if R.shape != (k, n):
        raise ShapeError("J_do_list", f"{k} rows of shape (1, {n}) or ({n},)", R.shape)
    return as_matrix(R, (k, n), "J_do_list"), as_vector(xo, k, "xdo_list")


def _gains(values: ArrayLike | None, k: int, what: str, default: float, upper: float | None = 1.0
           ) -> Array:
    """Per-row gains: None gives ``default``, a scalar is broadcast; finite, in [0, ``upper``]."""
    if values is None:
        return np.full(k, default)
    if np.ndim(values) == 0:
        values = np.full(k, values)
    g = as_vector(values, k, what)
    if np.any(g < 0) or (upper is not None and np.any(g > upper)):
        raise InvalidInputError(f"{what}: must lie in [0, {'inf' if upper is None else upper}], received {g}")
    return g


def _row_gains(R: Array, damping: float, robust: VariableDamping | None = None) -> tuple[Array, Array]:
    """``f(‖r_i‖)/‖r_i‖`` per row (f the robust filter), so that ``r_i# = r_i^T * gain_i``; 0 where
    ``‖r_i‖ <= RCOND ‖r_i‖`` (a zero row). Also the row norms ‖r_i‖."""
    norms = np.sqrt(np.einsum("ij,ij->i", R, R))
    gains = np.zeros_like(norms)
    keep = norms > 0.0
    gains[keep] = _filter(norms[keep], damping, robust) / norms[keep]
    return gains, norms


def _note_rows(report: list[dict[str, Any]] | None, norms: Array, wanted: Array,
               robust: VariableDamping | None) -> None:
    """Report the avoidance rows whose inverse is damped or zero (norm < ε, or 0) while they ask ``wanted``."""
    if report is None:
        return
    eps = robust.sigma_threshold if robust is not None else 0.0
    for i in np.flatnonzero(((norms < eps) | (norms == 0.0)) & (np.abs(wanted) > 1e-12)):
        report.append({"level": 1, "row": int(i), "sigma_min": float(norms[i]), "lost": float(abs(wanted[i]))})


def _end_effector(J: Array, xdot: Array, damping: float, robust: VariableDamping | None,
                  report: list[dict[str, Any]] | None) -> tuple[Array, Array]:
    """``J# ẋ`` and the exact projector ``N = I - J+ J`` (5), from one SVD."""
    U, s, Vt, r = _ranked_svd(J)
    _note(report, 0, U, s, r, xdot, robust)
    return _inverse(U, s, Vt, damping, r, robust) @ xdot, _complement(Vt[:r])


# --------------------------------------------------------------------------- controllers
def ex_solve(J: ArrayLike, xdot: ArrayLike, J_do_list: Sequence[ArrayLike],
             xdo_list: Sequence[ArrayLike] | ArrayLike, alpha_h: ArrayLike | None = None,
             weights: ArrayLike | None = None, damping: float = 0.0,
             robust: VariableDamping | None = None) -> Array:
    """Exact solution EX (17)-(20), with the commanded ẋ in both terms (erratum eq. (11))::

        q̇ = J# ẋ + Σ_i w_i α_h,i (J_do,i N)# (ẋ_o,i - J_do,i J# ẋ)

    ``alpha_h`` (one per obstacle, in [0, 1]) defaults to 1; ``weights`` (20) default to equal
    weights 1/k. ``(J_do,i N)#`` is a scalar division (section 4.2). With one obstacle, α_h = w = 1 and
    enough redundancy, ``J q̇ = ẋ`` and ``J_do q̇ = ẋ_o`` hold exactly."""
    J, xdot = _task(J, xdot)
    R, xo = _obstacles(J_do_list, xdo_list, J.shape[1])
    k = R.shape[0]
    a = _gains(alpha_h, k, "alpha_h", 1.0)
    w = _gains(weights, k, "weights", 1.0 / max(k, 1), upper=None)
    return ex_core(J, xdot, R, xo, a * w, positive(damping, "damping", allow_zero=True), _robust(robust))


def ex_core(J: Array, xdot: Array, R: Array, xo: Array, scale: Array, damping: float,
            robust: VariableDamping | None = None, report: list[dict[str, Any]] | None = None) -> Array:
    """EX (17)-(20) on validated arrays: R (k × n) the rows J_do,i, ``scale`` = w_i α_h,i (see ``ex_solve``);
    one compiled call."""
    f64 = np.float64
    eps, lam_max = (0.0, 0.0) if robust is None else (robust.sigma_threshold, robust.damping_max)
    diagnosis = np.empty((R.shape[0] + 1, 2))
    q, weak = _ex_compiled(np.ascontiguousarray(J, f64), np.ascontiguousarray(xdot, f64),
                           np.ascontiguousarray(R, f64), np.ascontiguousarray(xo, f64),
                           np.ascontiguousarray(scale, f64), float(damping), RCOND, eps, lam_max, LOST_TOLERANCE,
                           diagnosis)
    if report is not None and weak:
        for i, (sigma, lost) in enumerate(diagnosis.tolist()):
            if lost:
                report.append({"level": 0 if i == 0 else 1, "row": None if i == 0 else i - 1,
                               "sigma_min": sigma, "lost": lost})
    return q


@kernel(inline="always")
def _robust_gain(s: float, lam2: float, eps: float, lam_max: float) -> float:
    """σ/(σ² + λ² + λ(σ)²), λ(σ)² = λ_max² (1 − (σ/ε)²) below ε (``VariableDamping``; ε = 0: exact)."""
    d = s * s + lam2
    if s < eps:
        t = s / eps
        d += lam_max * lam_max * (1.0 - t * t)
    return s / d


@kernel
def _ex_compiled(J: Array, xdot: Array, R: Array, xo: Array, scale: Array, damping: float, rcond: float,
                 eps: float, lam_max: float, lost_tolerance: float, diagnosis: Array) -> tuple[Array, bool]:
    """EX (17)-(20) in one compiled call: J# and N = I − V_r V_rᵀ (5) from one SVD (rank: s > rcond ‖J‖_F, as
    ``_ginv``), then q̇ = J# ẋ + Σ_i scale_i (J_do,i N)# (ẋ_o,i − J_do,i J# ẋ) with the scalar
    (J_do,i N)# = (J_do,i N)ᵀ f(σ)/σ, σ = ‖J_do,i N‖, f the robust filter (``_robust_gain``; ε = 0: 1/σ), 0 where
    σ ≤ rcond ‖J_do,i‖. ``diagnosis`` (k + 1, 2): row 0 σ_min of J and the norm of ẋ along J's weak directions
    (truncated or σ < ε) when above ``lost_tolerance`` ‖ẋ‖, else 0; row 1 + i ‖J_do,i N‖ and
    |scale_i (ẋ_o,i − J_do,i J# ẋ)| when that row is weak, else 0. Returns q̇ and whether any entry is nonzero."""
    m, n = J.shape
    if m:
        U, s, Vt = np.linalg.svd(J, full_matrices=False)
    else:  # no end-effector rows: J# = 0, N = I
        U, s, Vt = np.zeros((0, 0)), np.zeros(0), np.zeros((0, n))
    fro = math.sqrt(np.sum(s * s))
    r = 0
    for i in range(s.shape[0]):
        if s[i] > rcond * fro:
            r += 1
    lam2 = damping * damping
    # q0 = V_r diag(f(s)) U_rᵀ ẋ
    c = np.zeros(r)
    weak = 0.0
    for i in range(s.shape[0]):
        t = 0.0
        for a in range(m):
            t += U[a, i] * xdot[a]
        if i >= r or s[i] < eps:
            weak += t * t
        if i < r:
            c[i] = t * _robust_gain(s[i], lam2, eps, lam_max)
    norm_x = 0.0
    for a in range(m):
        norm_x += xdot[a] * xdot[a]
    diagnosis[0, 0] = s[s.shape[0] - 1] if s.shape[0] else 0.0
    lost = math.sqrt(weak)
    diagnosis[0, 1] = lost if lost > lost_tolerance * math.sqrt(norm_x) + 1e-12 else 0.0
    any_weak = diagnosis[0, 1] > 0.0
    q = np.zeros(n)
    for j in range(n):
        for i in range(r):
            q[j] += Vt[i, j] * c[i]
    k = R.shape[0]
    if k == 0:
        return q, any_weak
    q0 = q.copy()
    rn = np.empty(n)
    for row in range(k):
        # rn = R_row N = R_row − (R_row V_r) V_rᵀ
        for j in range(n):
            rn[j] = R[row, j]
        for i in range(r):
            p = 0.0
            for j in range(n):
                p += R[row, j] * Vt[i, j]
            for j in range(n):
                rn[j] -= p * Vt[i, j]
        sq = 0.0
        ref = 0.0
        err = xo[row]
        for j in range(n):
            sq += rn[j] * rn[j]
            ref += R[row, j] * R[row, j]
            err -= R[row, j] * q0[j]
        sigma = math.sqrt(sq)
        wanted = scale[row] * err
        weak_row = not sq > rcond * rcond * ref or sigma < eps
        diagnosis[row + 1, 0] = sigma
        diagnosis[row + 1, 1] = abs(wanted) if weak_row and abs(wanted) > 1e-12 else 0.0
        any_weak = any_weak or diagnosis[row + 1, 1] > 0.0
        if not sq > rcond * rcond * ref:
            continue
        g = wanted * _robust_gain(sigma, lam2, eps, lam_max) / sigma
        for j in range(n):
            q[j] += rn[j] * g
    return q, any_weak


def ap_solve(J: ArrayLike, xdot: ArrayLike, J_do_list: Sequence[ArrayLike],
             xdo_list: Sequence[ArrayLike] | ArrayLike, damping: float = 0.0,
             alpha_h: ArrayLike | None = None, robust: VariableDamping | None = None) -> Array:
    """Approximate solution AP eq. (21)-(23): ``q̇ = J# ẋ + N Σ_i α_h,i J_do,i# ẋ_o,i``, N computed once.

    ``alpha_h`` (default 1) optionally scales each obstacle's term. The end-effector task stays exact;
    the critical-point velocity is in general smaller than ẋ_o (no compensation of J_do J# ẋ)."""
    J, xdot = _task(J, xdot)
    R, xo = _obstacles(J_do_list, xdo_list, J.shape[1])
    a = _gains(alpha_h, R.shape[0], "alpha_h", 1.0)
    return ap_core(J, xdot, R, xo, a, positive(damping, "damping", allow_zero=True), _robust(robust))


def ap_core(J: Array, xdot: Array, R: Array, xo: Array, alpha_h: Array, damping: float,
            robust: VariableDamping | None = None, report: list[dict[str, Any]] | None = None) -> Array:
    """AP eq. (21)-(23) on validated arrays (see ``ap_solve``); J_do,i# is the robust scalar inverse."""
    q0, N = _end_effector(J, xdot, damping, robust, report)
    if R.shape[0] == 0:
        return q0
    gain, norms = _row_gains(R, damping, robust)
    _note_rows(report, norms, alpha_h * xo, robust)
    return q0 + N @ (R.T @ (alpha_h * gain * xo))


def primary_solve(J_a: ArrayLike, xdot_a: ArrayLike, J_b: ArrayLike, xdot_b: ArrayLike,
                  damping: float = 0.0, compensating: bool = True, robust: VariableDamping | None = None,
                  report: list[dict[str, Any]] | None = None) -> Array:
    """Avoidance as the primary task eq. (24)-(25); ``J_a`` stacks the avoidance rows J_do (k × n, k >= 0).

    ``compensating=True``: ``J_a# ẋ_a + (J_b N_a)# (ẋ_b - J_b J_a# ẋ_a)`` (what a strict-hierarchy QP
    gives); ``False``: the printed (25) ``J_a# ẋ_a + N_a J_b# ẋ_b``. ``robust``/``report`` as in the module
    docstring (level 0 is the avoidance)."""
    J_b, xdot_b = _task(J_b, xdot_b, "J_b")
    J_a = _rows(J_a, J_b.shape[1], "J_a")
    xdot_a = as_vector(xdot_a, J_a.shape[0], "xdot_a")
    damping = positive(damping, "damping", allow_zero=True)
    return _nullspace([J_a, J_b], [xdot_a, xdot_b], damping, compensating, RCOND, _robust(robust), report)


def smooth_solve(J_a: ArrayLike, xdot_a: ArrayLike, alpha_h: ArrayLike, J_b: ArrayLike,
                 xdot_b: ArrayLike, damping: float = 0.0, scale_avoidance: bool = True,
                 robust: VariableDamping | None = None) -> Array:
    """Smooth transition between avoidance (primary) and end effector eq. (26)-(31), errata (27), (31)::

        q̇ = J_a# A ẋ_a + N'_a J_b# ẋ_b,   N'_a = I - J_a+ A J_a,   A = diag(α_h)

    one α_h in [0, 1] per avoidance row (a scalar is broadcast; with one row it is the paper's
    λ(x_a)). The printed (30) leaves ``J_a# ẋ_a`` unscaled; scaling it by α_h (``scale_avoidance``,
    the default) changes nothing on the paper's schedule, where ẋ_a = α_v v_o is nonzero only below
    d_m and there α_h = 1, but makes α_h = 0 give exactly the plain ``J_b# ẋ_b`` for any ẋ_a, and α_h = 1
    gives the strict primary form (25) (``primary_solve(..., compensating=False)``) for any λ.
    ``scale_avoidance=False`` is the printed (30). With ``robust``, J_a# and the J_a+ of N'_a are the
    robust inverse (N'_a = I − J_a+ A J_a is unbounded when A ≠ I and J_a is nearly singular)."""
    J_b, xdot_b = _task(J_b, xdot_b, "J_b")
    J_a = _rows(J_a, J_b.shape[1], "J_a")
    k = J_a.shape[0]
    xdot_a = as_vector(xdot_a, k, "xdot_a")
    a = _gains(alpha_h, k, "alpha_h", 1.0)
    return smooth_core(J_a, xdot_a, a, J_b, xdot_b, positive(damping, "damping", allow_zero=True), scale_avoidance,
                       _robust(robust))


def smooth_core(J_a: Array, xdot_a: Array, alpha_h: Array, J_b: Array, xdot_b: Array, damping: float,
                scale_avoidance: bool = True, robust: VariableDamping | None = None,
                report: list[dict[str, Any]] | None = None) -> Array:
    """The smooth transition eq. (26)-(31) on validated arrays (see ``smooth_solve``); report level 0 = J_a."""
    a = alpha_h
    qb = level_solve(J_b, xdot_b, damping, robust, report, level=1)
    if J_a.shape[0] == 0:
        return qb
    U, s, Vt, r = _ranked_svd(J_a)  # one SVD for J_a# (damped) and J_a+ (exact projector)
    x_a = a * xdot_a if scale_avoidance else xdot_a
    _note(report, 0, U, s, r, x_a - a * (J_a @ qb), robust)
    Ja_inv = _inverse(U, s, Vt, damping, r, robust)
    Ja_pinv = _inverse(U, s, Vt, 0.0, r, robust) if damping else Ja_inv
    return qb + Ja_inv @ x_a - Ja_pinv @ (a * (J_a @ qb))
