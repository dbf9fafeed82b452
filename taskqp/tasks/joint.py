"""JointTask: a subset of joints follows targets (rad); J selects their columns."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .._checks import Checked, as_vector, frozen
from ..exceptions import InvalidInputError
from ._row_kernels import selection_rows
from .base import Task

if TYPE_CHECKING:
    from ..state import State


class JointTask(Task):
    """Drive the named ``joints`` to ``targets`` (rad): rows of the identity, e = q_d − q on those joints."""

    unit = "rad"

    def __init__(self, joints: list[str], targets: np.ndarray, gain: float | np.ndarray = 1.0,
                 weight: float = 1.0, name: str | None = None) -> None:
        super().__init__(name or f"joints:{','.join(joints)}", gain, weight)
        self.joints = joints
        self.targets = frozen(as_vector(targets, len(self.joints), f"{self.name} targets"))
        self._cache: tuple[object, tuple[str, ...], np.ndarray, np.ndarray] | None = None

    def _check_joints(self, value: list[str]) -> list[str]:
        names = [value] if isinstance(value, str) else list(value) if isinstance(value, (list, tuple)) else None
        if not names or len(set(names)) != len(names) or not all(isinstance(n, str) for n in names):
            raise InvalidInputError(f"{self.name}: give a non-empty list of distinct joint names, received {value!r}")
        return names

    #: Names of the driven joints (non-empty, distinct); resolved against the robot at every step.
    joints = Checked(_check_joints)
    #: Joint targets q_d (rad, stored read-only), one per joint of ``joints`` (a length mismatch raises at the next
    #: solve).
    targets = Checked(lambda task, value: frozen(as_vector(value, None, f"{task.name} targets")))

    def _indices(self, state: State) -> tuple[np.ndarray, np.ndarray]:
        """Velocity indices of ``joints`` and the selection Jacobian, recomputed when the robot or the joint
        names change (the cache holds the robot itself, so a freed robot's address is never mistaken for it)."""
        cache = self._cache
        names = tuple(self.joints)
        if cache is None or cache[0] is not state.robot or cache[1] != names:
            idx = np.array([state.robot.joint_index(j) for j in names], dtype=np.int64)
            J = np.zeros((len(idx), state.robot.nv))
            J[np.arange(len(idx)), idx] = 1.0
            J.flags.writeable = False
            cache = self._cache = (state.robot, names, idx, J)
        return cache[2], cache[3]

    def compute_error(self, state: State) -> np.ndarray:
        idx, _ = self._indices(state)
        return self.targets - state.q[idx]

    def compute_jacobian(self, state: State) -> np.ndarray:
        return self._indices(state)[1]

    def row_count(self, state: State) -> int:
        """One row per named joint."""
        return len(self.joints)

    def write_rows(self, state: State, J_out: np.ndarray, v_out: np.ndarray, w_out: np.ndarray) -> None:
        """Rows of the identity on the named joints, ẋ = K (q_d − q), weights = the task weight."""
        idx, _ = self._indices(state)
        targets = np.asarray(self.targets, dtype=float)
        if targets.shape != idx.shape:
            raise InvalidInputError(f"{self.name}: {targets.shape[0] if targets.ndim else 1} targets for "
                                    f"{idx.shape[0]} joints {list(self.joints)}")
        error = targets - state.q[idx]
        m = idx.shape[0]
        selection_rows(idx, error, self._feedforward_rows(state, m), self.gain_rows(m), self._cap(),
                       float(self.weight), J_out, v_out, w_out)
        self.last_error = error

    def row_names(self, m: int) -> list[str]:
        return [f"{self.name}.{j}" for j in self.joints]
