"""VelocityLimits: |q̇_i| ≤ v_max,i (rad/s), the robot's limits unless given."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .._checks import as_vector, positive
from ..exceptions import InvalidInputError
from .base import Constraint, ConstraintRows, StepContext, bounds_only

if TYPE_CHECKING:
    from ..state import State


class VelocityLimits(Constraint):
    """``−s v_max ≤ q̇ ≤ s v_max`` with ``v_max`` (rad/s) from the robot or given, ``scale`` s in (0, 1]."""

    name = "velocity_limits"

    def __init__(self, v_max: np.ndarray | None = None, scale: float = 1.0) -> None:
        self.v_max = None if v_max is None else as_vector(v_max, None, "VelocityLimits.v_max")
        if self.v_max is not None and np.any(self.v_max <= 0):
            raise InvalidInputError(f"VelocityLimits.v_max must be > 0 rad/s, received {self.v_max}")
        self.scale = positive(scale, "VelocityLimits.scale")
        self._cache: tuple[object, ConstraintRows] | None = None

    def rows(self, state: State, context: StepContext) -> ConstraintRows:
        cached = self._cache
        if cached is not None and cached[0] is state.robot:
            return cached[1]
        v = state.robot.v_max if self.v_max is None else self.v_max
        if v.shape[0] != state.robot.nv:
            raise InvalidInputError(f"VelocityLimits.v_max: expected {state.robot.nv} values, received {v.shape[0]}")
        limit = self.scale * v
        lower = -limit
        limit.flags.writeable = lower.flags.writeable = False
        rows = bounds_only(lower, limit)  # constant: built once per robot
        self._cache = (state.robot, rows)
        return rows
