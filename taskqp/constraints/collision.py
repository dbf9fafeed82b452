"""CollisionConstraint: the velocity damper on every critical point within d_i.

``n^T J_o q̇ ≥ −ξ (d − d_s)/(d_i − d_s) + n^T v_obstacle``: the distance may shrink no faster than a rate that
vanishes at the safety distance d_s, so d ≥ d_s is kept (Faverjon–Tournassoud). Moving obstacles enter with
their velocity; self-collision pairs (``State(..., self_collision=True)``) with the other link's motion.
Rows of points that no joint can move (|n^T J_o| < 1e-9 m/rad, e.g. the base column, which joint 1 turns about
its own axis) are relaxed as well; when such a point is inside d_s it is listed in ``ConstraintRows.unprotected``
(and ``last_unprotected``): link, obstacle, distance (m), so that a solver reports status "unprotected".

``reaction_time`` T_r > 0 (s) makes the protection speed-aware (the paper's d_b, ISO/TS 15066 speed and
separation monitoring): each pair's d_s and d_i grow by ``v_h (T_r + T_s) + v_r T_r + v_r²/(2 a_r)``, with the
obstacle's approach speed v_h (m/s), the robot point's approach speed v_r from the previous q̇ (m/s), the point's
largest deceleration a_r = Σ|n^T J_o|_c a_max,c from the joint acceleration limits (rad/s², default
``robot.a_max``) and its stopping time T_s = v_r/a_r (s); see ``taskqp._pair_kernels.damper_rows``.
``lookahead`` (a few horizons τ in s, e.g. ``(0.1, 0.25, 0.5)``; empty = off) adds foresight of the moving
obstacles' paths: per horizon, one row per robot–obstacle pair at the obstacle's position τ ahead (moved on at
its present velocity), the arm where it is, ``n_τ^T J_o q̇ ≥ (d_s − d_τ)/τ`` while the predicted distance d_τ is
below d_i and the obstacle still approaches the point there (n_τ^T v > 0; one that would be receding has
passed the point by, or through it, and its predicted normal would point back at the obstacle as it comes):
the pair keeps d_s at t + τ if the arm holds this q̇ (``State._lookahead_rows``). A point that meets
the obstacle later, or on a side the present normal does not show, starts moving before the present damper
sees it. The rows are named ``collision:<link>-<obstacle>@<τ>s``; their slacks weigh ``LOOKAHEAD_WEIGHT`` × the
urgency of their predicted distance. They are predictions: a relaxed one is reported in ``info["relaxed"]``,
never as unprotected.
The number of rows is fixed (``max_rows``, default: every candidate pair): pairs beyond d_i are relaxed rows
(−inf lower bound), so a solver kept alive across steps sees the same problem size and warm-starts.
When the rows cannot all hold, the solvers relax them to their least weighted violation; a pair's weight
(``ConstraintRows.relax_weights``) grows as it nears d_s (``URGENCY_SCALE``, ``URGENCY_FLOOR``), so that the
pairs about to be breached keep their rate before those with room to spare.

The fused step (``tq.Controller``, and ``tq.solve`` for built-in stacks: ``solvers.fused.FusedRows.run_state``)
writes the same rows with the same kernel (``damper_rows``) inside its compiled call, without ``reaction_time``
or ``lookahead``;
a step with a pair inside d_s, or with speed margins, is left to :meth:`damper` and the general path.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from .._checks import Checked, LazyList, as_vector, positive
from ..exceptions import InvalidInputError
from .base import Constraint, ConstraintRows, StepContext, unbounded

if TYPE_CHECKING:
    from ..state import State


#: When the rows cannot all hold, a pair's slack weighs max(1, URGENCY_SCALE / (d − d_s + URGENCY_FLOOR)) (m / m):
#: the least violation gives up rate on the pairs with room to spare before those about to reach d_s.
URGENCY_SCALE = 0.5
URGENCY_FLOOR = 0.002
#: The slack weight of a look-ahead row relative to a present row at the same distance: a look-ahead row binds
#: while every row can hold and, when they cannot, gives way to the present rows first (measured on the
#: campaign's lwr episodes with 1-10 obstacles: at weight 1 the predictions took rate from the pairs about to
#: be breached, and first breaches on points that could outrun their obstacle rose from 86 to 152 of 722).
LOOKAHEAD_WEIGHT = 0.01
#: The longest look-ahead horizon accepted, s.
MAX_LOOKAHEAD = 5.0


class CollisionConstraint(Constraint):
    """Hard collision avoidance: d_s safety distance (m), d_i influence (m), ξ the approach-rate gain (m/s);
    ``reaction_time`` (s, 0 = off) grows d_s and d_i with the approach speed and the braking distance, with the
    joint acceleration limits ``a_max`` (rad/s², scalar or per joint; default: the robot's ``a_max``);
    ``lookahead`` (s, horizons; empty = off) adds rows at the moving obstacles' predicted positions."""

    name = "collision"

    def __init__(self, d_s: float = 0.05, d_i: float = 0.3, xi: float = 0.5, max_rows: int | None = None,
                 reaction_time: float = 0.0, a_max: float | np.ndarray | None = None,
                 lookahead: Sequence[float] | float = ()) -> None:
        self.d_s = d_s
        self.d_i = d_i
        self.xi = xi
        self.max_rows = max_rows
        self.reaction_time = reaction_time
        self.a_max = a_max
        self.lookahead = lookahead
        #: The points of the last ``damper`` call that lie inside d_s (plus their margin) on relaxed rows.
        self.last_unprotected: list[dict[str, Any]] = []
        self.last_relax_weights: np.ndarray | None = None
        self._names: dict[tuple[str, str], str] = {}
        self._inactive: list[str] = []

    def _check_d_s(self, value: float) -> float:
        d_s = positive(value, "CollisionConstraint.d_s", allow_zero=True)
        d_i = self.__dict__.get("d_i")
        if d_i is not None and d_i <= d_s:
            raise InvalidInputError(f"CollisionConstraint: d_i ({d_i} m) must exceed d_s ({value} m)")
        return d_s

    def _check_d_i(self, value: float) -> float:
        d_i = positive(value, "CollisionConstraint.d_i")
        d_s = self.__dict__.get("d_s")
        if d_s is not None and d_i <= d_s:
            raise InvalidInputError(f"CollisionConstraint: d_i ({value} m) must exceed d_s ({d_s} m)")
        return d_i

    #: Safety distance d_s (m, >= 0, below d_i) that the damper keeps.
    d_s = Checked(_check_d_s)
    #: Influence distance d_i (m, above d_s) beyond which a pair's row is relaxed.
    d_i = Checked(_check_d_i)
    #: Approach-rate gain ξ (m/s, > 0).
    xi = Checked(lambda _, value: positive(value, "CollisionConstraint.xi"))
    #: Number of rows (None: one per candidate pair).
    max_rows = Checked(lambda _, value: _row_count(value))
    reaction_time = Checked(lambda _, value: positive(value, "CollisionConstraint.reaction_time", allow_zero=True))
    #: Joint acceleration limits (rad/s², > 0; None: the robot's ``a_max``).
    a_max = Checked(lambda _, value: None if value is None else _acceleration(value))
    #: Look-ahead horizons (s, each in (0, MAX_LOOKAHEAD]; a sorted tuple, empty = off).
    lookahead = Checked(lambda _, value: _horizons(value))

    def rows(self, state: State, context: StepContext) -> ConstraintRows:
        G, lower, upper, names = self.damper(state, context)
        return ConstraintRows(G, lower, upper, names, unprotected=self.last_unprotected,
                              relax_weights=self.last_relax_weights)

    def damper(self, state: State, context: StepContext | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, Sequence[str]]:
        """(G, lower, upper, names) of this step: one damper row per pair within d_i, then relaxed rows up to
        ``max_rows`` (default every candidate pair). Rows of points no joint moves are relaxed and, inside d_s,
        listed in ``last_unprotected``. The speed margins use ``context.qdot_previous`` (none: v_r = 0)."""
        pairs = state.pair_count()
        size = max(pairs, self.max_rows or 0)
        previous, a_max = None, None
        if self.reaction_time > 0.0:
            nv = state.robot.nv
            a_max = _per_joint(state.robot.a_max if self.a_max is None else self.a_max, nv)
            if context is not None and context.qdot_previous is not None:
                previous = np.ascontiguousarray(as_vector(context.qdot_previous, nv, "qdot_previous (rad/s)"))
        G, lower, rows, links, obstacles, distance, margin = state._damper_rows(
            self.d_s, self.d_i, self.xi, size, previous, a_max, self.reaction_time)
        k = rows.shape[0]
        relaxed = lower[:k] == -math.inf  # a plain comparison: np.isneginf costs several µs per step
        self.last_unprotected = [] if not relaxed.any() else [
            {"link": links[rows[i]], "obstacle": obstacles[rows[i]], "distance": float(distance[i]),
             "margin": float(margin[i])}
            for i in np.flatnonzero(relaxed & (distance < self.d_s + margin))]
        if self.max_rows is not None and max(k, self.max_rows) < size:  # fewer rows than candidate pairs asked
            size = max(k, self.max_rows)
            G, lower = G[:size], lower[:size]
        weights = np.ones(G.shape[0])
        weights[:k] = _urgency(distance[:k], self.d_s)
        names: Sequence[str] = LazyList(lambda: self._row_names(rows, links, obstacles, size - k), size)
        if self.lookahead:
            G, lower, weights, names = self._with_lookahead(state, G, lower, weights, names, links, obstacles)
        self.last_relax_weights = weights
        return G, lower, unbounded(G.shape[0]), names

    def _with_lookahead(self, state: State, G: np.ndarray, lower: np.ndarray, weights: np.ndarray,
                        names: Sequence[str], links: Sequence[str], obstacles: Sequence[str]
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, Sequence[str]]:
        """The present rows followed, per horizon of ``lookahead``, by one block of look-ahead rows (one row per
        robot–obstacle pair; the inactive ones relaxed), their slack weights and names."""
        blocks_G, blocks_lower, blocks_w, blocks_names = [G], [lower], [weights], [names]
        for tau in self.lookahead:
            G_tau, lower_tau, rows, predicted = state._lookahead_rows(tau, self.d_s, self.d_i)
            per = G_tau.shape[0]
            w = np.ones(per)
            w[:len(rows)] = LOOKAHEAD_WEIGHT * _urgency(predicted, self.d_s)
            blocks_G.append(G_tau)
            blocks_lower.append(lower_tau)
            blocks_w.append(w)
            blocks_names.append(self._ahead_names(tau, rows, links, obstacles, per))
        total = sum(len(block) for block in blocks_names)
        return (np.vstack(blocks_G), np.concatenate(blocks_lower), np.concatenate(blocks_w),
                LazyList(lambda: [name for block in blocks_names for name in block], total))

    @staticmethod
    def _ahead_names(tau: float, rows: np.ndarray, links: Sequence[str], obstacles: Sequence[str], size: int
                     ) -> Sequence[str]:
        """``collision:<link>-<obstacle>@<τ>s`` per active look-ahead row, then ``collision:ahead<τ>s[i]``."""
        return LazyList(lambda: [f"collision:{links[r]}-{obstacles[r]}@{tau:g}s" for r in rows]
                        + [f"collision:ahead{tau:g}s[{i}]" for i in range(size - len(rows))], size)

    def _row_names(self, rows: np.ndarray, links: Sequence[str], obstacles: Sequence[str], inactive: int
                   ) -> list[str]:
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


def _urgency(distance: np.ndarray, d_s: float) -> np.ndarray:
    """Slack weights max(1, URGENCY_SCALE / (d − d_s + URGENCY_FLOOR)) of rows at distances ``distance`` (m)."""
    return np.maximum(1.0, URGENCY_SCALE / (np.maximum(distance - d_s, 0.0) + URGENCY_FLOOR))


def _horizons(value: Sequence[float] | float) -> tuple[float, ...]:
    """``lookahead``: finite horizons in (0, MAX_LOOKAHEAD] s (one number: one horizon), as a sorted tuple
    without repeats."""
    values: Any = (value,) if isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(
        value, bool) else value
    try:
        horizons = [float(v) for v in values]
    except (TypeError, ValueError):
        raise InvalidInputError(f"CollisionConstraint.lookahead: expected a sequence of horizons in s, received "
                                f"{value!r}") from None
    bad = [h for h in horizons if not (math.isfinite(h) and 0.0 < h <= MAX_LOOKAHEAD)]
    if bad:
        raise InvalidInputError(f"CollisionConstraint.lookahead: each horizon must lie in (0, {MAX_LOOKAHEAD:g}] s, "
                                f"received {bad}")
    return tuple(sorted(set(horizons)))


def _row_count(value: int | None) -> int | None:
    """``max_rows``: None or a whole number >= 0."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise InvalidInputError(f"CollisionConstraint.max_rows: expected None (one row per candidate pair) or a "
                                f"whole number >= 0, received {value!r}")
    return int(value)


def _acceleration(a_max: float | np.ndarray) -> np.ndarray:
    """Joint acceleration limits (rad/s²) as a finite positive vector (a scalar gives one entry)."""
    a = as_vector(np.atleast_1d(np.asarray(a_max, dtype=float)), None, "CollisionConstraint.a_max")
    if np.any(a <= 0):
        raise InvalidInputError(f"CollisionConstraint.a_max must be > 0 rad/s^2, received {a}")
    return a


def _per_joint(a_max: np.ndarray, nv: int) -> np.ndarray:
    if a_max.size == 1:
        return np.full(nv, float(a_max[0]))
    if a_max.size != nv:
        raise InvalidInputError(f"CollisionConstraint.a_max: expected 1 or {nv} values, received {a_max.size}")
    return np.ascontiguousarray(a_max, dtype=float)
