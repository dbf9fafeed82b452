"""Compiled in-place bound writers of the joint limit constraints (one call instead of several numpy calls)."""

from __future__ import annotations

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
def position_box(q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray, scale: float, lb: np.ndarray,
                 ub: np.ndarray) -> None:
    """Intersect with min(s (q_min − q), 0) ≤ q̇ ≤ max(s (q_max − q), 0) (s = gain/dt, 1/s)."""
    for i in range(lb.shape[0]):
        lo = min(scale * (q_min[i] - q[i]), 0.0)
        hi = max(scale * (q_max[i] - q[i]), 0.0)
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
