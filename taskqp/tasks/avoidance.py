"""AvoidanceTask: one 1-D task per critical point within d_i, in the reduced operational space (eq. 14–20).

Row i asks ``J_do,i q̇ = ẋ_o,i`` with ``J_do = n_o^T J_o`` (14) and the avoiding velocity
``ẋ_o = min(α_v v_o, max_speed)`` (15–16) (plus the obstacle's approach speed along n_o when it moves): α_v grows
without bound as d → 0, the ceiling ``max_speed`` keeps the request within what an arm can do. α_h (18, corrected:
1 at d_m, 0 at d_i) blends the avoidance in or out, the weights (20) share it among several obstacles, and below
``d_b`` the end-effector task should halt. ``mode="3d"`` gives the full critical-point task (9–11): three rows
``J_o q̇ = ẋ_o n_o`` per critical point, for comparison. ``inequality=True`` turns the rows into
``J_do q̇ ≥ ẋ_o`` for the points inside d_m only (avoid only when needed; QP methods only).

Row weights are ``weight · α_h``: a critical point enters the weighted methods ("pwdls", "wqp") smoothly as it
crosses d_i and with full weight inside d_m, the weighted analogue of (26)–(31). In a level of "hqp" the weights
only trade rows of that level against each other: a row the level can meet is met in full however small its
weight, so there the entry is smooth only through the damping λ (use λ ≈ 0.05, or a CollisionConstraint).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .._checks import Checked, LazyList, positive
from ..exceptions import InvalidInputError
from ..methods import ALPHA_V_MIN_DISTANCE
from ._avoidance_kernel import ALPHA_H, ERROR, OBSTACLE_WEIGHT, ROW_WEIGHT, SPEED, avoidance_terms
from .base import Task, TaskTerms

if TYPE_CHECKING:
    from ..state import CriticalSet, State


@dataclass
class AvoidanceTerms(TaskTerms):
    """TaskTerms plus what the paper's controllers need per critical point."""

    critical: CriticalSet | None = None
    alpha_h: np.ndarray | None = None          # (K,) homogeneous-solution gains (18)
    obstacle_weights: np.ndarray | None = None  # (K,) weights of (20), sum 1
    rows_per_point: int = 1


class AvoidanceTask(Task):
    """Keep every robot link away from the obstacles (the paper's obstacle-avoidance task).

    d_m: critical distance (m) below which the robot is pushed away; d_i: influence distance (m) beyond which
    a critical point is ignored; v_o: nominal avoiding speed (m/s); d_b: stop distance (m) below which the main
    task halts (None: never); max_speed: ceiling of the avoiding speed α_v v_o (m/s, default 1.0: α_v v_o
    reaches it at d ≈ d_m/2 with v_o = 0.3 m/s, twice the 0.5 m/s of ISO 10218's reduced speed);
    reaction_time: T_r (s, 0 = off) by which the stop distance grows with each pair's approach speed, d_b + v_h T_r
    (v_h the obstacle's speed towards the robot point, m/s), so that a fast obstacle halts the main task earlier.
    """

    unit = "m"

    def __init__(self, d_m: float = 0.2, d_i: float = 0.4, v_o: float = 0.3, d_b: float | None = None,
                 weight: float = 1.0, mode: str = "1d", inequality: bool = False,
                 obstacle_velocity: bool = True, d_h: float | None = None, name: str = "avoidance",
                 max_speed: float = 1.0, reaction_time: float = 0.0) -> None:
        super().__init__(name, 0.0, weight)
        self.d_m = d_m
        self.d_i = d_i
        self.v_o = v_o
        self.max_speed = max_speed
        self.reaction_time = reaction_time
        self.d_b = d_b
        self.mode = mode
        self.d_h = d_h
        self.inequality = inequality
        self.obstacle_velocity = obstacle_velocity

    def _check_d_m(self, value: float) -> float:
        d_m = positive(value, f"{self.name}.d_m")
        d_i = self.__dict__.get("d_i")
        if d_i is not None and d_i <= d_m:
            raise InvalidInputError(f"{self.name}: the influence distance d_i ({d_i} m) must exceed d_m ({value} m)")
        if self.__dict__.get("_d_h_follows_d_m", False):
            self.__dict__["d_h"] = d_m
        return d_m

    def _check_d_i(self, value: float) -> float:
        d_i = positive(value, f"{self.name}.d_i")
        d_m = self.__dict__.get("d_m")
        if d_m is not None and d_i <= d_m:
            raise InvalidInputError(f"{self.name}: the influence distance d_i ({value} m) must exceed d_m ({d_m} m)")
        d_h = self.__dict__.get("d_h")
        if d_h is not None and d_h >= d_i:
            raise InvalidInputError(f"{self.name}: d_h ({d_h} m) must be below d_i ({value} m)")
        return d_i

    def _check_d_h(self, value: float | None) -> float:
        d_h = self.d_m if value is None else positive(value, f"{self.name}.d_h", allow_zero=True)
        if d_h >= self.d_i:
            raise InvalidInputError(f"{self.name}: d_h ({d_h} m) must be below d_i ({self.d_i} m)")
        self.__dict__["_d_h_follows_d_m"] = value is None
        return d_h

    def _check_mode(self, value: str) -> str:
        if value not in ("1d", "3d"):
            raise InvalidInputError(f"{self.name}: mode must be '1d' (eq. (14)) or '3d' (eq. (9)-(11)), "
                                    f"received {value!r}")
        return value

    #: Critical distance (m, > 0, below d_i) under which the robot is pushed away (eq. (15)).
    d_m = Checked(_check_d_m)
    #: Influence distance (m, above d_m and d_h) beyond which a critical point is ignored.
    d_i = Checked(_check_d_i)
    #: Distance (m, >= 0, below d_i) at and below which α_h = 1; (18) uses d_m (None: follow d_m). A smaller
    #: d_h lets the main task act partly inside d_m (a softer transition: closer approach, fewer local minima).
    d_h = Checked(_check_d_h)
    v_o = Checked(lambda task, value: positive(value, f"{task.name}.v_o", allow_zero=True))
    max_speed = Checked(lambda task, value: positive(value, f"{task.name}.max_speed"))
    reaction_time = Checked(lambda task, value: positive(value, f"{task.name}.reaction_time", allow_zero=True))
    d_b = Checked(lambda task, value: None if value is None else positive(value, f"{task.name}.d_b",
                                                                           allow_zero=True))
    mode = Checked(_check_mode)

    def critical(self, state: State) -> CriticalSet:
        """Critical points within the influence distance d_i."""
        return state.critical_set(self.d_i)

    def desired_speeds(self, cs: CriticalSet) -> np.ndarray:
        """ẋ_o,i = min(α_v v_o, max_speed) (15–16) plus the obstacle's speed towards the robot along n_o (m/s)."""
        return self._terms(cs)[:, SPEED]

    def _terms(self, cs: CriticalSet) -> np.ndarray:
        """Per critical point: speed, error, α_h, weight of (20), row weight (``_avoidance_kernel``)."""
        return avoidance_terms(cs.distance, cs.normal, cs.obstacle_velocity, self.d_m, self.d_h, self.d_i, self.v_o,
                               bool(self.obstacle_velocity), float(self.weight), ALPHA_V_MIN_DISTANCE,
                               float(self.max_speed))

    def compute_error(self, state: State) -> np.ndarray:
        """Penetration of the critical distance, max(d_m − d, 0) per critical point (m)."""
        return np.maximum(self.d_m - self.critical(state).distance, 0.0)

    def compute_jacobian(self, state: State) -> np.ndarray:
        return self.evaluate(state).jacobian

    def evaluate(self, state: State) -> AvoidanceTerms:
        cs = self.critical(state)
        if not len(cs):  # nothing within d_i: no rows (the common case away from obstacles)
            empty = np.zeros(0)
            self.last_error = empty
            return AvoidanceTerms(np.zeros((0, state.robot.nv)), empty, empty, empty, [], cs, empty, empty,
                                  1 if self.mode == "1d" else 3)
        terms = self._terms(cs)
        speeds, error, gains = terms[:, SPEED], terms[:, ERROR], terms[:, ALPHA_H]
        names = LazyList(lambda: [f"{self.name}:{link}-{obs}" for link, obs in zip(cs.links, cs.obstacles,
                                                                                     strict=True)])
        if self.mode == "1d":
            J, xdot, per, weights = cs.jacobian_1d, speeds, 1, terms[:, ROW_WEIGHT]
        else:
            J = cs.jacobian.reshape(3 * len(cs), state.robot.nv)
            xdot = (speeds[:, None] * cs.normal).reshape(-1)
            point_names = names

            def axis_names() -> list[str]:
                return [f"{n}.{a}" for n in point_names for a in "xyz"]

            names = LazyList(axis_names)
            per = 3
            weights = np.repeat(terms[:, ROW_WEIGHT], 3)
        self.last_error = error
        return AvoidanceTerms(J, xdot, error, weights, names, cs, gains, terms[:, OBSTACLE_WEIGHT], per)

    def halts(self, state: State) -> bool:
        """True while some link is closer than the stop distance d_b (the main task should stop); with
        ``reaction_time`` T_r > 0 the stop distance of each pair is d_b + max(n_o^T v_obstacle, 0) T_r."""
        if self.d_b is None:
            return False
        if self.reaction_time == 0.0:
            return state.min_distance()[0] < self.d_b
        cs = state.critical_set(np.inf)  # every pair: a fast obstacle may still be beyond d_i
        approach = np.maximum(np.einsum("ij,ij->i", cs.normal, cs.obstacle_velocity), 0.0)
        return bool(np.any(cs.distance < self.d_b + approach * self.reaction_time))

    def status(self, state: State) -> str:
        d, link, obstacle = state.min_distance()
        active = len(self.critical(state))
        where = f"{link}-{obstacle}" if link else "no obstacle"
        return (f"{self.name:<24s} min d = {d:.3f} m ({where}), {active} critical points within "
                f"{self.d_i} m, weight {self.weight:g}")
