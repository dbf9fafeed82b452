"""Running one episode: the closed loop of a drawn method on a drawn scene, judged by the referee each step.

Only taskqp's public API is used (``import taskqp as tq``). Each step: the obstacles move to time t (constant
velocity), ``State.update(q)``, the tool targets advance on their minimum-jerk path with the discrete
feed-forward (p(t + dt) − p(t))/dt, ``tq.solve`` gives q̇ (timed: that is the step time), the referee
recomputes every distance with coal, and q ← q ⊕ q̇ dt. The row records what the campaign issue lists: the
true minimum distance and where, breaches of d_s and of contact and whether the status was ``"ok"`` then
(silent), limit excess, peak acceleration against the limit, non-finite velocities, the exception if any,
statuses by kind, tracking error, stuck, the median step time, and the largest referee–library difference.
A step below d_s is classified by the referee's closest pair: on a *movable* point (|n^T J_o| above
``MOVABLE_THRESHOLD``) and on one that could *outrun* the obstacle (its fastest retreat along the normal,
Σ_c |n^T J_o,c| v_max,c, at least the obstacle's approach speed); ``first_breach`` records the pair, its
distance, |n^T J_o|, approach and retreat speeds at the first such step.

Robots are loaded once per process (``robot_for``): a Dask worker keeps them, and its numba kernels, for all
the episodes it runs.
"""

from __future__ import annotations

import time
import traceback
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import taskqp as tq

from .avoidability import (
    PASS_HOLD,
    avoidable_from_rest,
    free_to_retreat,
    joint_retreat_margin,
    movable,
    pass_time,
    search_avoiding_motion,
)
from .config import QP_METHODS, CampaignConfig
from .draw import EpisodeSpec, build_obstacle, draw_episode, draw_robot_name
from .referee import Referee

#: Tool-task gain (1/s), cap on its feedback (m/s), and the solvers' settings, as in the bundled scenarios.
TOOL_GAIN = 20.0
TOOL_MAX_FEEDBACK = 0.5
QP_DAMPING = 0.05
XI = 0.5                  # m/s, velocity-damper gain of the collision constraint
AVOID_SPEED = 0.3         # m/s, v_o of the avoidance task
QP_AVOID_WEIGHT = 1e-2    # weight of the avoidance rows beside the tool task in "wqp"
POSTURE_WEIGHT = 1e-3
SMOOTH_D_H = 0.2          # m, d_h of "smooth"
#: Tolerances of the limit checks: position (rad), velocity (relative), a step "at rest" (rad/s).
POSITION_TOLERANCE = 1e-6
VELOCITY_TOLERANCE = 1e-6
REST = 1e-9
#: |q̇|∞ above this multiple of the velocity limit is extreme (issue 16: never with status "ok").
EXTREME_FACTOR = 10.0
GOAL_TOLERANCE = 0.01     # m
STUCK_WINDOW = 0.5        # s
STUCK_PROGRESS = 0.01     # m
#: The referee computes every pair within d_s + this exactly (m); farther pairs are checked against a lower bound.
REFEREE_MARGIN = 0.05
#: A library figure of a primitive pair may sit below the referee's bounding-sphere lower bound only by round-off, m.
REFEREE_BOUND_TOLERANCE = 1e-9
#: Keys of a row that are measurements of time (they differ between runs; everything else must not).
TIMING_KEYS = ("step_us_median", "episode_cpu_s", "episode_wall_s")

_ROBOTS: dict[str, tq.Robot] = {}


def robot_for(name: str) -> tq.Robot:
    """A bundled robot (``tq.load_robot``) or a real arm of example-robot-data ("panda", "ur5", "xarm7", meshes as
    convex hulls), loaded once per process; an unknown name lists both."""
    robot = _ROBOTS.get(name)
    if robot is None:
        from ..robot.bundled import BUNDLED
        from ..scenarios.real import ARMS, load_example_robot

        if name in ARMS:
            robot = load_example_robot(name)
        else:
            try:
                robot = tq.load_robot(name)
            except tq.UnknownNameError:
                raise tq.UnknownNameError("robot", name, [*BUNDLED, *ARMS]) from None
        _ROBOTS[name] = robot
    return robot


def acceleration_limit(robot: tq.Robot, config: CampaignConfig) -> np.ndarray:
    """Per-joint acceleration limit, rad/s²: the robot's own (``robot.a_max``) when it carries one, else the
    campaign's ``accel_limit``."""
    own = getattr(robot, "a_max", None)
    if own is not None:
        own = np.broadcast_to(np.asarray(own, float), (robot.nv,)).copy()
        if np.all(np.isfinite(own) & (own > 0)):
            return own
    return np.full(robot.nv, config.accel_limit)


@dataclass
class Trace:
    """Per-step log of an episode (T steps), shaped like taskqp's SimLog for its plots and animation."""

    scenario: str
    method: str
    joint_names: list[str]
    t: list[float] = field(default_factory=list)
    q: list[np.ndarray] = field(default_factory=list)
    qdot: list[np.ndarray] = field(default_factory=list)
    ee_target: list[np.ndarray] = field(default_factory=list)
    tracking_error: list[float] = field(default_factory=list)
    min_distance: list[float] = field(default_factory=list)
    status: list[str] = field(default_factory=list)
    obstacle_positions: dict[str, Any] = field(default_factory=dict)  # lists while recording; arrays()

    def arrays(self) -> Trace:
        """The same trace with numpy arrays (what the plots read)."""
        out = Trace(self.scenario, self.method, self.joint_names)
        for name in ("t", "q", "qdot", "ee_target", "tracking_error", "min_distance"):
            setattr(out, name, np.array(getattr(self, name)))
        out.status = list(self.status)
        out.obstacle_positions = {k: np.array(v) for k, v in self.obstacle_positions.items()}
        return out


def _min_jerk(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


class _Episode:
    """The tasks, constraints and scene of one drawn episode."""

    def __init__(self, spec: EpisodeSpec, config: CampaignConfig, robot: tq.Robot) -> None:
        self.spec, self.config, self.robot = spec, config, robot
        self.obstacles = [build_obstacle(o) for o in spec.obstacles]
        self.moving = [(obstacle, np.asarray(o["position"], float), np.asarray(o["velocity"], float))
                       for obstacle, o in zip(self.obstacles, spec.obstacles, strict=True) if np.any(o["velocity"])]
        for obstacle, _, velocity in self.moving:
            obstacle.velocity = velocity
        self.scene = tq.Scene(self.obstacles)
        self.state = tq.State(robot, spec.q0.copy(), self.scene)
        axes = "xy" if spec.planar else "xyz"
        self.tools = [tq.PositionTask(frame, gain=TOOL_GAIN, axes=axes, max_feedback=TOOL_MAX_FEEDBACK)
                      for frame in robot.end_effectors]
        self.axes = [0, 1] if spec.planar else [0, 1, 2]
        self.start = {f: self.state.frame_position(f) for f in robot.end_effectors}
        # the closed forms' stop distance d_b is the campaign's d_s: inside it their status says "unprotected"
        avoid = tq.AvoidanceTask(d_m=config.d_m, d_i=config.d_i, v_o=AVOID_SPEED,
                                 d_b=None if spec.method in QP_METHODS else config.d_s)
        posture = tq.PostureTask(robot.q_home, gain=1.0, weight=POSTURE_WEIGHT)
        self.a_limit = acceleration_limit(robot, config)
        self.constraints: list[Any] = []
        self.options: dict[str, Any] = {}
        method = spec.method
        if method in QP_METHODS:
            self.constraints = [tq.JointLimits(), tq.VelocityLimits(),
                                tq.CollisionConstraint(d_s=config.d_s, d_i=config.d_i, xi=XI,
                                                        reaction_time=config.reaction_time, a_max=self.a_limit,
                                                        lookahead=config.lookahead),
                                tq.AccelerationLimits(self.a_limit)]
            self.options = {"damping": QP_DAMPING}
        elif config.closed_form_limits:
            self.options = {"scale_to_limits": True}
        if method == "hqp":
            self.stack: list[Any] = [self.tools, avoid, posture]
        elif method == "wqp":
            avoid.weight = QP_AVOID_WEIGHT
            self.stack = [[*self.tools, avoid, posture]]
        elif method in ("ex", "ap"):
            self.stack = [self.tools, avoid]
        else:
            if method == "smooth":
                avoid.d_h = SMOOTH_D_H
            self.stack = [avoid, self.tools]

    def target(self, frame: str, t: float) -> np.ndarray:
        return self.start[frame] + self.spec.target_offsets[frame] * _min_jerk(t / self.spec.move_time)

    @property
    def velocities(self) -> dict[str, np.ndarray]:
        """Each obstacle's velocity by name, m/s (zero when static)."""
        return {o.name: np.asarray(spec["velocity"], float) for o, spec in zip(self.obstacles, self.spec.obstacles,
                                                                              strict=True)}

    def move_obstacles(self, t: float) -> None:
        """Each moving obstacle where its constant velocity has taken it at time ``t`` (s)."""
        for obstacle, position, velocity in self.moving:
            obstacle.position = position + velocity * t


def run_episode(config: CampaignConfig, seed: int, index: int, trace: bool = False
                ) -> tuple[dict[str, Any], Trace | None]:
    """Draw and run episode ``index``; returns its results row (JSON-ready) and, with ``trace``, its log."""
    cpu, wall = time.process_time(), time.perf_counter()
    robot = robot_for(draw_robot_name(config, seed, index))
    spec = draw_episode(config, seed, index, robot)
    episode = _Episode(spec, config, robot)
    log = Trace(f"campaign {seed}:{index} {spec.robot}", spec.method, list(robot.joint_names)) if trace else None
    row = spec.summary()
    row.update(_run(episode, log))
    row["fingerprint"] = config.fingerprint(seed)
    row["episode_cpu_s"] = time.process_time() - cpu
    row["episode_wall_s"] = time.perf_counter() - wall
    return row, log


def _run(ep: _Episode, log: Trace | None) -> dict[str, Any]:
    """The closed loop and its measurements."""
    spec, config, robot, state = ep.spec, ep.config, ep.robot, ep.state
    referee = Referee(robot, ep.obstacles, near=config.d_s + REFEREE_MARGIN)
    dt, d_s = spec.dt, config.d_s
    v_max = robot.v_max
    q = spec.q0.copy()
    qdot_prev = np.zeros(robot.nv)
    statuses: Counter[str] = Counter()
    m = _Measures(robot.nv)
    exception = None
    step_times: list[float] = []
    errors: list[float] = []
    gaps: list[float] = []
    goal = {f: ep.target(f, spec.move_time) for f in robot.end_effectors}
    steps_done = 0
    times: list[float] = []       # s, and the configuration at each step: the motion the breach search starts from
    path: list[np.ndarray] = []
    try:
        for k in range(spec.steps):
            t = k * dt
            ep.move_obstacles(t)
            started = time.perf_counter()
            state.update(q)
            targets = []
            for task in ep.tools:
                p = ep.target(task.frame, t)
                task.set_target(p, velocity=(ep.target(task.frame, t + dt) - p) / dt)
                targets.append(p)
            solution = tq.solve(state, ep.stack, method=spec.method, constraints=ep.constraints, dt=dt,
                                qdot_previous=qdot_prev, **ep.options)
            step_times.append(time.perf_counter() - started)
            qdot, status = solution.qdot, solution.status
            statuses[status] += 1
            if not m.first_breach and any(str(name).startswith("collision") for name in
                                          solution.info.get("relaxed", ())):
                m.relaxed_before_breach += 1  # the collision rows could not all hold, before any breach
            verdict = referee.judge(q)
            library = referee.library_distances(state)
            m.referee(verdict, library, referee, t)
            if verdict.min_distance < d_s:
                m.breach(verdict, referee, state, ep.velocities, v_max, ep.a_limit, t, d_s)
            positions = [state.frame_position(task.frame) for task in ep.tools]
            error = max(float(np.linalg.norm((p - x)[ep.axes])) for p, x in zip(targets, positions, strict=True))
            errors.append(error)
            gaps.append(max(float(np.linalg.norm((goal[f] - x)[ep.axes]))
                            for f, x in zip(goal, positions, strict=True)))
            m.step(q, qdot, qdot_prev, status, verdict.min_distance, robot, v_max, ep.a_limit, dt, d_s)
            if log is not None:
                log.t.append(t)
                log.q.append(q.copy())
                log.qdot.append(np.array(qdot, dtype=float))
                log.ee_target.append(targets[0])
                log.tracking_error.append(error)
                log.min_distance.append(verdict.min_distance)
                log.status.append(status)
                for o in ep.obstacles:
                    log.obstacle_positions.setdefault(o.name, []).append(np.array(o.position))
            steps_done = k + 1
            times.append(t)
            path.append(q.copy())
            if not np.all(np.isfinite(qdot)):
                break  # integrating a NaN would only hide where it came from
            q = robot.integrate(q, qdot, dt)
            qdot_prev = np.array(qdot, dtype=float)
    except Exception as exc:  # the campaign records every exception with its type, message and place
        exception = {"type": type(exc).__name__, "message": str(exc)[:500],
                     "where": traceback.format_exc(limit=-2).strip().splitlines()[-3:]}
    first = m.first_breach
    if m.first_breach_movable and spec.method in QP_METHODS and exception is None:
        # a point some joint moves: could a motion from the start have kept every movable pair, until that
        # obstacle has passed? (also where the breach's own configuration could not outrun it: an earlier motion
        # changes that configuration)
        drawn = spec.obstacles[[o.name for o in ep.obstacles].index(first["obstacle"])]
        velocity = np.asarray(drawn["velocity"], float)
        passed = pass_time(first["t"], np.asarray(first["point"]),
                           np.asarray(drawn["position"], float) + velocity * first["t"], velocity)
        first["search_horizon"] = min(spec.duration, passed + PASS_HOLD)
        first.update(search_avoiding_motion(state, ep.move_obstacles, spec.q0, first["search_horizon"], v_max,
                                            ep.a_limit, d_s, (np.array(times), np.array(path))).row())
    window = max(1, round(STUCK_WINDOW / dt))
    final_gap = gaps[-1] if gaps else float("nan")
    progress = (gaps[-min(window, len(gaps))] - final_gap) if gaps else 0.0
    reached = bool(gaps) and final_gap <= GOAL_TOLERANCE
    return {**m.row(referee), "steps": steps_done, "exception": exception, "statuses": dict(sorted(statuses.items())),
            "acceleration_limited": spec.method in QP_METHODS or config.closed_form_limits,
            "max_tracking_error": max(errors) if errors else None,
            "rms_tracking_error": float(np.sqrt(np.mean(np.square(errors)))) if errors else None,
            "final_goal_distance": final_gap if gaps else None,
            "reached_goal": reached, "stuck": bool(gaps) and not reached and progress < STUCK_PROGRESS,
            "step_us_median": float(np.median(step_times) * 1e6) if step_times else None}


class _Measures:
    """Running counts and extremes of one episode."""

    def __init__(self, nv: int) -> None:
        self.min_distance = np.inf
        self.min_where: dict[str, Any] = {}
        self.referee_primitive = 0.0
        self.referee_box = 0.0
        self.referee_box_inside = 0.0
        self.referee_missing = 0
        self.referee_below_bound = 0
        self.below_ds = self.below_ds_ok = self.below_zero = self.below_zero_ok = 0
        self.q_excess = self.v_excess = 0.0
        self.q_excess_steps = self.v_excess_steps = 0
        self.peak_accel = 0.0
        self.peak_accel_ratio = 0.0
        self.accel_steps = self.chatter_steps = self.frozen_steps = self.frozen_ok_steps = self.extreme_ok_steps = 0
        self.nonfinite_steps = 0
        self.max_joint_speed = 0.0
        self.below_ds_movable = self.below_ds_outrun = 0
        self.first_breach: dict[str, Any] = {}
        self.first_breach_movable = False  # its point passes ``movable``: the witness search is run for it
        self.relaxed_before_breach = 0
        self.start_distance: np.ndarray | None = None  # the library's figure per referee key at the first step

    def breach(self, verdict: Any, referee: Referee, state: tq.State, velocities: dict[str, np.ndarray],
               v_max: np.ndarray, a_max: np.ndarray, t: float, d_s: float) -> None:
        """Classify a step below d_s (m) by the referee's closest pair: is its robot point movable (|n^T J_o| >
        MOVABLE_THRESHOLD) and could it outrun the obstacle (its fastest retreat along n, Σ_c |n^T J_o,c| v_max,c,
        at least the obstacle's approach speed n^T v_obstacle)? The first breach also records what the arm,
        starting at rest, needed to avoid it, for that pair alone (``avoidable_from_rest``)."""
        link, obstacle = referee.keys[verdict.min_key]
        rate = verdict.min_normal @ state.point_jacobian(link, verdict.min_point)  # n^T J_o, m/rad
        approach = float(verdict.min_normal @ velocities[obstacle])                   # m/s, > 0 towards the robot
        retreat = float(np.abs(rate) @ np.where(np.isfinite(v_max), v_max, 0.0))      # m/s
        point_movable = movable(rate)
        self.below_ds_movable += point_movable
        self.below_ds_outrun += point_movable and retreat >= approach
        if not self.first_breach:
            self.first_breach_movable = point_movable
            start = np.nan if self.start_distance is None else float(self.start_distance[verdict.min_key])
            self.first_breach = {"t": t, "link": link, "obstacle": obstacle, "distance": verdict.min_distance,
                                 "point": verdict.min_point.tolist(),
                                 "normal_rate": float(np.linalg.norm(rate)), "approach_speed": approach,
                                 "retreat_speed": retreat,
                                 "joint_margin": joint_retreat_margin(state, velocities, v_max,
                                                                      d_s + REFEREE_MARGIN),
                                 **avoidable_from_rest(rate * free_to_retreat(state, rate), approach, v_max, a_max,
                                                       None if np.isnan(start) else start, d_s)}

    def referee(self, verdict: Any, library: np.ndarray, referee: Referee, t: float) -> None:
        if self.start_distance is None:
            self.start_distance = library.copy()
        judged = ~np.isnan(verdict.distance)  # the keys the referee computed exactly (within its ``near``)
        diff = np.abs(verdict.distance - library)
        missing = judged & np.isnan(library)
        self.referee_missing += int(missing.sum())
        compared = judged & ~missing
        prim = referee.primitive & compared
        if prim.any():
            self.referee_primitive = max(self.referee_primitive, float(diff[prim].max()))
        below = referee.primitive & ~judged & (library < verdict.lower - REFEREE_BOUND_TOLERANCE)
        self.referee_below_bound += int(below.sum())
        box = ~referee.primitive & compared
        apart = box & (verdict.distance >= 0.0) & (library >= 0.0)
        if apart.any():
            self.referee_box = max(self.referee_box, float(diff[apart].max()))
        inside = box & ~apart
        if inside.any():
            self.referee_box_inside = max(self.referee_box_inside, float(diff[inside].max()))
        if verdict.min_distance < self.min_distance:
            link, obstacle = referee.keys[verdict.min_key]
            self.min_distance = verdict.min_distance
            self.min_where = {"link": link, "obstacle": obstacle, "t": t, "point": verdict.min_point.tolist()}

    def step(self, q: np.ndarray, qdot: np.ndarray, qdot_prev: np.ndarray, status: str, distance: float,
             robot: tq.Robot, v_max: np.ndarray, a_limit: np.ndarray, dt: float, d_s: float) -> None:
        qdot = np.asarray(qdot, dtype=float)
        ok = status == "ok"
        if distance < d_s:
            self.below_ds += 1
            self.below_ds_ok += ok
            if float(np.abs(qdot).max(initial=0.0)) < REST:
                self.frozen_steps += 1
                self.frozen_ok_steps += ok
        if distance < 0.0:
            self.below_zero += 1
            self.below_zero_ok += ok
        if not np.isfinite(qdot).all():
            self.nonfinite_steps += 1
            return
        q_excess = max(float((q - robot.q_max).max(initial=0.0)), float((robot.q_min - q).max(initial=0.0)))
        if q_excess > POSITION_TOLERANCE:
            self.q_excess_steps += 1
        self.q_excess = max(self.q_excess, q_excess)
        speed = np.abs(qdot)
        self.max_joint_speed = max(self.max_joint_speed, float(speed.max(initial=0.0)))
        over = speed - v_max  # v_max is > 0 or +inf (the robot refuses NaN): an unlimited joint never exceeds
        v_excess = float(over.max(initial=0.0))
        if bool((over > v_max * VELOCITY_TOLERANCE).any()):
            self.v_excess_steps += 1
        self.v_excess = max(self.v_excess, v_excess)
        if ok and bool((speed > EXTREME_FACTOR * v_max).any()):
            self.extreme_ok_steps += 1
        accel = np.abs(qdot - qdot_prev) / dt
        ratio = float((accel / a_limit).max(initial=0.0))
        self.peak_accel = max(self.peak_accel, float(accel.max(initial=0.0)))
        self.peak_accel_ratio = max(self.peak_accel_ratio, ratio)
        above = accel > a_limit * (1.0 + VELOCITY_TOLERANCE)
        if bool(above.any()):
            self.accel_steps += 1
            if bool((above & (qdot * qdot_prev < 0)).any()):
                self.chatter_steps += 1

    def row(self, referee: Referee) -> dict[str, Any]:
        return {"min_distance": None if not np.isfinite(self.min_distance) else float(self.min_distance),
                "min_distance_at": self.min_where,
                "steps_below_ds": self.below_ds, "steps_below_ds_ok": self.below_ds_ok,
                "steps_below_zero": self.below_zero, "steps_below_zero_ok": self.below_zero_ok,
                "steps_below_ds_movable": self.below_ds_movable, "steps_below_ds_outrun": self.below_ds_outrun,
                "first_breach": self.first_breach,
                "collision_relaxed_before_breach": self.relaxed_before_breach,
                "frozen_steps_below_ds": self.frozen_steps,
                "frozen_steps_below_ds_ok": self.frozen_ok_steps,
                "referee_diff_primitive": self.referee_primitive, "referee_diff_box": self.referee_box,
                "referee_diff_box_inside": self.referee_box_inside,
                "referee_missing": self.referee_missing,
                "referee_below_bound": self.referee_below_bound,
                "has_box": bool((~referee.primitive).any()),
                "q_excess_max": self.q_excess, "q_excess_steps": self.q_excess_steps,
                "v_excess_max": self.v_excess, "v_excess_steps": self.v_excess_steps,
                "max_joint_speed": self.max_joint_speed,
                "extreme_ok_steps": self.extreme_ok_steps,
                "peak_accel": self.peak_accel, "peak_accel_ratio": self.peak_accel_ratio,
                "accel_steps": self.accel_steps, "chatter_steps": self.chatter_steps,
                "nonfinite_steps": self.nonfinite_steps}
