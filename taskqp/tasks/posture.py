"""PostureTask: all joints follow a target configuration, J = I, e = q_d ⊖ q (rad)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from .._checks import Checked, as_vector, frozen
from ._row_kernels import selection_rows
from .base import Task

if TYPE_CHECKING:
    from ..state import State


class PostureTask(Task):
    """Joint-space task: q̇ = K (q_d − q) + q̇_d on every joint (a regulariser at the lowest priority)."""

    unit = "rad"

    def __init__(self, target: np.ndarray, gain: float | np.ndarray = 1.0, weight: float = 1.0,
                 name: str = "posture") -> None:
        super().__init__(name, gain, weight)
        self.target = target
        self.target_velocity = None
        self._identity: np.ndarray | None = None
        self._columns: np.ndarray | None = None
        self._checked: tuple[object, np.ndarray] | None = None

    #: Joint target q_d (rad, nq finite values, stored read-only; checked against the robot's limits at the next
    #: step).
    target = Checked(lambda task, value: frozen(as_vector(value, None, f"{task.name} target")))
    #: Joint-velocity feed-forward q̇_d (rad/s, nv finite values, stored read-only; None: zero).
    target_velocity = Checked(lambda task, value: None if value is None else frozen(as_vector(
        value, None, f"{task.name} velocity")))

    def set_target(self, target: np.ndarray, velocity: np.ndarray | None = None) -> None:
        """New joint target (rad) and optional joint-velocity feed-forward (rad/s)."""
        self.target = frozen(as_vector(target, self.target.shape[0], f"{self.name} target"))
        self._checked = None
        self.target_velocity = velocity

    def compute_error(self, state: State) -> np.ndarray:
        checked = self._checked
        if checked is None or checked[0] is not state.robot or checked[1] is not self.target:
            state.robot.check_q(self.target, f"{self.name} target")
            self._checked = (state.robot, self.target)
        return pin.difference(state.model, state.q, self.target)

    def compute_jacobian(self, state: State) -> np.ndarray:
        nv = state.robot.nv
        if self._identity is None or self._identity.shape[0] != nv:
            self._identity = np.eye(nv)
        return self._identity

    def feedforward(self, state: State) -> np.ndarray | float:
        return 0.0 if self.target_velocity is None else self.target_velocity

    def row_count(self, state: State) -> int:
        """One row per joint velocity."""
        return state.robot.nv

    def write_rows(self, state: State, J_out: np.ndarray, v_out: np.ndarray, w_out: np.ndarray) -> None:
        """J = I, ẋ = q̇_d + K (q_d ⊖ q), weights = the task weight (one compiled call)."""
        error = self.compute_error(state)
        nv = error.shape[0]
        columns = self._columns
        if columns is None or columns.shape[0] != nv:
            columns = self._columns = np.arange(nv, dtype=np.int64)
        selection_rows(columns, error, self._feedforward_rows(state, nv), self.gain_rows(nv), self._cap(),
                       float(self.weight), J_out, v_out, w_out)
        self.last_error = error

    def row_names(self, m: int) -> list[str]:
        return [f"{self.name}[{i}]" for i in range(m)]
