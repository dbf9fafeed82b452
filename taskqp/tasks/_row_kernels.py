"""Compiled row writers of the tasks: the velocity law ẋ = ẋ_d + K e with ‖K e‖ capped (eq. 4, 12, 13), and the
FrameTask's rows in one call (error of ``_frame_kernel``, selected Jacobian rows, velocity, weights)."""

from __future__ import annotations

import math

import numpy as np

from .._jit import kernel
from ._frame_kernel import frame_error


@kernel(inline="always")
def velocity_rows(err: np.ndarray, ff: np.ndarray, gain: np.ndarray, max_fb: float, vel: np.ndarray) -> None:
    """vel = ẋ_d + K e with ‖K e‖ scaled down to ``max_fb`` when above it (inf: no cap); per-row gains.

    Inlined into the compiled callers (``frame_rows``, ``selection_rows``, the fused kernel): they pass ẋ_d
    read-only or writable, and a separate kernel would compile once per combination."""
    m = err.shape[0]
    s = 0.0
    for i in range(m):
        fb = gain[i] * err[i]
        s += fb * fb
    norm = math.sqrt(s)
    scale = max_fb / norm if norm > max_fb else 1.0
    for i in range(m):
        vel[i] = ff[i] + gain[i] * err[i] * scale


@kernel
def frame_rows(J6: np.ndarray, rows: np.ndarray, placement: np.ndarray, target: np.ndarray, Rd: np.ndarray,
               needs_rotation: bool, ff6: np.ndarray, gain: np.ndarray, max_fb: float, weight: float,
               J_out: np.ndarray, v_out: np.ndarray, w_out: np.ndarray, e_out: np.ndarray) -> None:
    """A FrameTask's rows: e = [p_d − p; log3(R_d Rᵀ)] (selected rows), J = those rows of the 6 x nv frame
    Jacobian, ẋ = ẋ_d + K e (capped), weights = the task weight. ``placement``: the frame's placement row."""
    m = rows.shape[0]
    nv = J6.shape[1]
    e6 = np.empty(6)
    frame_error(placement, target, Rd, needs_rotation, e6)
    ff = np.empty(m)
    for i in range(m):
        a = rows[i]
        e_out[i] = e6[a]
        ff[i] = ff6[a]
        w_out[i] = weight
        for j in range(nv):
            J_out[i, j] = J6[a, j]
    velocity_rows(e_out, ff, gain, max_fb, v_out)


@kernel
def selection_rows(columns: np.ndarray, e: np.ndarray, ff: np.ndarray, gain: np.ndarray, max_fb: float,
                   weight: float, J_out: np.ndarray, v_out: np.ndarray, w_out: np.ndarray) -> None:
    """Rows of a joint-space task: row i of J is the unit vector of joint ``columns[i]``, ẋ = ẋ_d + K e (capped),
    weights = the task weight (PostureTask: every joint; JointTask: the named ones)."""
    for i in range(J_out.shape[0]):
        for j in range(J_out.shape[1]):
            J_out[i, j] = 0.0
        J_out[i, columns[i]] = 1.0
        w_out[i] = weight
    velocity_rows(e, ff, gain, max_fb, v_out)
