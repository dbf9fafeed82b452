"""The Constraint interface: hard linear rows ``lower ≤ G q̇ ≤ upper`` and bounds on q̇ at one state."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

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
    #: Points inside the protected distance that these rows cannot protect (e.g. a zero n^T J row, relaxed):
    #: one dict each with "link", "obstacle" and "distance" (m). A solver reports them as status "unprotected".
    unprotected: list[dict[str, Any]] = field(default_factory=list)


class Constraint:
    """Base class: ``rows(state, context)`` returns the constraint's rows at this step."""

    name = "constraint"

    def rows(self, state: State, context: StepContext) -> ConstraintRows:
        raise NotImplementedError

    def __repr__(self) -> str:
        fields = ", ".join(f"{k}={v}" for k, v in vars(self).items() if not k.startswith("_"))
        return f"{type(self).__name__}({fields})"


_NO_VALUES = np.zeros(0)
_NO_VALUES.flags.writeable = False
_NO_ROWS: dict[int, np.ndarray] = {}


def bounds_only(lb: np.ndarray, ub: np.ndarray) -> ConstraintRows:
    """A ConstraintRows with bounds and no rows (the empty arrays are shared and read-only)."""
    n = lb.shape[0]
    rows = _NO_ROWS.get(n)
    if rows is None:
        rows = _NO_ROWS[n] = np.zeros((0, n))
        rows.flags.writeable = False
    return ConstraintRows(rows, _NO_VALUES, _NO_VALUES, [], lb, ub)


_UNBOUNDED: dict[int, np.ndarray] = {}


def unbounded(size: int) -> np.ndarray:
    """``size`` upper bounds of +inf (rows bounded below only), shared and read-only."""
    upper = _UNBOUNDED.get(size)
    if upper is None:
        upper = _UNBOUNDED[size] = np.full(size, np.inf)
        upper.flags.writeable = False
    return upper
