"""Compiled checks of a FrameTask's target in the control loop: a pose (4 x 4 homogeneous matrix) and its
feed-forward velocity are checked (finite; R orthonormal with det R = +1) and copied in one call."""

from __future__ import annotations

import math

import numpy as np

from .._jit import kernel

#: Results of :func:`store_pose`.
STORED, POSE_NOT_FINITE, NOT_ROTATION, VELOCITY_NOT_FINITE = 0, 1, 2, 3


@kernel
def store_pose(H: np.ndarray, velocity: np.ndarray, tolerance: float, record: np.ndarray, copy: np.ndarray) -> int:
    """Write the translation (m), the rows of the rotation and the velocity (6,) as the 6 x 3 ``record`` [p; R;
    v[:3]; v[3:]], and the same into ``copy``, when the pose is finite, its rotation a rotation (largest entry of
    RᵀR − I and |det R − 1| at most ``tolerance``) and the velocity finite; else return which check failed and
    write nothing."""
    s = 0.0
    for i in range(3):
        for j in range(4):
            s += H[i, j]
    if not math.isfinite(s):
        return POSE_NOT_FINITE
    for j in range(3):
        for k in range(j, 3):
            dot = H[0, j] * H[0, k] + H[1, j] * H[1, k] + H[2, j] * H[2, k]
            if abs(dot - (1.0 if j == k else 0.0)) > tolerance:
                return NOT_ROTATION
    det = (H[0, 0] * (H[1, 1] * H[2, 2] - H[1, 2] * H[2, 1]) - H[0, 1] * (H[1, 0] * H[2, 2] - H[1, 2] * H[2, 0])
           + H[0, 2] * (H[1, 0] * H[2, 1] - H[1, 1] * H[2, 0]))
    if abs(det - 1.0) > tolerance:
        return NOT_ROTATION
    s = 0.0
    for i in range(6):
        s += velocity[i]
    if not math.isfinite(s):
        return VELOCITY_NOT_FINITE
    for out in (record, copy):
        for i in range(3):
            out[0, i] = H[i, 3]
            for j in range(3):
                out[1 + i, j] = H[i, j]
            out[4, i] = velocity[i]
            out[5, i] = velocity[3 + i]
    return STORED


@kernel
def store_point(point: np.ndarray, velocity: np.ndarray, rows: np.ndarray, record: np.ndarray,
                copy: np.ndarray) -> bool:
    """Write the position (3,) m and the velocity (its value a of row ``rows[a]`` of [v; ω], the others 0) into
    the position and velocity rows of the 6 x 3 ``record`` and of ``copy`` (the rotation rows stay), when both are
    finite; else False and nothing written."""
    s = point[0] + point[1] + point[2]
    for a in range(velocity.shape[0]):
        s += velocity[a]
    if not math.isfinite(s):
        return False
    for out in (record, copy):
        for i in range(3):
            out[0, i] = point[i]
            out[4, i] = 0.0
            out[5, i] = 0.0
        for a in range(rows.shape[0]):
            r = rows[a]
            out[4 + r // 3, r % 3] = velocity[a]
    return True


@kernel
def finite_copy(source: np.ndarray, out: np.ndarray) -> bool:
    """Copy ``source`` into ``out`` (same length) when every value is finite; False (nothing usable) otherwise."""
    s = 0.0
    for i in range(source.shape[0]):
        s += source[i]
    if not math.isfinite(s):
        return False
    for i in range(source.shape[0]):
        out[i] = source[i]
    return True
