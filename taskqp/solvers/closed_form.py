"""Closed-form generalised inverses and task-priority solutions (Petrič et al., eq. 5-6, 25, 32-43).

Pure functions of numpy arrays: no robot and no task objects. Conventions:

- Every inverse comes from one thin SVD ``A = U diag(s) V^T`` as ``V diag(f(s)) U^T`` with
  ``f = 1/s`` (Moore-Penrose, singular values below a rank tolerance dropped) or
  ``f = s/(s² + λ²)`` (damped least squares). The standalone DLS inverses drop only round-off-level
  singular values (a tiny λ would amplify them to ~1/λ); the priority solvers use one rank
  tolerance per level, ``rcond * ‖J_k‖_F``, for the inverse and the projector alike.
- Null-space projectors are always the exact orthogonal projectors (built from the right singular
  vectors of the rank-truncated SVD), also when the task inverses are damped: damping regularises
  the task inverse, it does not change which motions disturb a higher-priority task.
- Singularity-robust inverses (``robust=VariableDamping(...)``, what ``tq.solve`` uses by default): a singular
  value σ below the threshold ε is damped with λ(σ)² = λ_max² (1 − (σ/ε)²) (the variable damping of Nakamura
  and Hanafusa, Chiaverini), applied per singular value so that directions with σ ≥ ε stay exact; ``None``
  keeps the exact forms of the paper. A ``report`` list, when given, receives one dict per level whose
  requested velocity lost a part to a damped or truncated direction.
- A 1-D Jacobian is read as one row.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._checks import as_matrix, as_vector, positive
from .._jit import kernel
from ..exceptions import InvalidInputError, ShapeError
from ._dls_kernel import SOLVED as DLS_SOLVED
from ._dls_kernel import weighted_dls

Array = NDArray[np.float64]

RCOND = 1e-10
"""Default relative rank tolerance of the pseudo-inverses (singular values <= RCOND * scale are 0)."""

_EPS = float(np.finfo(float).eps)

#: Part of a level's requested velocity (relative to its norm) lost to weak directions before it is reported.
LOST_TOLERANCE = 1e-6

__all__ = [
    "RCOND",
    "ROBUST",
    "VariableDamping",
    "adaptive_dls_pinv",
    "dls_pinv",
    "extended_solve",
    "level_solve",
    "nullspace_core",
    "nullspace_projector",
    "nullspace_solve",
    "pinv",
    "pwdls_core",
    "pwdls_inverse",
    "pwdls_solve",
    "smallest_singular_value",
    "task_mapping",
]


@dataclass(frozen=True)
class VariableDamping:
    """Singularity-robust inverse: each singular value σ < ε (``sigma_threshold``, units of J) is damped with
    ``λ(σ)² = λ_max² (1 − (σ/ε)²)`` (``damping_max`` λ_max), σ ≥ ε is inverted exactly (Nakamura-Hanafusa and
    Chiaverini's variable damping, per singular value). The gain σ/(σ² + λ(σ)²) is continuous at ε, 0 at σ = 0
    and, whenever λ_max ≥ ε, never above 1/ε: no inverse divides by a vanishing number."""

    sigma_threshold: float = 0.01
    damping_max: float = 0.05

    def __post_init__(self) -> None:
        positive(self.sigma_threshold, "VariableDamping.sigma_threshold")
        positive(self.damping_max, "VariableDamping.damping_max", allow_zero=True)


#: The default of ``tq.solve``: ε = 0.01 (m/rad for position rows), λ_max = 0.05, so |J# ẋ| ≤ 100 |ẋ| per level;
#: directions with σ ≥ 0.01 are exact (the paper's scenarios keep their outcomes), those below are damped hard
#: (σ = ε/2 keeps a gain of 2.6 instead of 200).
ROBUST = VariableDamping()


# --------------------------------------------------------------------------- kernels (no validation)
def _svd(A: Array) -> tuple[Array, Array, Array]:
    """Thin SVD; one row (the reduced operational space of eq. 14) in closed form, without LAPACK."""
    m, n = A.shape
    if A.size == 0:
        return np.zeros((m, 0)), np.zeros(0), np.zeros((0, n))
    if m == 1:
        s = float(np.sqrt(A[0] @ A[0]))
        return np.ones((1, 1)), np.array([s]), (A / s if s > 0.0 else A)
    return np.linalg.svd(A, full_matrices=False)


def _rank(s: Array, rcond: float, scale: float | None = None) -> int:
    """Number of singular values above ``rcond * scale`` (scale: the largest singular value)."""
    if s.size == 0:
        return 0
    return int(np.count_nonzero(s > rcond * (s[0] if scale is None else scale)))


def _rcond(damping: float, shape: tuple[int, ...]) -> float:
    """RCOND for a pseudo-inverse; for a DLS inverse round-off level (numpy's matrix_rank tolerance)."""
    return RCOND if damping == 0.0 else max(shape, default=1) * _EPS


def _filter(s: Array, damping: float, robust: VariableDamping | None) -> Array:
    """``σ/(σ² + λ² + λ(σ)²)`` per singular value (λ(σ) the variable damping of ``robust``, 0 when None)."""
    denominator = s * s + damping * damping
    if robust is not None:
        ratio = s / robust.sigma_threshold
        denominator = denominator + robust.damping_max ** 2 * np.maximum(1.0 - ratio * ratio, 0.0)
    return s / denominator


def _inverse(U: Array, s: Array, Vt: Array, damping: float, r: int, robust: VariableDamping | None = None
             ) -> Array:
    """``V_r diag(f(s_r)) U_r^T``: pseudo-inverse for λ = 0, DLS inverse otherwise, robust when ``robust``."""
    return (Vt[:r].T * _filter(s[:r], damping, robust)) @ U[:, :r].T


def _weak_part(U: Array, s: Array, r: int, x: Array, robust: VariableDamping | None) -> float:
    """Norm of the part of ``x`` along the left singular directions that are truncated (index >= r) or damped
    (σ < ε): the velocity the inverse cannot deliver in full (m/s, rad/s: the units of x)."""
    weak = np.arange(s.size) >= r
    if robust is not None:
        weak |= s < robust.sigma_threshold
    if not weak.any():
        return 0.0
    return float(np.linalg.norm(U[:, weak].T @ x))


def _note(report: list[dict[str, Any]] | None, level: int, U: Array, s: Array, r: int, x: Array,
          robust: VariableDamping | None) -> None:
    """Append ``{"level", "sigma_min", "lost"}`` to ``report`` when a weak direction costs part of ``x``."""
    if report is None or s.size == 0:
        return
    lost = _weak_part(U, s, r, x, robust)
    if lost > LOST_TOLERANCE * float(np.linalg.norm(x)) + 1e-12:
        report.append({"level": level, "sigma_min": float(s[-1]), "lost": lost})


@kernel
def _certified_dls(J: Array, x: Array, lam2: float, eps2: float, q: Array) -> bool:
    """When every singular value of J exceeds ε (``eps2`` = ε²), write the DLS solution ``J^T (J J^T + λ² I)^-1 x``
    into ``q`` and return True; else return False (q undefined): ``_dls_kernel.weighted_dls`` with every row
    weight 1 (a Cholesky certificate of Gram − ε² I, then the Cholesky solve of Gram + λ² I; no SVD). Above ε the
    robust inverse is this DLS exactly."""
    return weighted_dls(J, x, np.ones(J.shape[0]), lam2, eps2, q) == DLS_SOLVED


def level_solve(J: Array, x: Array, damping: float = 0.0, robust: VariableDamping | None = ROBUST,
                report: list[dict[str, Any]] | None = None, level: int = 0) -> Array:
    """``J# x`` for one validated level: robust inverse, rank at ``RCOND ‖J‖_F`` (m x n, m may exceed n).

    Well-conditioned levels (every σ > ε) take the compiled normal equations of ``_certified_dls``; the others
    the SVD, with the report of their weak directions."""
    if robust is not None and J.size:
        q = np.empty(J.shape[1])
        if _certified_dls(np.ascontiguousarray(J, dtype=np.float64), np.ascontiguousarray(x, dtype=np.float64),
                          damping * damping, robust.sigma_threshold ** 2, q):
            return q
    U, s, Vt, r = _ranked_svd(J)
    _note(report, level, U, s, r, x, robust)
    return _inverse(U, s, Vt, damping, r, robust) @ x


def _ranked_svd(A: Array, rcond: float = RCOND, scale: float | None = None
                ) -> tuple[Array, Array, Array, int]:
    """Thin SVD and the rank: singular values <= ``rcond * scale`` (default ``‖A‖_F``) count as zero."""
    U, s, Vt = _svd(A)
    return U, s, Vt, _rank(s, rcond, float(np.sqrt(s @ s)) if scale is None else scale)


def _ginv(A: Array, damping: float = 0.0, rcond: float = RCOND, scale: float | None = None
          ) -> tuple[Array, Array]:
    """``A#`` (DLS for λ > 0, else pseudo-inverse) and the row-space basis ``V_r^T`` from one SVD.

    Rank as in :func:`_ranked_svd`; ``V_r V_r^T`` is the exact projector ``A+ A``.
    """
    U, s, Vt, r = _ranked_svd(A, rcond, scale)
    return _inverse(U, s, Vt, damping, r), Vt[:r]


def _complement(V: Array) -> Array:
    """``I - V^T V``: the projector onto the orthogonal complement of the orthonormal rows of V (5)."""
    N = -(V.T @ V)
    N.flat[:: N.shape[0] + 1] += 1.0
    return N


def _nullspace(Js: Sequence[Array], xs: Sequence[Array], damping: float, compensating: bool,
               rcond: float, robust: VariableDamping | None = None,
               report: list[dict[str, Any]] | None = None) -> Array:
    """Recursive strict-priority solution; see :func:`nullspace_solve` (inputs already validated)."""
    n = Js[0].shape[1]
    q = np.zeros(n)
    N: Array | None = None  # projector onto the null space of the levels so far (None = identity)
    last = len(Js) - 1
    for k, (J, x) in enumerate(zip(Js, xs, strict=True)):
        scale = float(np.linalg.norm(J))  # rank decisions relative to J_k, not to the projected J_k N
        if compensating or N is None:
            U, s, Vt = _svd(J if N is None else J @ N)
            r = _rank(s, rcond, scale)
            # rows of (J_k N)+ re-projected into range(N): round-off cannot leak into higher levels
            V = Vt[:r] if N is None else Vt[:r] @ N
            residual = x - J @ q
            _note(report, k, U, s, r, residual, robust)
            q += _inverse(U, s, V, damping, r, robust) @ residual
        else:  # the printed (25): N_{k-1} J_k# ẋ_k, no compensation of the levels above
            U, s, Vt = _svd(J)
            r = _rank(s, rcond, scale)
            _note(report, k, U, s, r, x, robust)
            q += N @ (_inverse(U, s, Vt, damping, r, robust) @ x)
            if k < last:
                V = _ginv(J @ N, 0.0, rcond, scale)[1] @ N
        if k < last and V.shape[0]:
            N = _complement(V) if N is None else N - V.T @ V  # N_k = N_{k-1} - (J_k N)+ (J_k N)
    return q


def _pwdls(J_E: Array, p: Array, damping: float, form: str, robust: VariableDamping | None = None,
           report: list[dict[str, Any]] | None = None, x: Array | None = None) -> Array:
    """PWDLS inverse (38); see :func:`pwdls_inverse` (inputs already validated)."""
    if form == "m":
        M = J_E @ J_E.T
        M[np.diag_indices_from(M)] += damping * damping * p
        try:
            X = np.linalg.solve(M, J_E)  # M symmetric: J_E^T M^-1 = (M^-1 J_E)^T
        except np.linalg.LinAlgError:
            raise InvalidInputError("pwdls form='m': J_E J_E^T + λ² P is singular; use form='n' "
                                    "or damping > 0") from None
        return _finite(X.T, "pwdls form='m' inverse")
    w = 1.0 / np.sqrt(p)  # W^(1/2), W = P^-1
    U, s, Vt = _svd(J_E * w[:, None])
    r = _rank(s, _rcond(damping, J_E.shape))
    if x is not None:
        _note(report, 0, U, s, r, w * x, robust)
    return _inverse(U, s, Vt, damping, r, robust) * w


def nullspace_core(Js: Sequence[Array], xs: Sequence[Array], damping: float, compensating: bool,
                   robust: VariableDamping | None = None, report: list[dict[str, Any]] | None = None) -> Array:
    """:func:`nullspace_solve` on validated arrays (rank at ``RCOND``), with ``robust`` and ``report``."""
    return _nullspace(Js, xs, damping, compensating, RCOND, robust, report)


def pwdls_core(J_E: Array, p_rows: Array, damping: float, x_E: Array, robust: VariableDamping | None = None,
               report: list[dict[str, Any]] | None = None) -> Array:
    """``q̇ = J_E# ẋ_E`` of (37)-(39) (form "n") on validated arrays, with ``robust`` and ``report``."""
    return _pwdls(J_E, p_rows, damping, "n", robust, report, x_E) @ x_E


# --------------------------------------------------------------------------- validation
def _matrix(J: ArrayLike, n: int | None, what: str) -> Array:
    """``J`` as a finite 2-D float array with ``n`` columns (any when None); 1-D = one row."""
    try:
        arr = np.asarray(J, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{what}: cannot be read as numbers ({exc})") from None
    return as_matrix(arr[None] if arr.ndim == 1 else arr, (None, n), what)


def _damping(damping: float) -> float:
    return positive(damping, "damping", allow_zero=True)


def _finite(A: Array, what: str) -> Array:
    if not np.all(np.isfinite(A)):
        raise InvalidInputError(f"{what}: the result is not finite (ill-conditioned input)")
    return A


def _jacobians(jacobians: Sequence[ArrayLike]) -> list[Array]:
    """Validated per-level Jacobians with a common column count (at least one level)."""
    if len(jacobians) == 0:
        raise InvalidInputError("jacobians: at least one task level is needed")
    Js: list[Array] = []
    for k, J in enumerate(jacobians):
        Js.append(_matrix(J, Js[0].shape[1] if Js else None, f"jacobians[{k}]"))
    return Js


def _levels(jacobians: Sequence[ArrayLike], velocities: Sequence[ArrayLike]
            ) -> tuple[list[Array], list[Array]]:
    """Validated per-level Jacobians and task velocities."""
    if len(jacobians) != len(velocities):
        raise ShapeError("velocities", f"{len(jacobians)} levels (one per Jacobian)",
                         f"{len(velocities)} levels")
    Js = _jacobians(jacobians)
    xs = [as_vector(x, J.shape[0], f"velocities[{k}]")
          for k, (J, x) in enumerate(zip(Js, velocities, strict=True))]
    return Js, xs


def _priority_rows(priorities: Sequence[float] | ArrayLike, Js: Sequence[Array]) -> Array:
    """One priority factor p_i > 0 per level, repeated over that level's rows (diagonal of P)."""
    p = as_vector(priorities, len(Js), "priorities")
    if np.any(p <= 0):
        raise InvalidInputError(f"priorities: must be > 0, received {p}")
    return np.repeat(p, [J.shape[0] for J in Js])


def _robust(robust: VariableDamping | None) -> VariableDamping | None:
    if robust is not None and not isinstance(robust, VariableDamping):
        raise InvalidInputError(f"robust: expected a VariableDamping or None, received {type(robust).__name__}")
    return robust


def _form(form: str) -> str:
    if form not in ("n", "m"):
        raise InvalidInputError(f"form: expected 'n' or 'm', received {form!r}")
    return form


# --------------------------------------------------------------------------- public API
def pinv(J: ArrayLike, rcond: float = RCOND) -> Array:
    """Moore-Penrose pseudo-inverse ``J+`` eq. (6) by SVD; singular values <= ``rcond * σ_max`` are zero."""
    J = _matrix(J, None, "J")
    U, s, Vt = _svd(J)
    return _inverse(U, s, Vt, 0.0, _rank(s, positive(rcond, "rcond", allow_zero=True)))


def dls_pinv(J: ArrayLike, damping: float) -> Array:
    """Damped least-squares inverse ``J^T (J J^T + λ² I)^-1 = V diag(σ/(σ²+λ²)) U^T``; λ = 0 gives pinv."""
    J = _matrix(J, None, "J")
    damping = _damping(damping)
    U, s, Vt = _svd(J)
    return _inverse(U, s, Vt, damping, _rank(s, _rcond(damping, J.shape)))


def adaptive_dls_pinv(J: ArrayLike, damping_max: float, sigma_threshold: float) -> Array:
    """DLS inverse whose damping acts only near a singularity (Nakamura, Maciejewski).

    ``λ² = (1 - (σ_min/ε)²) λ_max²`` when ``σ_min < ε``, else 0 (plain pseudo-inverse), with
    ε = ``sigma_threshold`` and λ_max = ``damping_max``; one SVD gives σ_min and the inverse.
    """
    J = _matrix(J, None, "J")
    lam_max = positive(damping_max, "damping_max", allow_zero=True)
    eps = positive(sigma_threshold, "sigma_threshold")
    U, s, Vt = _svd(J)
    s_min = float(s[-1]) if s.size else 0.0
    damping = lam_max * float(np.sqrt(1.0 - (s_min / eps) ** 2)) if s_min < eps else 0.0
    return _inverse(U, s, Vt, damping, _rank(s, _rcond(damping, J.shape)))


def smallest_singular_value(J: ArrayLike) -> float:
    """The smallest of the min(m, n) singular values of ``J`` (0 for an empty matrix)."""
    s = np.linalg.svd(_matrix(J, None, "J"), compute_uv=False)
    return float(s[-1]) if s.size else 0.0


def nullspace_projector(J: ArrayLike, J_pinv: ArrayLike | None = None) -> Array:
    """Null-space projector ``N = I - J# J`` eq. (5); ``J#`` defaults to the pseudo-inverse (6)."""
    J = _matrix(J, None, "J")
    m, n = J.shape
    Jinv = pinv(J) if J_pinv is None else _matrix(J_pinv, m, "J_pinv")
    if Jinv.shape != (n, m):
        raise ShapeError("J_pinv", (n, m), Jinv.shape)
    return np.eye(n) - Jinv @ J


def nullspace_solve(jacobians: Sequence[ArrayLike], velocities: Sequence[ArrayLike],
                    damping: float = 0.0, compensating: bool = True, rcond: float = RCOND,
                    robust: VariableDamping | None = None) -> Array:
    """Strict task priority over k levels, first level highest (5), eq. (11), (25) generalised.

    Compensating (exact, the minimum-norm lexicographic solution for λ = 0)::

        q̇_1 = J_1# ẋ_1,   q̇_k = q̇_{k-1} + (J_k N_{k-1})# (ẋ_k - J_k q̇_{k-1})

    Non-compensating (the printed (25)): ``q̇ = Σ_k N_{k-1} J_k# ẋ_k``. ``N_k`` is the exact projector
    onto the null space of ``[J_1; ...; J_k]``, updated as ``N_k = N_{k-1} - (J_k N_{k-1})+ (J_k N_{k-1})``
    from the SVD that also gives ``(J_k N_{k-1})#``. ``J#`` is the DLS inverse when ``damping`` > 0,
    else the pseudo-inverse; singular values <= ``rcond * ‖J_k‖_F`` count as zero, so rank-deficient
    levels and rows dependent on higher levels are handled. ``robust`` adds the variable damping of
    :class:`VariableDamping` to every level's inverse (None: the exact forms).
    """
    Js, xs = _levels(jacobians, velocities)
    return _nullspace(Js, xs, _damping(damping), compensating, positive(rcond, "rcond", allow_zero=True),
                      _robust(robust))


def extended_solve(jacobians: Sequence[ArrayLike], velocities: Sequence[ArrayLike],
                   damping: float = 0.0, robust: VariableDamping | None = None) -> Array:
    """Extended-Jacobian solution eq. (32)-(35): ``q̇ = J_E# ẋ_E`` with the stacked ``J_E``, ``ẋ_E``
    (``robust``: variable damping, see :class:`VariableDamping`)."""
    Js, xs = _levels(jacobians, velocities)
    if robust is None:
        return dls_pinv(np.vstack(Js), damping) @ np.concatenate(xs)
    return level_solve(np.vstack(Js), np.concatenate(xs), _damping(damping), _robust(robust))


def pwdls_inverse(J_E: ArrayLike, p_rows: ArrayLike, damping: float, form: str = "n") -> Array:
    """Priority-weighted DLS inverse eq. (37)-(39), ``P = diag(p_rows)``, all p > 0.

    ``form="m"``: the printed ``J_E^T (J_E J_E^T + λ² P)^-1`` (m_t × m_t solve; near singular when
    m_t > n and λ is tiny). ``form="n"``: the equal ``(J_E^T W J_E + λ² I)^-1 J_E^T W``, W = P^-1,
    computed stably as ``dls_pinv(W^½ J_E, λ) W^½`` (for λ = 0 the weighted pseudo-inverse).
    """
    J_E = _matrix(J_E, None, "J_E")
    p = as_vector(p_rows, J_E.shape[0], "p_rows")
    if np.any(p <= 0):
        raise InvalidInputError(f"p_rows: priority factors must be > 0, received {p}")
    return _pwdls(J_E, p, _damping(damping), _form(form))


def pwdls_solve(jacobians: Sequence[ArrayLike], velocities: Sequence[ArrayLike],
                priorities: Sequence[float] | ArrayLike, damping: float, form: str = "n",
                robust: VariableDamping | None = None) -> Array:
    """PWDLS eq. (37)-(39): ``q̇ = J_E# ẋ_E``, one priority factor p_i per level (smaller = more important).

    It minimises ``λ² ‖q̇‖² + Σ_i (1/p_i) ‖ẋ_i - J_i q̇‖²`` (the corrected eq. (40)). ``robust`` (form "n"
    only) adds the variable damping of :class:`VariableDamping` to the weighted inverse.
    """
    Js, xs = _levels(jacobians, velocities)
    p = _priority_rows(priorities, Js)
    return _pwdls(np.vstack(Js), p, _damping(damping), _form(form), _robust(robust)) @ np.concatenate(xs)


def task_mapping(jacobians: Sequence[ArrayLike], priorities: Sequence[float] | ArrayLike,
                 damping: float, form: str = "n") -> tuple[Array, list[list[Array]]]:
    """Task-space mapping eq. (42)-(43): ``A = J_E J_E#`` (PWDLS inverse) and its blocks ``A[i][j] = A_ij``.

    ``A_ij`` maps the commanded velocity of task j to the achieved velocity of task i; the blocks are
    views into ``A``. A is not symmetric when the p_i differ.
    """
    Js = _jacobians(jacobians)
    J_E = np.vstack(Js)
    A = J_E @ _pwdls(J_E, _priority_rows(priorities, Js), _damping(damping), _form(form))
    spans = list(pairwise(np.cumsum([0] + [J.shape[0] for J in Js])))
    blocks = [[A[a:b, c:d] for c, d in spans] for a, b in spans]
    return A, blocks
