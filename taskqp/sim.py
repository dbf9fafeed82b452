"""Kinematic simulation: fixed-step integration of q̇ on the configuration manifold, with a per-step log.

Each step: obstacles move to time t (their scripted ``motion``), the State is updated, the tool target is
sampled from the trajectory (frozen while an AvoidanceTask is below its stop distance d_b) with the discrete
feed-forward (p(t + dt) − p(t))/dt, so that a fixed-step loop does not lag the target; ``solve`` gives q̇,
and q ← q ⊕ q̇ dt. The log keeps what the paper's figures show and what the comparison table needs.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from ._checks import positive
from .constraints.base import Constraint
from .exceptions import InvalidInputError
from .robot import Robot
from .scene import Scene
from .solve import QP, solve
from .state import State
from .tasks.base import Task
from .tasks.frame import FrameTask

#: A trajectory: ``sample(t) -> (position (3,), velocity (3,))`` or ``(pin.SE3, (6,) velocity)``.
Trajectory = Any


#: Relative slack on the acceleration limit before a step counts as above it (the QP solvers' tolerance).
ACCEL_TOLERANCE = 1e-6


@dataclass
class SimLog:
    """Everything recorded per step (T steps); SI units (s, m, rad, rad/s)."""

    scenario: str
    method: str
    joint_names: list[str]
    t: np.ndarray                      # (T,) s
    q: np.ndarray                      # (T, nq) rad
    qdot: np.ndarray                   # (T, nv) rad/s
    ee_position: np.ndarray            # (T, 3) m
    ee_target: np.ndarray              # (T, 3) m
    tracking_error: np.ndarray         # (T,) m, position error in the task's axes
    min_distance: np.ndarray           # (T,) m, nearest link–obstacle distance (inf without obstacles)
    nearest_link: list[str]
    nearest_obstacle: list[str]
    obstacle_positions: dict[str, np.ndarray]   # name -> (T, 3) m
    status: list[str]
    active: list[int]                  # number of binding constraint rows per step
    solve_time: np.ndarray             # (T,) s, time of the solve call alone
    step_time: np.ndarray              # (T,) s, state update + targets + solve
    halted: np.ndarray                 # (T,) bool, main task halted (distance below d_b)
    goal: np.ndarray                   # (3,) m, final target position
    residuals: dict[str, np.ndarray] = field(default_factory=dict)  # task name -> (T,) ‖J q̇ − ẋ‖ per step
    errors: dict[str, np.ndarray] = field(default_factory=dict)     # task name -> (T,) ‖e‖ per step
    reached_goal: bool = False
    stuck: bool = False
    info: dict[str, Any] = field(default_factory=dict)

    def metrics(self) -> dict[str, Any]:
        """The comparison-table row: distances and errors in m, speeds in rad/s, accelerations rad/s².

        Against the robot's acceleration limits a_max (``info["a_max"]``, rad/s²): ``max_accel_ratio`` is the
        largest |Δq̇_i|/(dt a_max,i), ``accel_over_limit_steps`` the steps with a joint above its limit, and
        ``chatter_steps`` the steps where a joint velocity changes sign with a jump above its limit."""
        dt = np.diff(self.t)
        accel = np.abs(np.diff(self.qdot, axis=0)) / dt[:, None] if len(dt) else np.zeros((0, 1))
        limit = np.asarray(self.info.get("a_max", np.inf), dtype=float)
        over = accel > limit * (1.0 + ACCEL_TOLERANCE)
        flips = np.sign(self.qdot[1:]) * np.sign(self.qdot[:-1]) < 0
        finite = self.min_distance[np.isfinite(self.min_distance)]
        return {
            "min_distance": float(finite.min()) if finite.size else None,
            "max_tracking_error": float(self.tracking_error.max()),
            "rms_tracking_error": float(np.sqrt(np.mean(self.tracking_error ** 2))),
            "max_joint_speed": float(np.abs(self.qdot).max()),
            "max_joint_accel": float(accel.max()) if accel.size else 0.0,
            "max_accel_ratio": float((accel / limit).max()) if accel.size else 0.0,
            "accel_over_limit_steps": int(over.any(axis=1).sum()),
            "chatter_steps": int((over & flips).any(axis=1).sum()),
            "reached_goal": bool(self.reached_goal),
            "stuck": bool(self.stuck),
            "step_us_median": float(np.median(self.step_time) * 1e6),
        }


def _sample(trajectory: Trajectory, t: float) -> tuple[np.ndarray, np.ndarray | None]:
    """Position (3,) and rotation (3 x 3, or None for a position-only trajectory) at time t."""
    pos, _ = trajectory.sample(t)
    if hasattr(pos, "translation"):
        return np.array(pos.translation), np.array(pos.rotation)
    return np.asarray(pos, float), None


def _set_target(task: FrameTask, trajectory: Trajectory, t: float, dt: float, halted: bool) -> np.ndarray:
    """Set the task's target at t with the discrete feed-forward over [t, t + dt]; returns the position."""
    position, rotation = _sample(trajectory, t)
    velocity = np.zeros(6)
    if not halted:
        next_position, next_rotation = _sample(trajectory, t + dt)
        velocity[:3] = (next_position - position) / dt
        if rotation is not None and next_rotation is not None:
            velocity[3:] = pin.log3(next_rotation @ rotation.T) / dt
    if rotation is None:
        task.set_target(position, velocity=velocity)
    else:
        task.set_target(pin.SE3(rotation, position), velocity=velocity)
    return position


def simulate(robot: Robot, scene: Scene, q0: np.ndarray, stack: Sequence[Any], ee_task: FrameTask,
             trajectory: Trajectory, duration: float, dt: float = 0.002, method: str = "hqp",
             constraints: Sequence[Constraint] = (), damping: float | None = None, backend: str | None = None,
             scenario: str = "", goal_tolerance: float = 0.01, stuck_window: float = 0.5,
             stuck_progress: float = 0.01,
             on_step: Callable[[State, Any], None] | None = None, progress: bool | None = None,
             before_step: Callable[[float, float], None] | None = None, closed_form_limits: bool = False,
             **solve_options: Any) -> SimLog:
    """Run ``method`` on ``stack`` for ``duration`` s with step ``dt`` s; ``ee_task`` follows ``trajectory``.

    Stuck: at the end the tool is farther than ``goal_tolerance`` (m) from the goal and got less than
    ``stuck_progress`` (m) closer to it over the last ``stuck_window`` s (a creep of 2 cm/s or less).
    ``before_step(t, dt)`` runs before each state update, with the trajectory time t (e.g. to move obstacles from
    a sensor stream, or other tasks' targets), ``on_step(state, solution)`` after the solve (e.g. a live
    viewer). A progress bar shows on a terminal unless ``progress=False``. ``closed_form_limits=True`` runs a
    closed form or paper controller with ``scale_to_limits`` and the previous command: every command within the
    robot's velocity and acceleration limits (QP methods carry their limits as constraints).
    """
    dt = positive(dt, "dt")
    duration = positive(duration, "duration")
    if not isinstance(ee_task, FrameTask):
        raise InvalidInputError("simulate: ee_task must be a FrameTask/PositionTask that follows the trajectory")
    for task in ee_task, *[t for item in stack for t in (item if isinstance(item, list | tuple) else [item])]:
        if not isinstance(task, Task):
            raise InvalidInputError(f"simulate: the stack holds a {type(task).__name__}, not a task")
    if closed_form_limits and method not in QP:
        solve_options["scale_to_limits"] = True
    steps = round(duration / dt) + 1
    q = robot.check_q(q0, "q0").copy()
    scene.set_time(0.0)
    state = State(robot, q, scene)
    names = scene.names
    rows = ee_task._rows[ee_task._rows < 3]
    log: dict[str, list[Any]] = {k: [] for k in ("t", "q", "qdot", "ee", "target", "err", "dmin", "link", "obs",
                                                 "status", "active", "solve", "step", "halted")}
    obstacle_log: dict[str, list[np.ndarray]] = {n: [] for n in names}
    tasks = [t for item in stack for t in (item if isinstance(item, list | tuple) else [item])]
    residual_log: dict[str, list[float]] = {t.name: [] for t in tasks}
    error_log: dict[str, list[float]] = {t.name: [] for t in tasks}
    traj_time, halted, qdot_prev = 0.0, False, None
    show = sys.stderr.isatty() if progress is None else progress
    bar = _progress(steps, f"{scenario} {method}".strip()) if show else None
    for k in range(steps):
        t = k * dt
        started = time.perf_counter()
        scene.set_time(t)
        if before_step is not None:  # e.g. a sensor frame moving obstacles, or other tasks' targets
            before_step(traj_time, dt)
        state.update(q)
        # the discrete feed-forward: exactly the target's motion over this step (zero while halted)
        position = _set_target(ee_task, trajectory, traj_time, dt, halted)
        solution = solve(state, stack, method=method, constraints=constraints, damping=damping, backend=backend,
                         dt=dt, qdot_previous=qdot_prev, **solve_options)
        step_time = time.perf_counter() - started
        halted = solution.halted
        if not halted:
            traj_time += dt
        ee = state.frame_position(ee_task.frame)
        d, link, obstacle = state.min_distance()
        log["t"].append(t)
        log["q"].append(q.copy())
        log["qdot"].append(solution.qdot.copy())
        log["ee"].append(ee)
        log["target"].append(position)
        log["err"].append(float(np.linalg.norm((position - ee)[rows])))
        log["dmin"].append(d)
        log["link"].append(link)
        log["obs"].append(obstacle)
        log["status"].append(solution.status)
        log["active"].append(len(solution.active))
        log["solve"].append(solution.solve_time)
        log["step"].append(step_time)
        log["halted"].append(halted)
        for n in names:
            obstacle_log[n].append(scene[n].position.copy())
        for task in tasks:
            residual_log[task.name].append(solution.residuals.get(task.name, 0.0))
            last = task.last_error
            error_log[task.name].append(float(np.linalg.norm(last)) if last is not None and last.size else 0.0)
        if on_step is not None:
            on_step(state, solution)
        q = robot.integrate(q, solution.qdot, dt)
        qdot_prev = solution.qdot
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    goal = _sample(trajectory, 1e9)[0]
    ee_arr = np.array(log["ee"])
    final_gap = float(np.linalg.norm((goal - ee_arr[-1])[rows]))
    window = max(1, round(stuck_window / dt))
    progress_made = float(np.linalg.norm((goal - ee_arr[-min(window, len(ee_arr))])[rows])) - final_gap
    result = SimLog(scenario, method, list(robot.joint_names), np.array(log["t"]), np.array(log["q"]),
                    np.array(log["qdot"]), ee_arr, np.array(log["target"]), np.array(log["err"]),
                    np.array(log["dmin"]), log["link"], log["obs"],
                    {n: np.array(v) for n, v in obstacle_log.items()}, log["status"], log["active"],
                    np.array(log["solve"]), np.array(log["step"]), np.array(log["halted"]), goal,
                    {k: np.array(v) for k, v in residual_log.items()}, {k: np.array(v) for k, v in error_log.items()})
    result.reached_goal = final_gap <= goal_tolerance
    result.stuck = final_gap > goal_tolerance and progress_made < stuck_progress
    result.info["final_goal_distance"] = final_gap
    result.info["a_max"] = np.asarray(robot.a_max, dtype=float).tolist()
    return result


def _progress(total: int, label: str) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc=label, unit="step", leave=False)
