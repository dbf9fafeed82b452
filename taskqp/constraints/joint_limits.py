"""JointLimits: joint position limits as velocity bounds over one step, with a gain (mink-style)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .._checks import positive
from ..exceptions import InvalidInputError
from ._bounds_kernel import position_box
from .base import Constraint, ConstraintRows, StepContext, bounds_only

if TYPE_CHECKING:
    from ..state import State


class JointLimits(Constraint):
    """``gain (q_min − q)/dt ≤ q̇ ≤ gain (q_max − q)/dt``: a step never crosses a limit (0 < gain ≤ 1).

    The bounds always contain 0 while q is inside its limits, so they never make the problem infeasible.
    """

    name = "joint_limits"
    bounds_relaxable = True

    def __init__(self, gain: float = 0.5) -> None:
        self.gain = positive(gain, "JointLimits.gain")
        if self.gain > 1.0:
            raise InvalidInputError(f"JointLimits.gain must be in (0, 1], received {gain}")

    def rows(self, state: State, context: StepContext) -> ConstraintRows:
        robot = state.robot
        scale = self.gain / context.dt
        lb = np.minimum(scale * (robot.q_min - state.q), 0.0)
        ub = np.maximum(scale * (robot.q_max - state.q), 0.0)
        return bounds_only(lb, ub)

    def write_rows(self, state: State, context: StepContext, lb: np.ndarray, ub: np.ndarray) -> None:
        """Intersect the bounds into ``lb``/``ub`` in place (one compiled call)."""
        robot = state.robot
        if robot.nq != robot.nv:
            raise InvalidInputError(f"JointLimits needs one configuration value per joint velocity; this robot "
                                    f"has nq = {robot.nq}, nv = {robot.nv}")
        position_box(state.q, robot.q_min, robot.q_max, self.gain / context.dt, lb, ub)
