"""VelocityLimits: |q̇_i| ≤ v_max,i (rad/s), the robot's limits unless given."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .._checks import Checked, as_vector, frozen, positive
from ..exceptions import InvalidInputError
from ._bounds_kernel import symmetric_box
from .base import Constraint, ConstraintRows, StepContext, bounds_only

if TYPE_CHECKING:
    from ..state import State


class VelocityLimits(Constraint):
    """``−s v_max ≤ q̇ ≤ s v_max`` with ``v_max`` (rad/s) from the robot or given, ``scale`` s in (0, 1]."""

    name = "velocity_limits"

    def __init__(self, v_max: np.ndarray | None = None, scale: float = 1.0) -> None:
        self._kept: tuple[object, int, np.ndarray] | None = None
        self.v_max = v_max
        self.scale = scale

    #: Joint speed limits (rad/s, > 0, stored read-only; None: the robot's ``v_max``, read at every step).
    v_max = Checked(lambda _, value: None if value is None else frozen(_speed_limits(value)))
    #: Scale s (> 0) of the limits.
    scale = Checked(lambda _, value: positive(value, "VelocityLimits.scale"))

    def _limit(self, state: State) -> np.ndarray:
        """v_max of this step (the robot's unless given), read afresh: a changed ``robot.v_max`` counts (its
        array is read-only and replaced on assignment, so the check is kept while the source is the same)."""
        v = state.robot.v_max if self.v_max is None else self.v_max
        kept = self._kept
        if kept is not None and kept[0] is v and kept[1] == state.robot.nv:
            return kept[2]
        out = np.asarray(v, dtype=float)
        if out.shape != (state.robot.nv,):
            raise InvalidInputError(f"VelocityLimits.v_max: expected {state.robot.nv} values, received "
                                    f"{out.shape[0] if out.ndim else 1}")
        self._kept = (v, state.robot.nv, out)
        return out

    def rows(self, state: State, context: StepContext) -> ConstraintRows:
        nv = state.robot.nv
        lb, ub = np.full(nv, -np.inf), np.full(nv, np.inf)
        self.write_rows(state, context, lb, ub)
        return bounds_only(lb, ub)

    def write_rows(self, state: State, context: StepContext, lb: np.ndarray, ub: np.ndarray) -> None:
        """Intersect −s v_max ≤ q̇ ≤ s v_max into ``lb``/``ub`` in place."""
        symmetric_box(self._limit(state), self.scale, lb, ub)


def _speed_limits(value: np.ndarray) -> np.ndarray:
    v_max = as_vector(value, None, "VelocityLimits.v_max")
    if np.any(v_max <= 0):
        raise InvalidInputError(f"VelocityLimits.v_max must be > 0 rad/s, received {v_max}")
    return v_max
