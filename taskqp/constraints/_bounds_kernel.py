"""Compiled in-place bound writers of the joint limit constraints (one call instead of several numpy calls)."""

from __future__ import annotations

import math

import numpy as np

from .._jit import kernel


@kernel
def intersect_box(lb: np.ndarray, ub: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    """lb ← max(lb, lo), ub ← min(ub, hi) elementwise."""
    for i in range(lb.shape[0]):
        if lo[i] > lb[i]:
            lb[i] = lo[i]
        if hi[i] < ub[i]:
            ub[i] = hi[i]


@kernel
def braking_speed(distance: float, a_max: float, dt: float) -> float:
    """The largest speed v (rad/s) whose braking sequence v, v − a dt, v − 2a dt, … (its positive terms, one per
    step of dt) covers at most ``distance`` D (rad): with y = D/(a dt²) and m the integer with m(m+1)/2 ≤ y <
    (m+1)(m+2)/2, v = (m + y/(m+1) − m/2) a dt. On this curve each step lowers v by exactly a dt and the last
    step lands on the limit. inf when a_max is inf, 0 when D ≤ 0."""
    if distance <= 0.0:
        return 0.0
    if a_max == math.inf:
        return math.inf
    y = distance / (a_max * dt * dt)
    m = math.floor((math.sqrt(8.0 * y + 1.0) - 1.0) / 2.0)
    while m * (m + 1) / 2.0 > y:  # rounding of the square root
        m -= 1
    while (m + 1) * (m + 2) / 2.0 <= y:
        m += 1
    return (m + y / (m + 1) - m / 2.0) * a_max * dt


@kernel
def position_box(q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray, gain: float, dt: float, a_max: np.ndarray,
                 lb: np.ndarray, ub: np.ndarray) -> None:
    """Intersect with the JointLimits bounds: towards a limit at distance D (rad), q̇ ≤ gain D/dt without an
    acceleration limit, q̇ ≤ braking_speed(D) with one (≤ D/dt: the joint decelerates by at most a_max dt per
    step and stops on the limit); never asking to move away (the bounds keep 0)."""
    for i in range(lb.shape[0]):
        d_lo = max(q[i] - q_min[i], 0.0)
        d_hi = max(q_max[i] - q[i], 0.0)
        if a_max[i] == math.inf:
            lo = -gain * d_lo / dt
            hi = gain * d_hi / dt
        else:
            lo = -braking_speed(d_lo, a_max[i], dt)
            hi = braking_speed(d_hi, a_max[i], dt)
        if lo > lb[i]:
            lb[i] = lo
        if hi < ub[i]:
            ub[i] = hi


@kernel
def symmetric_box(limit: np.ndarray, scale: float, lb: np.ndarray, ub: np.ndarray) -> None:
    """Intersect with −s·limit ≤ q̇ ≤ s·limit."""
    for i in range(lb.shape[0]):
        v = scale * limit[i]
        if -v > lb[i]:
            lb[i] = -v
        if v < ub[i]:
            ub[i] = v
