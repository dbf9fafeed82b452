"""What the status of a closed form or paper controller says about its q̇: damped, unprotected, too fast.

``tq.solve`` runs ``assess`` after every closed form ("pinv" ... "pwdls") and paper controller ("ex", "ap",
"primary", "smooth"). It never changes a safe q̇ and never hides an unsafe one:

- ``singular``: the robust inverses (``taskqp.solvers.closed_form.VariableDamping``) damped or truncated a
  direction that carried part of a level's requested velocity; ``info["singular"]`` names the tasks (and, for
  the scalar ``(J_do N)#`` of (17), the critical point), σ_min and the lost velocity.
- ``unprotected``: a critical point of an AvoidanceTask inside its critical distance d_m that q̇ moves away
  at less than ``UNPROTECTED_FRACTION`` of its avoiding speed ẋ_o (15) (a zero row such as the base column, a
  row in the null space of the main task, or a truncated term), or whose distance still shrinks because the
  obstacle approaches faster than q̇ moves the point away (n^T J_o q̇ < n^T v_obstacle), or that is already
  closer than the task's stop distance d_b (in contact, d ≤ 0, when d_b is None) however fast it now retreats:
  the avoidance did not keep it out; ``info["unprotected"]``.
- ``over_limits``: some |q̇_i| above ``OVER_LIMITS_FACTOR`` × the robot's velocity limit v_max,i (a command no
  velocity-controlled arm can follow); ``info["over_limits"]`` maps every joint above v_max,i (1×, also when
  the status stays "ok") to |q̇_i|/v_max,i. With ``scale_to_limits=True`` a q̇ above the limits is instead
  divided by the largest ratio (its direction kept, every joint within its limit): status ``scaled``,
  ``info["scaled"]`` the divisor. Given the previous command ``qdot_previous`` and the period dt, it then also
  moves from the previous command toward that q̇ by the largest fraction s ≤ 1 of the change that keeps every
  |Δq̇_i| ≤ a_max,i dt (the direction of the change kept; both ends inside the velocity limits, so every point
  between is too): status ``scaled``, ``info["rate_limited"]`` = s. The command is then one a velocity-
  controlled arm can follow, and the unprotected test judges that command, not the unlimited one.

The most severe condition is the status (unprotected > singular > over_limits > scaled > ok); ``info`` holds
all of them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ._checks import LazyList
from ._jit import kernel
from .exceptions import InvalidInputError
from .solvers.closed_form import ROBUST, VariableDamping
from .tasks.avoidance import AvoidanceTask, AvoidanceTerms

if TYPE_CHECKING:
    from .state import State
    from .tasks.base import Task, TaskTerms

#: A critical point inside d_m moving away at less than this fraction of ẋ_o (15) is reported unprotected.
UNPROTECTED_FRACTION = 0.01
#: |q̇_i| above this multiple of v_max,i gives status "over_limits" (info["over_limits"] lists from 1×).
OVER_LIMITS_FACTOR = 10.0
_SEVERITY = ("ok", "scaled", "over_limits", "singular", "unprotected")

__all__ = ["OVER_LIMITS_FACTOR", "UNPROTECTED_FRACTION", "assess", "robust_policy", "speed_status",
           "unprotected_points"]


def robust_policy(robust: bool | VariableDamping) -> VariableDamping | None:
    """``solve(robust=...)``: True → the default ``ROBUST``, False → None (exact forms), or a VariableDamping."""
    if robust is True:
        return ROBUST
    if robust is False:
        return None
    if isinstance(robust, VariableDamping):
        return robust
    raise InvalidInputError(f"robust: expected True, False or a VariableDamping, received {robust!r}")


def unprotected_points(state: State, qdot: np.ndarray, levels: list[list[Task]],
                       terms: list[list[TaskTerms]]) -> Sequence[dict[str, Any]]:
    """Critical points inside d_m of an AvoidanceTask of the stack that ``qdot`` moves away at less than
    ``UNPROTECTED_FRACTION`` of their avoiding speed, or slower than the obstacle approaches them (the distance
    shrinks), or that lie inside the stop distance d_b (d ≤ 0 without one): link, obstacle, distance (m), rate
    n^T J_o q̇ (m/s), the obstacle's approach speed n^T v (m/s), avoiding speed (m/s). A list-like sequence whose
    dicts are made on first access."""
    found: list[tuple[str, Any, np.ndarray, np.ndarray, np.ndarray]] = []
    count = 0
    for level, level_terms in zip(levels, terms, strict=True):
        for task, t in zip(level, level_terms, strict=True):
            cs = getattr(t, "critical", None)
            if not isinstance(task, AvoidanceTask) or cs is None or not len(cs):
                continue
            speed = t.velocity if t.rows_per_point == 1 else task.desired_speeds(cs)  # type: ignore[attr-defined]
            rate = np.empty(len(cs))
            floor = 0.0 if task.d_b is None else float(task.d_b)
            flagged = _slow_points(cs.distance, task.d_m, floor, cs.jacobian_1d, qdot, speed, cs.normal,
                                   cs.obstacle_velocity, UNPROTECTED_FRACTION, rate)
            if flagged.size:
                found.append((task.name, cs, flagged, rate, speed))
                count += flagged.size
    if not count:
        return []

    def points() -> list[dict[str, Any]]:
        return [{"task": name, "link": cs.links[i], "obstacle": cs.obstacles[i], "distance": float(cs.distance[i]),
                 "rate": float(rate[i]), "approach": float(cs.normal[i] @ cs.obstacle_velocity[i]),
                 "avoiding_speed": float(speed[i])}
                for name, cs, flagged, rate, speed in found for i in flagged]

    return LazyList(points, count)


@kernel
def _slow_points(distance: np.ndarray, d_m: float, floor: float, rows: np.ndarray, qdot: np.ndarray,
                 speed: np.ndarray, normal: np.ndarray, obstacle_velocity: np.ndarray, fraction: float,
                 rate: np.ndarray) -> np.ndarray:
    """Indices of the points with d < d_m whose rate n^T J_o q̇ (written into ``rate`` for them, m/s) is below
    ``fraction`` × their avoiding speed or below the obstacle's approach speed n^T v_obstacle (the distance rate
    n^T J_o q̇ − n^T v_obstacle is negative), or whose distance is at most ``floor`` (m); one compiled pass."""
    flagged = np.empty(distance.shape[0], dtype=np.int64)
    count = 0
    for i in range(distance.shape[0]):
        if not distance[i] < d_m:
            continue
        r = 0.0
        for c in range(qdot.shape[0]):
            r += rows[i, c] * qdot[c]
        rate[i] = r
        approach = normal[i, 0] * obstacle_velocity[i, 0] + normal[i, 1] * obstacle_velocity[i, 1] \
            + normal[i, 2] * obstacle_velocity[i, 2]
        if r < fraction * speed[i] or r < approach or distance[i] <= floor:
            flagged[count] = i
            count += 1
    return flagged[:count]


def _change_fraction(qdot: np.ndarray, previous: np.ndarray, step_limit: np.ndarray) -> float:
    """The largest s in [0, 1] with |s (q̇_i − q̇_prev,i)| ≤ step_limit_i (rad/s) for every joint."""
    change = _worst_ratio(qdot - previous, step_limit)
    return 1.0 if not change > 1.0 else 1.0 / change


@kernel
def _worst_ratio(qdot: np.ndarray, v_max: np.ndarray) -> float:
    """max_i |q̇_i| / v_max,i (0 for an empty q̇)."""
    worst = 0.0
    for i in range(qdot.shape[0]):
        worst = max(worst, abs(qdot[i]) / v_max[i])
    return worst


def _named(report: list[dict[str, Any]], names: list[list[str]], terms: list[list[TaskTerms]]
           ) -> Sequence[dict[str, Any]]:
    """The solvers' report entries (level and row indices) with task names and, per row, the critical point
    (made on first access)."""
    return LazyList(lambda: _name_entries(report, names, terms), len(report))


def _name_entries(report: list[dict[str, Any]], names: list[list[str]], terms: list[list[TaskTerms]]
                  ) -> list[dict[str, Any]]:
    avoid = next((t for level in terms for t in level if isinstance(t, AvoidanceTerms)), None)
    out = []
    for entry in report:
        level = entry["level"]
        named = {"tasks": names[level] if level < len(names) else [], "sigma_min": entry["sigma_min"],
                 "lost": entry["lost"]}
        row = entry.get("row")
        if row is not None and avoid is not None and avoid.critical is not None:
            cs = avoid.critical
            named["point"] = f"{cs.links[row]}-{cs.obstacles[row]}"
            named["distance"] = float(cs.distance[row])
        out.append(named)
    return out


def assess(state: State, qdot: np.ndarray, levels: list[list[Task]], terms: list[list[TaskTerms]],
           report: list[dict[str, Any]], names: list[list[str]], scale_to_limits: bool,
           info: dict[str, Any], qdot_previous: np.ndarray | None = None, dt: float = 0.0
           ) -> tuple[np.ndarray, str]:
    """Status of a closed-form q̇ (see the module docstring); fills ``info``, scales q̇ when asked (into the
    velocity limits, and with ``qdot_previous`` (rad/s) and ``dt`` (s) into the acceleration limits)."""
    if not math.isfinite(float(qdot.sum())):
        return qdot, "ok"  # solve() replaces a non-finite q̇ by zero with status "failed"
    found = ["ok"]
    if report:
        info["singular"] = _named(report, names, terms)
        found.append("singular")
    qdot, speed = speed_status(state, qdot, scale_to_limits, info, "ok", qdot_previous, dt)
    found.append(speed)
    unprotected = unprotected_points(state, qdot, levels, terms)
    if unprotected:
        info["unprotected"] = unprotected
        found.append("unprotected")
    return qdot, max(found, key=_SEVERITY.index)


def speed_status(state: State, qdot: np.ndarray, scale_to_limits: bool, info: dict[str, Any],
                 status: str = "ok", qdot_previous: np.ndarray | None = None, dt: float = 0.0
                 ) -> tuple[np.ndarray, str]:
    """``qdot`` against the robot's velocity limits: unchanged and ``status`` when within them; else divided
    by the largest |q̇_i|/v_max,i ("scaled") when ``scale_to_limits``, or listed in ``info["over_limits"]``,
    with status "over_limits" above ``OVER_LIMITS_FACTOR`` × v_max. With ``scale_to_limits``,
    ``qdot_previous`` (rad/s) and ``dt`` > 0 (s), the scaled q̇ is then reached from ``qdot_previous`` within
    the acceleration limits (see the module docstring)."""
    worst = _worst_ratio(qdot, state.robot.v_max)
    if scale_to_limits:
        if worst > 1.0:
            info["scaled"] = worst
            qdot = qdot / worst
            status = max(status, "scaled", key=_SEVERITY.index)
        if qdot_previous is not None and dt > 0.0:
            fraction = _change_fraction(qdot, qdot_previous, state.robot.a_max * dt)
            if fraction < 1.0:
                info["rate_limited"] = fraction
                qdot = qdot_previous + fraction * (qdot - qdot_previous)
                status = max(status, "scaled", key=_SEVERITY.index)
                worst = _worst_ratio(qdot, state.robot.v_max)
                if worst > 1.0:  # only when qdot_previous itself was above the limits
                    info["scaled"] = info.get("scaled", 1.0) * worst
                    qdot = qdot / worst
        return qdot, status
    if not worst > 1.0:
        return qdot, status
    ratio = np.abs(qdot) / state.robot.v_max
    joints = state.robot.joint_names
    info["over_limits"] = {joints[i] if i < len(joints) else str(i): float(ratio[i])
                           for i in np.flatnonzero(ratio > 1.0)}
    return qdot, max(status, "over_limits", key=_SEVERITY.index) if worst > OVER_LIMITS_FACTOR else status
