"""Could the arm have avoided a breach? Judgments of the campaign's first breaches against what the arm can do.

Three tests, from the cheapest to the most complete:

- ``joint_retreat_margin``: one joint velocity within the velocity limits that opens every near pair at once,
  at the breach (an LP).
- ``avoidable_from_rest``: the breaching pair alone, from rest at the episode's start, within the velocity and
  acceleration limits (a closed form), with the point's Jacobian *at the breach*.
- ``search_avoiding_motion`` (run by the campaign on every ``wqp``/``hqp`` first breach on a movable point): a
  witness, a joint motion from rest, within the position, velocity and acceleration limits, that keeps *every*
  movable pair beyond d_s until the breaching obstacle has passed, found by sequential linear programming on the
  exact distances and verified on a fine time grid.

The first two judge the configuration the controller reached: they are optimistic about that configuration
only. An earlier, different motion changes which point meets the obstacle and how fast it can retreat, so a
breach they call unavoidable may still have a witness (the README's single-obstacle table shows 13 with the
speed-scaled option, nearly all on lwr_link_3 by the shoulder).
A motion found is a proof that the breach was avoidable; none found is evidence, not proof, that it was not.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

import taskqp as tq

#: A point is *movable* when |n^T J_o| exceeds this (m/rad): some joint moves it along the normal.
MOVABLE_THRESHOLD = 1e-3
#: A joint this close (rad) to a position limit counts as held there when judging whether a breach was avoidable.
JOINT_LIMIT_TOLERANCE = 1e-3
#: ``search_avoiding_motion``: the motion's knot spacing (s; q̇ is constant between knots), the pairs each
#: linear program keeps (those within d_s + this at the current iterate, m), the first trust region (rad per
#: joint and knot around the iterate), the margin its programs aim at beyond d_s (m, also the allowance for the
#: motion between knots), the verification's time step (s) and the number of linearizations.
SEARCH_KNOT = 0.01
SEARCH_RELEVANCE = 0.15
SEARCH_TRUST = 0.3
SEARCH_MARGIN = 0.002
SEARCH_CHECK_STEP = 0.002
SEARCH_ITERATIONS = 30
#: The search's horizon ends this long (s) after the breaching obstacle's closest approach to the breaching point
#: (or after the breach, for a static obstacle): time for the arm to brake from its velocity limit.
PASS_HOLD = 0.2


def _finite_or(values: np.ndarray, fallback: float) -> np.ndarray:
    return np.where(np.isfinite(values), values, fallback)


def joint_retreat_margin(state: tq.State, velocities: dict[str, np.ndarray], v_max: np.ndarray, near: float
                         ) -> float | None:
    """The largest rate (m/s) at which one joint velocity within the velocity limits opens every robot–obstacle
    pair closer than ``near`` (m) at once, relative to its obstacle: max t subject to n_iᵀ(J_i q̇ − v_i) ≥ t and
    |q̇| ≤ v_max (a linear program, HiGHS). ≥ 0: the arm could have outrun all its near obstacles together; < 0:
    no motion within the limits opens them all. None when no pair is that near or the program fails."""
    from scipy.optimize import linprog

    cs = state.critical_set(near)
    rows = [i for i, name in enumerate(cs.obstacles) if name in velocities]
    if not rows:
        return None
    nv = state.robot.nv
    approach = np.array([cs.normal[i] @ velocities[cs.obstacles[i]] for i in rows])  # n_iᵀ v_i, m/s
    A = np.hstack([-cs.jacobian_1d[rows], np.ones((len(rows), 1))])                  # −n_iᵀJ_i q̇ + t ≤ −n_iᵀv_i
    bounds = [(-v, v) for v in _finite_or(v_max, 1e3)] + [(None, 1e3)]
    cost = np.zeros(nv + 1)
    cost[-1] = -1.0
    result = linprog(cost, A_ub=A, b_ub=-approach, bounds=bounds, method="highs")
    return float(result.x[-1]) if result.status == 0 else None


def free_to_retreat(state: tq.State, rate: np.ndarray) -> np.ndarray:
    """(nv,) bool: the joints that may still move the way that opens the pair, given its rate n^T J_o (m/rad): not
    within JOINT_LIMIT_TOLERANCE (rad) of the position limit on that side. Every joint when q has another size
    than q̇ (a configuration that is not one angle per joint)."""
    robot, q = state.robot, state.q
    if robot.nq != robot.nv:
        return np.ones(robot.nv, dtype=bool)
    return np.where(rate > 0.0, q < robot.q_max - JOINT_LIMIT_TOLERANCE, q > robot.q_min + JOINT_LIMIT_TOLERANCE)


def avoidable_from_rest(rate: np.ndarray, approach: float, v_max: np.ndarray, a_max: np.ndarray,
                        start_distance: float | None, d_s: float) -> dict[str, Any]:
    """Whether a point could have kept a pair at d_s (m), judged for that pair alone: the arm starts at rest,
    the obstacle approaches at ``approach`` (m/s, along the normal), and the point, through the joints of
    ``rate`` n^T J_o (m/rad; 0 for a joint held at its position limit), retreats at most at Σ_c |n^T J_o,c|
    v_max,c (m/s) and accelerates at most at Σ_c |n^T J_o,c| a_max,c (m/s²). Matching the approach speed from rest
    closes the gap by v²/(2a) (``catch_up_distance``, m), so the breach was avoidable when the point could
    outrun the obstacle and the pair's distance at the start (``start_distance``) exceeded d_s by at least that.
    Optimistic for the configuration reached (the other obstacles and tasks, the Jacobian's change and the time
    the controller takes to see the approach are left out), not for the motion: from another configuration the
    point might have retreated faster, so a breach it calls unavoidable may still have a witness
    (``search_avoiding_motion``)."""
    speed = float(np.abs(rate) @ _finite_or(v_max, 0.0))  # m/s
    accel = float(np.abs(rate) @ _finite_or(a_max, 0.0))  # m/s²
    catch_up = 0.0  # m; an obstacle moving away needs no catching up
    if approach > 0.0:
        catch_up = approach * approach / (2.0 * accel) if accel > 0.0 else float("inf")
    avoidable = None if start_distance is None else bool(speed >= approach and start_distance - d_s >= catch_up)
    return {"retreat_speed_free": speed, "retreat_accel": accel,
            "catch_up_distance": catch_up if np.isfinite(catch_up) else None,
            "start_distance": start_distance, "avoidable_from_rest": avoidable}


def movable(rate: np.ndarray) -> bool:
    """A pair some joint can open: |n^T J_o| above MOVABLE_THRESHOLD (m/rad)."""
    return float(np.linalg.norm(rate)) > MOVABLE_THRESHOLD


def _movable_pairs(state: tq.State, place: Callable[[float], None], t: float, q: np.ndarray, near: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The distances (m) and rates n^T J_o (m/rad) of the movable pairs closer than ``near`` (m) at time ``t`` (s)
    and configuration ``q``."""
    place(t)
    state.update(q)
    cs = state.critical_set(near)
    keep = np.array([movable(rate) for rate in cs.jacobian_1d], dtype=bool)
    return cs.distance[keep], cs.jacobian_1d[keep]


def _min_distance(state: tq.State, place: Callable[[float], None], t: float, q: np.ndarray, near: float) -> float:
    """The smallest distance (m) over every movable pair at time ``t`` (s) and configuration ``q``; ``near`` when
    none is closer."""
    distance, _ = _movable_pairs(state, place, t, q, near)
    return float(distance.min()) if len(distance) else near


def _motion_program(robot: tq.Robot, q0: np.ndarray, Q: np.ndarray, pairs: list[tuple[np.ndarray, np.ndarray]],
                    tau: float, trust: float, v_max: np.ndarray, a_max: np.ndarray, d_s: float) -> np.ndarray | None:
    """One linear program of ``search_avoiding_motion`` around the knots ``Q`` ((N + 1) × nv, Q[0] = q0): the
    knot velocities U (N × nv) and positions P_k = q_k − q0 (k = 1..N) with P_k = P_{k−1} + τ U_{k−1},
    |U| ≤ v_max, |U_k − U_{k−1}| ≤ a_max τ (U_{−1} = 0), q0 + P_k within the position limits and within
    ``trust`` of Q[k], and the movable pairs of each knot linearized at Q[k] (``pairs[k]``: distances d and rates
    nᵀJ, ``_movable_pairs``), d + nᵀJ (P_k − (Q[k] − q0)) ≥ d_s + SEARCH_MARGIN + m; maximises m ≤
    SEARCH_MARGIN. The new knots, or None."""
    from scipy.optimize import linprog
    from scipy.sparse import coo_array

    N, nv = Q.shape[0] - 1, robot.nv
    n_u = N * nv
    m_col = 2 * n_u
    rows: list[int] = []
    cols: list[int] = []
    vals: list[float] = []
    bound: list[float] = []
    for k in range(1, N + 1):  # pair rows: −nᵀJ P_k + m ≤ d − nᵀJ (Q[k] − q0) − d_s − margin
        for d, rate in zip(*pairs[k], strict=True):
            r = len(bound)
            rows += [r] * (nv + 1)
            cols += [*range(n_u + (k - 1) * nv, n_u + k * nv), m_col]
            vals += [*(-rate), 1.0]
            bound.append(d - rate @ (Q[k] - q0) - d_s - SEARCH_MARGIN)
    a_tau = _finite_or(a_max, 1e6) * tau
    for k in range(N):  # ±(U_k − U_{k−1}) ≤ a_max τ
        for j in range(nv):
            for sign in (1.0, -1.0):
                r = len(bound)
                rows += [r, r] if k else [r]
                cols += [k * nv + j, (k - 1) * nv + j] if k else [k * nv + j]
                vals += [sign, -sign] if k else [sign]
                bound.append(a_tau[j])
    A_ub = coo_array((vals, (rows, cols)), shape=(len(bound), m_col + 1)).tocsr()
    eq_rows: list[int] = []
    eq_cols: list[int] = []
    eq_vals: list[float] = []
    for k in range(1, N + 1):  # P_k − P_{k−1} − τ U_{k−1} = 0
        for j in range(nv):
            r = (k - 1) * nv + j
            eq_rows += [r, r, r] if k > 1 else [r, r]
            eq_cols += [n_u + r, r, n_u + r - nv] if k > 1 else [n_u + r, r]
            eq_vals += [1.0, -tau, -1.0] if k > 1 else [1.0, -tau]
    A_eq = coo_array((eq_vals, (eq_rows, eq_cols)), shape=(n_u, m_col + 1)).tocsr()
    low = np.maximum(_finite_or(robot.q_min, -1e6) - q0, Q[1:] - q0 - trust)
    high = np.minimum(_finite_or(robot.q_max, 1e6) - q0, Q[1:] - q0 + trust)
    high = np.maximum(high, low)
    v = np.tile(_finite_or(v_max, 1e3), N)
    bounds = np.column_stack([np.concatenate([-v, low.ravel(), [-1.0]]),
                              np.concatenate([v, high.ravel(), [SEARCH_MARGIN]])])
    cost = np.zeros(m_col + 1)
    cost[-1] = -1.0
    result = linprog(cost, A_ub=A_ub, b_ub=np.array(bound), A_eq=A_eq, b_eq=np.zeros(n_u), bounds=bounds,
                     method="highs")
    if result.status != 0:
        return None
    P = result.x[n_u:m_col].reshape(N, nv)
    return np.vstack([q0, q0 + P])


def pass_time(t: float, point: np.ndarray, centre: np.ndarray, velocity: np.ndarray) -> float:
    """When (s) an obstacle whose centre is at ``centre`` (m) at time ``t`` and moves at the constant ``velocity``
    (m/s) is closest to ``point`` (m): after that it recedes from it. ``t`` for a static obstacle."""
    speed2 = float(velocity @ velocity)
    return t if speed2 == 0.0 else t + max(0.0, float((point - centre) @ velocity) / speed2)


@dataclass(frozen=True)
class MotionSearch:
    """What ``search_avoiding_motion`` found: ``found`` (True: a motion keeps every movable pair beyond d_s,
    verified; False: none found; None: not searched), ``margin`` (the best motion's smallest distance minus d_s,
    m), the linearizations it took, and the best motion itself: knot times (s) and configurations (rad)."""

    found: bool | None
    margin: float | None
    iterations: int
    times: np.ndarray
    configurations: np.ndarray

    def row(self) -> dict[str, Any]:
        """The JSON-ready fields of a campaign row."""
        return {"avoiding_motion": self.found, "avoiding_margin": self.margin, "search_iterations": self.iterations}


def search_avoiding_motion(state: tq.State, place: Callable[[float], None], q0: np.ndarray, horizon: float,
                           v_max: np.ndarray, a_max: np.ndarray, d_s: float,
                           start: tuple[np.ndarray, np.ndarray] | None = None) -> MotionSearch:
    """Look for a witness that a breach of d_s (m) was avoidable: a joint motion from rest at ``q0`` (rad) over
    ``horizon`` (s), with q̇ constant between knots SEARCH_KNOT apart, within the position limits, ``v_max``
    (rad/s) and ``a_max`` (rad/s²), that keeps every movable robot–obstacle pair beyond d_s while ``place(t)``
    moves the obstacles where they are at time t. Sequential linear programming (``_motion_program``) from the
    motion ``start`` (times, configurations: the controller's own, sampled at the knots) and from rest, the better
    first: each iterate is judged on the exact distances at its knots, kept when its smallest distance grows and
    its trust region halved when it does not; a candidate whose knots all keep d_s is verified on a
    SEARCH_CHECK_STEP grid (q is exactly piecewise linear in t). Returns ``avoiding_motion`` (True: found and
    verified; False: none found) in a ``MotionSearch``; not searched (found None) for a configuration that is not
    one angle per joint."""
    robot = state.robot
    if robot.nq != robot.nv or horizon <= 0.0:
        return MotionSearch(None, None, 0, np.zeros(0), np.zeros((0, robot.nq)))
    N = max(1, int(np.ceil(horizon / SEARCH_KNOT)))
    tau = horizon / N
    near = d_s + SEARCH_RELEVANCE
    q0 = np.asarray(q0, float)

    def linearized(Q: np.ndarray) -> tuple[float, list[tuple[np.ndarray, np.ndarray]]]:
        """The knots' smallest margin over d_s (m) and their movable pairs, the next program's rows."""
        pairs = [_movable_pairs(state, place, k * tau, Q[k], near) for k in range(N + 1)]
        return min(float(d.min()) if len(d) else near for d, _ in pairs) - d_s, pairs

    Q = np.tile(q0, (N + 1, 1))
    best, pairs = linearized(Q)
    if start is not None:  # the controller's motion at the knots, if it keeps more distance than standing still
        times, configurations = start
        sampled = np.column_stack([np.interp(tau * np.arange(N + 1), times, configurations[:, j])
                                   for j in range(robot.nv)])
        sampled_margin, sampled_pairs = linearized(sampled)
        if sampled_margin > best:
            Q, best, pairs = sampled, sampled_margin, sampled_pairs
    trust, iterations, found = SEARCH_TRUST, 0, False
    while iterations < SEARCH_ITERATIONS:
        iterations += 1
        candidate = _motion_program(robot, q0, Q, pairs, tau, trust, v_max, a_max, d_s)
        if candidate is None:
            trust *= 0.5
            continue
        margin, candidate_pairs = linearized(candidate)
        if margin <= best:
            trust *= 0.5
            continue
        Q, best, pairs = candidate, margin, candidate_pairs
        if best >= 0.0:  # every knot keeps d_s: verify between them
            steps = max(1, int(np.ceil(tau / SEARCH_CHECK_STEP)))
            best = min(_min_distance(state, place, (k + s / steps) * tau, Q[k] + (s / steps) * (Q[k + 1] - Q[k]),
                                     near)
                       for k in range(N) for s in range(steps)) - d_s
            found = best >= 0.0
            if found:
                break
            trust *= 0.5
    return MotionSearch(found, best, iterations, tau * np.arange(N + 1), Q)
