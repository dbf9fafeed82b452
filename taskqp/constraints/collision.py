"""CollisionConstraint: the velocity damper on every critical point within d_i.

``n^T J_o q̇ ≥ −ξ (d − d_s)/(d_i − d_s) + n^T v_obstacle``: the distance may shrink no faster than a rate that
vanishes at the safety distance d_s, so d ≥ d_s is kept (Faverjon–Tournassoud). Moving obstacles enter with
their velocity; self-collision pairs (``State(..., self_collision=True)``) with the other link's motion.
Rows of points that no joint can move (zero n^T J_o, e.g. on a fixed base link) are relaxed as well.
The number of rows is fixed (``max_rows``, default: every candidate pair): pairs beyond d_i are relaxed rows
(−inf lower bound), so a solver kept alive across steps sees the same problem size and warm-starts.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from .._checks import LazyList, positive
from ..exceptions import InvalidInputError
from .base import Constraint, ConstraintRows, StepContext, unbounded

if TYPE_CHECKING:
    from ..state import State


class CollisionConstraint(Constraint):
    """Hard collision avoidance: d_s safety distance (m), d_i influence (m), ξ the approach-rate gain (m/s)."""

    name = "collision"

    def __init__(self, d_s: float = 0.05, d_i: float = 0.3, xi: float = 0.5, max_rows: int | None = None) -> None:
        self.d_s = positive(d_s, "CollisionConstraint.d_s", allow_zero=True)
        self.d_i = positive(d_i, "CollisionConstraint.d_i")
        if self.d_i <= self.d_s:
            raise InvalidInputError(f"CollisionConstraint: d_i ({d_i} m) must exceed d_s ({d_s} m)")
        self.xi = positive(xi, "CollisionConstraint.xi")
        self.max_rows = max_rows
        self._names: dict[tuple[str, str], str] = {}
        self._inactive: list[str] = []

    def rows(self, state: State, context: StepContext) -> ConstraintRows:
        G, lower, upper, names = self.damper(state)
        return ConstraintRows(G, lower, upper, names)

    def damper(self, state: State) -> tuple[np.ndarray, np.ndarray, np.ndarray, Sequence[str]]:
        """(G, lower, upper, names) of this step: one damper row per pair within d_i, then relaxed rows up to
        ``max_rows`` (default every candidate pair). Rows of points no joint moves are relaxed."""
        pairs = state.pair_count()
        size = max(pairs, self.max_rows or 0)
        G, lower, rows, links, obstacles = state._damper_rows(self.d_s, self.d_i, self.xi, size)
        k = rows.shape[0]
        if self.max_rows is not None and max(k, self.max_rows) < size:  # fewer rows than candidate pairs asked
            size = max(k, self.max_rows)
            G, lower = G[:size], lower[:size]
        return G, lower, unbounded(size), LazyList(lambda: self._row_names(rows, links, obstacles, size - k), size)

    def _row_names(self, rows: np.ndarray, links: list[str], obstacles: list[str], inactive: int) -> list[str]:
        """``collision:<link>-<obstacle>`` per active row (pair indices ``rows``), then ``collision:inactive[i]``
        (cached strings)."""
        cache = self._names
        names = []
        for pair in ((links[r], obstacles[r]) for r in rows):
            name = cache.get(pair)
            if name is None:
                name = cache[pair] = f"collision:{pair[0]}-{pair[1]}"
            names.append(name)
        while len(self._inactive) < inactive:
            self._inactive.append(f"collision:inactive[{len(self._inactive)}]")
        return names + self._inactive[:inactive]
