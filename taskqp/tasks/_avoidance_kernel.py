"""The AvoidanceTask's per-point quantities in one compiled call (eq. 15, 16, 18, 20): what
``taskqp.methods.alpha_v``, ``alpha_h`` and ``obstacle_weights`` compute, without their input validation (the
distances come from the State and are finite), so one step costs one call instead of a dozen numpy calls.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import kernel

#: Columns of ``avoidance_terms``' result.
SPEED, ERROR, ALPHA_H, OBSTACLE_WEIGHT, ROW_WEIGHT = range(5)


@kernel
def avoidance_terms(distance: np.ndarray, normal: np.ndarray, obstacle_velocity: np.ndarray, d_m: float,
                    d_h: float, d_i: float, v_o: float, with_obstacle_speed: bool, weight: float,
                    min_distance_ratio: float, max_speed: float) -> np.ndarray:
    """(K, 5): per critical point the desired speed ẋ_o = min(α_v v_o, max_speed) eq. (15), eq. (16), plus, when
    ``with_obstacle_speed``,
    the obstacle's speed towards the robot max(n·v, 0) (m/s); the error max(d_m − d, 0) (m); α_h eq. (18) (
    corrected: 1 up to d_h, ½(1 + cos π t) between, 0 from d_i); the weight of eq. (20), (d_i − d)_+ / Σ, equal
    weights when every slack is 0; the row weight ``weight · α_h``. α_v clamps d at ``min_distance_ratio · d_m``.
    """
    k = distance.shape[0]
    out = np.empty((k, 5))
    total = 0.0
    for i in range(k):
        d = distance[i]
        alpha_v = 0.0
        if d < d_m:
            ratio = d_m / max(d, min_distance_ratio * d_m)
            alpha_v = ratio * ratio - 1.0
        speed = min(alpha_v * v_o, max_speed)
        if with_obstacle_speed:
            approach = normal[i, 0] * obstacle_velocity[i, 0] + normal[i, 1] * obstacle_velocity[i, 1] \
                + normal[i, 2] * obstacle_velocity[i, 2]
            speed += max(approach, 0.0)
        t = min(max((d - d_h) / (d_i - d_h), 0.0), 1.0)
        alpha_h = 0.5 * (1.0 + math.cos(math.pi * t))
        slack = max(d_i - d, 0.0)
        total += slack
        out[i, SPEED] = speed
        out[i, ERROR] = max(d_m - d, 0.0)
        out[i, ALPHA_H] = alpha_h
        out[i, OBSTACLE_WEIGHT] = slack
        out[i, ROW_WEIGHT] = weight * alpha_h
    for i in range(k):
        out[i, OBSTACLE_WEIGHT] = out[i, OBSTACLE_WEIGHT] / total if total > 0.0 else 1.0 / k
    return out
