"""Camera-to-robot-base calibration: the rigid transform that best maps point pairs (section 4.5, ref. [40]).

In the paper's experiment a person puts a hand where the robot's tool is, at least four times; each time the
hand is measured in the depth camera's frame and the tool in the robot base frame. The camera-to-base transform
is the least-squares rigid fit of the two point sets (Arun, Huang & Blostein 1987; Horn 1987; Umeyama 1991):
with the centroids c̄, b̄ and the cross-covariance H = Σ (c_i − c̄)(b_i − b̄)^T = U S V^T,

    R = V diag(1, 1, det(V U^T)) U^T,     t = b̄ − R c̄,

so that b ≈ R c + t. The ``det`` factor turns the reflection that the plain SVD solution gives for noisy or
coplanar points into the nearest proper rotation (Umeyama's correction).

Units: points in m, the residual in m (root mean square of ‖R c_i + t − b_i‖).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from .._checks import as_matrix, positive
from ..exceptions import InvalidInputError, ShapeError

__all__ = ["MIN_PAIRS", "as_rotation_translation", "fit_rigid_transform", "transform_points"]

#: The paper records "at least four pairs of points"; three is the mathematical minimum, four gives a residual.
MIN_PAIRS = 4


def _points(value: ArrayLike, what: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{what}: cannot be read as numbers ({exc})") from None
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ShapeError(f"{what} (one 3-D point per row, m)", "(N, 3)", arr.shape)
    if not np.all(np.isfinite(arr)):
        bad = sorted({int(i) for i in np.flatnonzero(~np.all(np.isfinite(arr), axis=1))})
        raise InvalidInputError(f"{what}: rows {bad} contain NaN or inf; remove those pairs before fitting")
    return as_matrix(arr, (None, 3), what)


def _check_spread(centred: np.ndarray, what: str, min_spread: float) -> None:
    """Reject point sets that do not fix a rotation: all points (nearly) on one line, or coincident."""
    s = np.linalg.svd(centred, compute_uv=False)
    rms_second_axis = s[1] / np.sqrt(centred.shape[0])  # m, spread across the best-fitting line
    if s[0] == 0.0 or rms_second_axis < min_spread or s[1] < 1e-9 * s[0]:
        raise InvalidInputError(
            f"{what}: the points are (nearly) collinear or coincident (spread across their line "
            f"{rms_second_axis:.2e} m < {min_spread:g} m): a rigid fit needs at least 3 non-collinear points; "
            "record the pairs at positions that span a plane or a volume")


def fit_rigid_transform(camera_points: ArrayLike, base_points: ArrayLike,
                        min_spread: float = 1e-3) -> tuple[pin.SE3, float]:
    """Least-squares rigid transform T (camera → base) with ``base ≈ T * camera`` from N ≥ 4 point pairs.

    ``camera_points`` (N, 3) m: the points measured in the camera frame; ``base_points`` (N, 3) m: the same
    physical points in the robot base frame, row i paired with row i. ``min_spread`` (m): smallest RMS spread of
    either set across its best-fitting line (below it the rotation about that line is not determined).

    Returns ``(T, rms)``: ``T`` a ``pinocchio.SE3`` (``T.rotation`` R, ``T.translation`` t, so that
    ``T.act(p_camera)`` is the point in the base frame), ``rms`` the root-mean-square residual
    ‖R c_i + t − b_i‖ in m (a measure of the measurement noise; large values point at a swapped pair).

    Raises ``ShapeError`` for arrays that are not (N, 3) or differ in N, ``InvalidInputError`` for NaN/inf,
    fewer than ``MIN_PAIRS`` pairs, or (nearly) collinear points.
    """
    C = _points(camera_points, "fit_rigid_transform: camera_points")
    B = _points(base_points, "fit_rigid_transform: base_points")
    if C.shape != B.shape:
        raise ShapeError("fit_rigid_transform: base_points (one per camera point)", C.shape, B.shape)
    n = C.shape[0]
    if n < MIN_PAIRS:
        raise InvalidInputError(f"fit_rigid_transform: received {n} point pair(s), need at least {MIN_PAIRS} "
                                "(3 fix the transform, the 4th checks it)")
    min_spread = positive(min_spread, "fit_rigid_transform: min_spread", allow_zero=True)
    c_mean, b_mean = C.mean(axis=0), B.mean(axis=0)
    Cc, Bc = C - c_mean, B - b_mean
    _check_spread(Cc, "fit_rigid_transform: camera_points", min_spread)
    _check_spread(Bc, "fit_rigid_transform: base_points", min_spread)
    H = Cc.T @ Bc
    U, _, Vt = np.linalg.svd(H)
    V = Vt.T
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(V @ U.T))) or 1.0])
    R = V @ D @ U.T
    t = b_mean - R @ c_mean
    residual = C @ R.T + t - B
    rms = float(np.sqrt(np.mean(np.einsum("ij,ij->i", residual, residual))))
    return pin.SE3(R, t), rms


def transform_points(transform: pin.SE3 | np.ndarray | tuple[np.ndarray, np.ndarray], points: ArrayLike
                     ) -> np.ndarray:
    """Apply a rigid transform (``pin.SE3``, a 4 x 4 matrix or ``(R, t)``) to (N, 3) points (m); NaN rows stay NaN."""
    R, t = as_rotation_translation(transform)
    P = np.asarray(points, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ShapeError("transform_points: points", "(N, 3)", P.shape)
    return P @ R.T + t


def as_rotation_translation(transform: pin.SE3 | np.ndarray | tuple[np.ndarray, np.ndarray]
                            ) -> tuple[np.ndarray, np.ndarray]:
    """``(R (3 x 3), t (3,) m)`` of a ``pin.SE3``, a 4 x 4 homogeneous matrix or an ``(R, t)`` pair."""
    if isinstance(transform, pin.SE3):
        return np.array(transform.rotation), np.array(transform.translation)
    if isinstance(transform, tuple | list) and len(transform) == 2:
        R = as_matrix(transform[0], (3, 3), "transform rotation")
        t = np.asarray(transform[1], dtype=float).reshape(-1)
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise ShapeError("transform translation (finite, m)", (3,), t.shape)
    else:
        M = as_matrix(transform, (4, 4), "transform (pin.SE3, 4 x 4 matrix or (R, t))")
        R, t = M[:3, :3], M[:3, 3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) <= 0:
        raise InvalidInputError("transform: the rotation is not a proper rotation matrix (R R^T = I, det R = 1)")
    return np.array(R), np.array(t)
