"""Compiled in-place bound writers of the joint limit constraints (one call instead of several numpy calls)."""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def intersect_box(lb: np.ndarray, ub: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    """lb ← max(lb, lo), ub ← min(ub, hi) elementwise."""
    for i in range(lb.shape[0]):
        if lo[i] > lb[i]:
            lb[i] = lo[i]
        if hi[i] < ub[i]:
            ub[i] = hi[i]


@numba.njit(cache=True)
def braking_speed(distance: float, a_max: float, dt: float) -> float:
    """The speed (rad/s) from which steps of dt decelerating at a_max stop within ``distance`` (rad):
    v²/(2 a) + v dt/2 = D, so v = a dt (√(1/4 + 2D/(a dt²)) − 1/2); inf when a_max is inf, 0 when D ≤ 0."""
    if distance <= 0.0:
        return 0.0
    if a_max == math.inf:
        return math.inf
    return a_max * dt * (math.sqrt(0.25 + 2.0 * distance / (a_max * dt * dt)) - 0.5)


@numba.njit(cache=True)
def position_box(q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray, gain: float, dt: float, a_max: np.ndarray,
                 lb: np.ndarray, ub: np.ndarray) -> None:
    """Intersect with the JointLimits bounds: towards a limit at distance D (rad), q̇ ≤ min(gain D/dt, braking
    speed of D at a_max), never asking to move away (the bounds keep 0)."""
    for i in range(lb.shape[0]):
        d_lo = q[i] - q_min[i]
        d_hi = q_max[i] - q[i]
        lo = -min(max(gain * d_lo / dt, 0.0), braking_speed(d_lo, a_max[i], dt))
        hi = min(max(gain * d_hi / dt, 0.0), braking_speed(d_hi, a_max[i], dt))
        if lo > lb[i]:
            lb[i] = lo
        if hi < ub[i]:
            ub[i] = hi


@numba.njit(cache=True)
def symmetric_box(limit: np.ndarray, scale: float, lb: np.ndarray, ub: np.ndarray) -> None:
    """Intersect with −s·limit ≤ q̇ ≤ s·limit."""
    for i in range(lb.shape[0]):
        v = scale * limit[i]
        if -v > lb[i]:
            lb[i] = -v
        if v < ub[i]:
            ub[i] = v
