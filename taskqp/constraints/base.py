"""The Constraint interface: hard linear rows ``lower ≤ G q̇ ≤ upper`` and bounds on q̇ at one state."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ..state import State


@dataclass
class StepContext:
    """What a constraint may need besides the state: the control period (s) and the previous q̇ (rad/s)."""

    dt: float
    qdot_previous: np.ndarray | None = None


@dataclass
class ConstraintRows:
    """Rows ``lower ≤ G q̇ ≤ upper`` (names per row) and bounds ``lb ≤ q̇ ≤ ub`` (None when absent)."""

    G: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    names: list[str]
    lb: np.ndarray | None = None
    ub: np.ndarray | None = None


class Constraint:
    """Base class: ``rows(state, context)`` returns the constraint's rows at this step."""

    name = "constraint"

    def rows(self, state: State, context: StepContext) -> ConstraintRows:
        raise NotImplementedError

    def __repr__(self) -> str:
        fields = ", ".join(f"{k}={v}" for k, v in vars(self).items() if not k.startswith("_"))
        return f"{type(self).__name__}({fields})"


def bounds_only(lb: np.ndarray, ub: np.ndarray) -> ConstraintRows:
    """A ConstraintRows with bounds and no rows."""
    n = lb.shape[0]
    return ConstraintRows(np.zeros((0, n)), np.zeros(0), np.zeros(0), [], lb, ub)
