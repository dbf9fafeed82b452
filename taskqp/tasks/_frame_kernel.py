"""The FrameTask's error in one compiled call (eq. 12, 13): e = [p_d − p; log3(R_d Rᵀ)] in world axes, read
from a frame's placement row (rotation column-major, then translation, as ``State.frame_placements``)."""

from __future__ import annotations

import math

import numpy as np

from .._jit import kernel


@kernel
def frame_error(placement: np.ndarray, target: np.ndarray, Rd: np.ndarray, with_rotation: bool,
                out: np.ndarray) -> None:
    """The error of eq. (12), eq. (13): out[:3] = p_d − p (m); out[3:] = log3(R_d Rᵀ) (rad) when
    ``with_rotation``, else left as is."""
    for i in range(3):
        out[i] = target[i] - placement[9 + i]
    if with_rotation:
        rotation_log(Rd, placement, out, 3)


@kernel
def rotation_log(Rd: np.ndarray, placement: np.ndarray, out: np.ndarray, o0: int) -> None:
    """out[o0:o0+3] = log3(R_d Rᵀ) (rad, world axes), R the rotation of a 12-number placement row (column-major
    rotation, then translation). Through the unit quaternion (Shepperd's branch choice), so the angle comes from
    atan2 and stays accurate near 0 and near π."""
    m = np.empty((3, 3))
    for i in range(3):
        for k in range(3):
            m[i, k] = Rd[i, 0] * placement[k] + Rd[i, 1] * placement[k + 3] + Rd[i, 2] * placement[k + 6]
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(trace + 1.0)
        w, x, y, z = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        w, x, y, z = (m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        w, x, y, z = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        w, x, y, z = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    vn = math.sqrt(x * x + y * y + z * z)
    scale = 2.0 * math.atan2(vn, w) / vn if vn > 1e-300 else 2.0 / w
    out[o0], out[o0 + 1], out[o0 + 2] = scale * x, scale * y, scale * z
