"""AccelerationLimits: |q̇ − q̇_previous| ≤ a_max dt, from the previous step's joint velocity."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .._checks import Checked, as_vector
from ..exceptions import InvalidInputError
from .base import Constraint, ConstraintRows, StepContext, bounds_only

if TYPE_CHECKING:
    from ..state import State


class AccelerationLimits(Constraint):
    """``q̇_prev − a_max dt ≤ q̇ ≤ q̇_prev + a_max dt`` with ``a_max`` (rad/s², scalar or per joint; default None:
    the robot's ``robot.a_max``). Without a previous q̇ (the first step) it is taken as 0 (the arm at rest)."""

    name = "acceleration_limits"

    def __init__(self, a_max: float | np.ndarray | None = None) -> None:
        self.a_max = a_max

    #: Joint acceleration limits (rad/s², > 0; None: the robot's ``a_max``).
    a_max = Checked(lambda _, value: None if value is None else _accelerations(value))

    def rows(self, state: State, context: StepContext) -> ConstraintRows:
        nv = state.robot.nv
        limit = state.robot.a_max if self.a_max is None else self.a_max
        if limit.size not in (1, nv):
            raise InvalidInputError(f"AccelerationLimits.a_max: expected 1 or {nv} values, "
                                    f"received {limit.size}")
        a = np.broadcast_to(limit, (nv,))
        previous = np.zeros(nv) if context.qdot_previous is None else context.qdot_previous
        step = a * context.dt
        return bounds_only(previous - step, previous + step)


def _accelerations(value: float | np.ndarray) -> np.ndarray:
    a_max = np.atleast_1d(as_vector(np.atleast_1d(value), None, "AccelerationLimits.a_max"))
    if np.any(a_max <= 0):
        raise InvalidInputError(f"AccelerationLimits.a_max must be > 0 rad/s^2, received {a_max}")
    return a_max
