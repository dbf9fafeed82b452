"""JointTask: a subset of joints follows targets (rad); J selects their columns."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .._checks import as_vector
from ..exceptions import InvalidInputError
from .base import Task

if TYPE_CHECKING:
    from ..state import State


class JointTask(Task):
    """Drive the named ``joints`` to ``targets`` (rad): rows of the identity, e = q_d − q on those joints."""

    unit = "rad"

    def __init__(self, joints: list[str], targets: np.ndarray, gain: float | np.ndarray = 1.0,
                 weight: float = 1.0, name: str | None = None) -> None:
        super().__init__(name or f"joints:{','.join(joints)}", gain, weight)
        if not joints or len(set(joints)) != len(joints):
            raise InvalidInputError(f"{self.name}: give a non-empty list of distinct joint names")
        self.joints = list(joints)
        self.targets = as_vector(targets, len(joints), f"{self.name} targets")
        self._cache: tuple[int, np.ndarray, np.ndarray] | None = None

    def _indices(self, state: State) -> tuple[np.ndarray, np.ndarray]:
        if self._cache is None or self._cache[0] != id(state.robot):
            idx = np.array([state.robot.joint_index(j) for j in self.joints])
            J = np.zeros((len(idx), state.robot.nv))
            J[np.arange(len(idx)), idx] = 1.0
            self._cache = (id(state.robot), idx, J)
        return self._cache[1], self._cache[2]

    def compute_error(self, state: State) -> np.ndarray:
        idx, _ = self._indices(state)
        return self.targets - state.q[idx]

    def compute_jacobian(self, state: State) -> np.ndarray:
        return self._indices(state)[1]

    def row_names(self, m: int) -> list[str]:
        return [f"{self.name}.{j}" for j in self.joints]
