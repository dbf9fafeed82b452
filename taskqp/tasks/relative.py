"""RelativeFrameTask: the pose of frame b seen from frame a follows a target (e.g. two hands holding a plate)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from .._checks import Checked, as_matrix, rotation
from ..exceptions import InvalidInputError
from .base import AXES, Task, parse_axes

if TYPE_CHECKING:
    from ..state import State

_LOCAL = pin.ReferenceFrame.LOCAL


class RelativeFrameTask(Task):
    """Hold T_ab = T_a^-1 T_b at a target: e = log6(T_ab^-1 T_ab,d) in frame b, J = J_b − Ad(T_ba) J_a (local).

    Without a target the first evaluation's relative pose is kept. ``axes`` selects rows among x y z rx ry rz of
    frame b.
    """

    unit = "m|rad"

    def __init__(self, frame_a: str, frame_b: str, gain: float | np.ndarray = 10.0, weight: float = 1.0,
                 axes: str | list[str] | None = None, name: str | None = None) -> None:
        super().__init__(name or f"relative:{frame_a}->{frame_b}", gain, weight)
        self.frame_a, self.frame_b = frame_a, frame_b
        self._rows = parse_axes(axes, AXES, self.name)
        self.target = None

    def _check_target(self, value: pin.SE3 | np.ndarray | None) -> pin.SE3 | None:
        if value is None:
            return None
        if isinstance(value, pin.SE3):
            M = value.homogeneous
        elif np.shape(value) == (4, 4):
            M = as_matrix(value, (4, 4), f"{self.name} target")
        else:
            raise InvalidInputError(f"{self.name} target: expected a pinocchio.SE3 or a 4 x 4 pose, received "
                                    f"{type(value).__name__} of shape {np.shape(value)}")
        R = rotation(M[:3, :3], f"{self.name} target rotation")
        return pin.SE3(R, np.array(M[:3, 3]))

    #: Target pose T_ab,d of frame b in frame a (pinocchio.SE3; None: the first relative pose seen).
    target = Checked(_check_target)

    def set_target(self, relative_pose: pin.SE3 | np.ndarray) -> None:
        """Target pose of frame b in frame a (pinocchio.SE3 or 4 x 4; its rotation must be a rotation)."""
        self.target = relative_pose

    def relative_pose(self, state: State) -> pin.SE3:
        return state.frame_pose(self.frame_a).actInv(state.frame_pose(self.frame_b))

    def compute_error(self, state: State) -> np.ndarray:
        current = self.relative_pose(state)
        if self.target is None:
            self.target = pin.SE3(current)
        return pin.log6(current.actInv(self.target)).vector[self._rows]

    def compute_jacobian(self, state: State) -> np.ndarray:
        model, data = state.model, state.data
        ia, ib = state.robot.frame_id(self.frame_a), state.robot.frame_id(self.frame_b)
        J_a = pin.getFrameJacobian(model, data, ia, _LOCAL).reshape(6, -1)  # (6,) for a one-joint robot
        J_b = pin.getFrameJacobian(model, data, ib, _LOCAL).reshape(6, -1)
        b_M_a = data.oMf[ib].actInv(data.oMf[ia])
        return (J_b - b_M_a.action @ J_a)[self._rows]

    def row_count(self, state: State) -> int:
        """One row per selected axis of frame b."""
        return len(self._rows)

    def row_names(self, m: int) -> list[str]:
        return [f"{self.name}.{AXES[r]}" for r in self._rows]
