"""The Constraint interface: hard linear rows ``lower ≤ G q̇ ≤ upper`` and bounds on q̇ at one state."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..exceptions import InvalidInputError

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
    names: Sequence[str]
    lb: np.ndarray | None = None
    ub: np.ndarray | None = None
    #: Points inside the protected distance that these rows cannot protect (e.g. a zero n^T J row, relaxed):
    #: one dict each with "link", "obstacle" and "distance" (m). A solver reports them as status "unprotected".
    unprotected: list[dict[str, Any]] = field(default_factory=list)
    #: Weight of each row's slack when the hard rows cannot all hold (least violation: min Σ (w_i s_i)²); None: 1.
    relax_weights: np.ndarray | None = None


class Constraint:
    """Base class: ``rows(state, context)`` returns the constraint's rows and bounds at this step.

    The QP methods call :meth:`write_rows`, whose default intersects the bounds of ``rows`` into the solver's
    bound buffers; constraints with bounds only override it to write them in place.
    """

    name = "constraint"
    #: True when the solvers may drop these bounds as the last resort of an infeasible problem (joint position
    #: limits: rather move past a limit than stand still inside an obstacle). Velocity limits stay hard.
    bounds_relaxable = False
    #: Parameter version, bumped by every accepted write of a ``Checked`` attribute (see ``Task._version``).
    _version = 0

    def rows(self, state: State, context: StepContext) -> ConstraintRows:
        raise NotImplementedError

    def write_rows(self, state: State, context: StepContext, lb: np.ndarray, ub: np.ndarray
                   ) -> ConstraintRows | None:
        """Intersect this step's bounds into ``lb``/``ub`` (nv,) in place and return the rows (None: bounds only).

        Raises InvalidInputError when the bounds have the wrong size or hold NaN."""
        cr = self.rows(state, context)
        if cr.lb is not None or cr.ub is not None:
            n = lb.shape[0]
            lo = np.full(n, -np.inf) if cr.lb is None else np.asarray(cr.lb, dtype=float)
            hi = np.full(n, np.inf) if cr.ub is None else np.asarray(cr.ub, dtype=float)
            if lo.shape != (n,) or hi.shape != (n,) or np.isnan(lo).any() or np.isnan(hi).any():
                raise InvalidInputError(f"constraint {self.name!r}: bounds of shape {lo.shape} and {hi.shape}, "
                                        f"expected {n} values each without NaN")
            np.maximum(lb, lo, out=lb)
            np.minimum(ub, hi, out=ub)
        return cr if cr.G.shape[0] or cr.unprotected else None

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


def unbounded(size: int) -> np.ndarray:
    """``size`` upper bounds of +inf (rows bounded below only). A new writable array each time: the kernels that
    read the bounds are compiled for writable arrays, and a read-only one would compile a second copy of each."""
    return np.full(size, np.inf)
