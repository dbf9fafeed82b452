"""JointLimits: joint position limits as velocity bounds over one step, with a gain (mink-style)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .._checks import Checked, frozen, positive
from ..exceptions import InvalidInputError
from ._bounds_kernel import position_box
from .base import Constraint, ConstraintRows, StepContext, bounds_only

if TYPE_CHECKING:
    from ..state import State


_NO_BRAKING: dict[int, np.ndarray] = {}


def _no_braking(nv: int) -> np.ndarray:
    """nv accelerations of +inf (no braking term), shared and read-only."""
    a = _NO_BRAKING.get(nv)
    if a is None:
        a = _NO_BRAKING[nv] = np.full(nv, np.inf)
        a.flags.writeable = False
    return a


class JointLimits(Constraint):
    """Joint position limits as bounds on q̇ over one step of dt (s). Towards a limit at distance D (rad):

    - without an acceleration limit, ``q̇ ≤ gain D/dt`` (0 < gain ≤ 1: a step never crosses a limit);
    - with one, ``q̇ ≤ v_brake(D)``, the largest speed whose braking sequence at a_max (rad/s²), one step of dt
      each, stays within D (≈ √(2 a D) far from the limit, D/dt on the last step): the joint slows by at most
      a_max dt per step and stops on the limit, so a limit coming into force never asks for a jump (an
      exponential approach with a gain below 1 would decelerate at gain·q̇/dt, above a_max at speed).

    ``a_max``: scalar or per joint; None takes ``robot.a_max`` when the robot has one, else none (a_max = inf).

    The bounds always contain 0 while q is inside its limits, so they never make the problem infeasible alone.
    """

    name = "joint_limits"
    bounds_relaxable = True

    def __init__(self, gain: float = 0.5, a_max: float | np.ndarray | None = None) -> None:
        self._kept_accelerations: tuple[object, object, np.ndarray] | None = None
        self.gain = gain
        self.a_max = a_max

    #: Fraction (0, 1] of the distance to a limit that one step may cover without an acceleration limit.
    gain = Checked(lambda _, value: _limit_gain(value))
    #: Joint acceleration limits (rad/s², > 0, inf: no braking, stored read-only; None: the robot's ``a_max``).
    a_max = Checked(lambda _, value: None if value is None else frozen(_braking_acceleration(value)))

    def _accelerations(self, robot: object, nv: int) -> np.ndarray:
        """The braking accelerations (nv,) of this step: this constraint's ``a_max``, else the robot's. Kept while
        both sources are the same objects (assigning either replaces its array, so a change is always seen)."""
        mine, robots = self.a_max, getattr(robot, "a_max", None)
        kept = self._kept_accelerations
        if kept is not None and kept[0] is mine and kept[1] is robots and kept[2].shape[0] == nv:
            return kept[2]
        a = mine if mine is not None else robots
        if a is None:
            out = _no_braking(nv)
        else:
            a = np.asarray(a, dtype=float)
            if a.size == 1:
                out = np.full(nv, float(a.reshape(-1)[0]))
            elif a.shape != (nv,) or not (a > 0).all():
                raise InvalidInputError(f"JointLimits.a_max: expected 1 or {nv} values > 0 rad/s^2, received {a}")
            else:
                out = np.array(a)
        out.flags.writeable = False
        self._kept_accelerations = (mine, robots, out)
        return out

    def rows(self, state: State, context: StepContext) -> ConstraintRows:
        nv = state.robot.nv
        lb, ub = np.full(nv, -np.inf), np.full(nv, np.inf)
        self.write_rows(state, context, lb, ub)
        return bounds_only(lb, ub)

    def write_rows(self, state: State, context: StepContext, lb: np.ndarray, ub: np.ndarray) -> None:
        """Intersect the bounds into ``lb``/``ub`` in place (one compiled call)."""
        robot = state.robot
        nv = robot.nv
        if robot.nq != nv:
            raise InvalidInputError(f"JointLimits needs one configuration value per joint velocity; this robot "
                                    f"has nq = {robot.nq}, nv = {nv}")
        position_box(state.q, robot.q_min, robot.q_max, self.gain, context.dt, self._accelerations(robot, nv),
                     lb, ub)


def _limit_gain(value: float) -> float:
    gain = positive(value, "JointLimits.gain")
    if gain > 1.0:
        raise InvalidInputError(f"JointLimits.gain must be in (0, 1], received {value}")
    return gain


def _braking_acceleration(value: float | np.ndarray) -> np.ndarray:
    try:
        a = np.atleast_1d(np.asarray(value, dtype=float))
    except (TypeError, ValueError):
        a = None
    if a is None or a.ndim != 1 or not (a > 0).all():
        raise InvalidInputError(f"JointLimits.a_max must be > 0 rad/s^2 (inf: no braking), received {value}")
    return a
