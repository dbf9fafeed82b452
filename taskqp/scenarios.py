"""The paper's scenarios, each with every parameter in one place, and the stack each method runs.

The paper gives the planar 5-DOF arm, the trapezoidal profile (4 m/s², 0.4 m/s), d_m = 0.2 m and the obstacle
radii (0.2 m beside the line, 0.4 m on the path); link lengths, P1, P2, obstacle position and start
configuration are ours, chosen from Fig. 2 and Fig. 8 so that the obstacle obstructs the motion.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from .constraints import CollisionConstraint, JointLimits, VelocityLimits
from .exceptions import UnknownNameError
from .robot import Robot, load_robot
from .scene import Scene, Sphere
from .sim import SimLog, simulate
from .solvers.closed_form import dls_pinv
from .state import State
from .tasks import AvoidanceTask, PositionTask, PostureTask, Task
from .trajectories.line import LineTrajectory

#: Every method of the comparison, in table order.
ALL_METHODS = ("dls", "ex", "ap", "primary", "smooth", "pwdls", "wqp", "hqp")


@dataclass
class ObstacleSpec:
    """A sphere obstacle: radius (m), start position (m), constant velocity (m/s) from time t_start (s)."""

    name: str
    radius: float
    position: tuple[float, float, float]
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    t_start: float = 0.0

    def make(self) -> Sphere:
        p0, v, t0 = np.array(self.position), np.array(self.velocity), self.t_start
        if not np.any(v):
            return Sphere(self.radius, p0, name=self.name)
        return Sphere(self.radius, p0, name=self.name,
                      motion=lambda t: (p0 + v * max(t - t0, 0.0), v if t >= t0 else np.zeros(3)))


class ScenarioBase:
    """What every scenario shares: its parameters as a dict, and a fresh robot and scene."""

    def params(self) -> dict[str, Any]:
        """Every parameter (SI units), as printed with the results and written into the JSON."""
        out = asdict(self)  # type: ignore[call-overload]
        out.pop("description")
        out.pop("notes")
        if hasattr(self, "duration"):
            out["duration"] = self.duration
        return out

    def setup(self) -> tuple[Robot, Scene]:
        """A fresh robot and scene (obstacles at their start)."""
        return load_robot(self.robot), Scene([o.make() for o in getattr(self, "obstacles", [])])


@dataclass
class Scenario(ScenarioBase):
    """One named experiment: robot, obstacles, straight-line tool path, avoidance parameters, methods."""

    name: str
    description: str
    robot: str
    q_seed: tuple[float, ...]  # rad; the start configuration is the IK solution at P1 nearest to it
    p1: tuple[float, float, float]
    p2: tuple[float, float, float]
    obstacles: list[ObstacleSpec]
    axes: str = "xy"
    d_m: float = 0.2          # m, critical distance (paper)
    d_i: float = 0.4          # m, influence distance
    d_s: float = 0.05         # m, safety distance of the QP collision constraint
    d_b: float | None = None  # m, stop distance of the main task
    v_o: float = 0.3          # m/s, nominal avoiding speed
    v_max: float = 0.4        # m/s, trapezoidal profile top speed (paper)
    a_max: float = 4.0        # m/s², trapezoidal profile acceleration (paper)
    t_start: float = 0.1      # s, the line starts after this
    extra_time: float = 0.6   # s, simulated after the line ends
    dt: float = 0.001         # s, control period
    gain: float = 50.0        # 1/s, tool-position gain K
    max_feedback: float = 0.5  # m/s, cap on ‖K e‖ of the tool task (a far target commands at most this)
    avoid_weight: float = 100.0  # weight of the avoidance rows in "pwdls" (p = 1/weight)
    paper_damping: float = 0.0    # λ of the paper's controllers (0: the exact pseudo-inverses, as printed)
    smooth_d_h: float = 0.2       # m, distance where α_h reaches 1 in "smooth" (the paper's d_0 of section 5.1)
    pwdls_damping: float = 0.05   # λ of "pwdls" (38)
    qp_avoid_weight: float = 1e-2  # weight of the avoidance rows next to the tool task in "wqp"
    qp_damping: float = 0.05      # λ of "wqp" and "hqp" (smaller values let the lowest level chatter)
    posture_weight: float = 1e-3  # weight of the posture regulariser in "wqp"
    xi: float = 0.5           # m/s, velocity-damper gain of the QP collision constraint
    methods: tuple[str, ...] = ALL_METHODS
    plane: str = "xy"         # plane of the arm-motion figure
    showcase: str = "hqp"     # method recorded as the meshcat animation
    notes: list[str] = field(default_factory=list)

    @property
    def duration(self) -> float:
        return self.t_start + self.trajectory().duration + self.extra_time

    def trajectory(self) -> LineTrajectory:
        return LineTrajectory(self.p1, self.p2, v_max=self.v_max, a_max=self.a_max, t0=self.t_start)

    def start_configuration(self, robot: Robot) -> np.ndarray:
        """The configuration (rad) with the tool at P1, found by damped Newton steps from ``q_seed``."""
        task = PositionTask("ee", gain=1.0, axes=self.axes)
        task.set_target(self.p1)
        return inverse_kinematics(robot, self.q_seed, [task])

    def stack(self, method: str, robot: Robot) -> tuple[PositionTask, list[Any], list[Any], dict[str, Any]]:
        """(tool task, stack, constraints, solve options) of ``method`` in this scenario.

        The options may hold ``method``: the solver method when the table's name differs from it.
        """
        ee = PositionTask("ee", gain=self.gain, axes=self.axes, max_feedback=self.max_feedback)
        avoid = AvoidanceTask(d_m=self.d_m, d_i=self.d_i, v_o=self.v_o, d_b=self.d_b)
        posture = PostureTask(robot.q_home, gain=1.0, weight=self.posture_weight)
        limits = [JointLimits(), VelocityLimits(), CollisionConstraint(d_s=self.d_s, d_i=self.d_i, xi=self.xi)]
        if method == "dls":
            return ee, [ee], [], {}
        paper = {"damping": self.paper_damping} if self.paper_damping else {}
        if method in ("ex", "ap"):
            return ee, [ee, avoid], [], paper
        if method == "primary":
            return ee, [avoid, ee], [], paper
        if method == "smooth":
            avoid.d_h = self.smooth_d_h
            return ee, [avoid, ee], [], paper
        if method == "pwdls":
            avoid.weight = self.avoid_weight
            return ee, [[avoid, ee]], [], {"damping": self.pwdls_damping}
        if method == "wqp":
            avoid.weight = self.qp_avoid_weight
            return ee, [[ee, avoid, posture]], limits, {"damping": self.qp_damping}
        if method == "hqp":
            return ee, [ee, avoid, posture], limits, {"damping": self.qp_damping}
        if method == "exact-2d":  # section 4.2: the full critical-point task (9-11), exact null-space solution
            full = AvoidanceTask(d_m=self.d_m, d_i=self.d_i, v_o=self.v_o, mode="3d", name="avoidance-2d")
            return ee, [ee, full], [], {"method": "nullspace"}
        raise UnknownNameError("method", method, list(self.methods))

    def run(self, method: str, progress: bool | None = None, on_step: Callable | None = None,
            duration: float | None = None) -> SimLog:
        """Simulate ``method`` on this scenario (``duration`` shortens the run, s)."""
        if method not in self.methods:
            raise UnknownNameError("method", method, list(self.methods))
        robot, scene = self.setup()
        ee, stack, constraints, options = self.stack(method, robot)
        solver = options.pop("method", method)
        log = simulate(robot, scene, self.start_configuration(robot), stack, ee, self.trajectory(),
                       duration if duration is not None else self.duration, self.dt, solver,
                       constraints, scenario=self.name, progress=progress, on_step=on_step, **options)
        log.method = method
        return log


SCENARIOS: dict[str, Any] = {}


def inverse_kinematics(robot: Robot, q_seed: Sequence[float], tasks: list[Task], iterations: int = 300,
                       tolerance: float = 1e-12) -> np.ndarray:
    """A configuration (rad) meeting every task's target, by damped Newton steps (λ = 1e-4) from ``q_seed``."""
    q = np.array(q_seed, dtype=float)
    state = State(robot, q)
    for _ in range(iterations):
        error = np.concatenate([t.compute_error(state) for t in tasks])
        if np.linalg.norm(error) < tolerance:
            break
        J = np.vstack([t.compute_jacobian(state) for t in tasks])
        q = robot.integrate(q, dls_pinv(J, 1e-4) @ error, 1.0)
        state.update(q)
    return q


def register(scenario: Any) -> Any:
    SCENARIOS[scenario.name] = scenario
    return scenario


def get_scenario(name: str) -> Any:
    """The scenario called ``name``; an unknown name lists the valid ones."""
    if name not in SCENARIOS:
        raise UnknownNameError("scenario", name, list(SCENARIOS))
    return SCENARIOS[name]


register(Scenario(
    name="planar5-line",
    description="Fig. 2-5: planar 5-DOF arm, tool on a straight line, a 0.2 m obstacle beside it (EX vs AP).",
    robot="planar5",
    q_seed=(1.2, -0.9, -0.7, -0.5, -0.4),
    p1=(1.0, -0.3, 0.0),
    p2=(1.0, 0.7, 0.0),
    obstacles=[ObstacleSpec("obstacle", 0.2, (0.55, 1.05, 0.0))],
))


register(Scenario(
    name="planar5-onpath",
    description="Fig. 8-11: a 0.4 m obstacle on the tool's path: avoidance as the primary task, smooth transition.",
    robot="planar5",
    q_seed=(-1.0, 0.3, 0.3, 0.2, 0.2),
    p1=(1.1, -0.6, 0.0),
    p2=(0.9, 1.1, 0.0),
    obstacles=[ObstacleSpec("obstacle", 0.4, (1.35, 0.25, 0.0))],
    smooth_d_h=0.1,
    extra_time=4.0,
))


register(Scenario(
    name="planar3-reduced",
    description="Section 4.2: planar 3-DOF arm, 2-D tool task; the 2-D avoidance task is not reachable, the 1-D is.",
    robot="planar3",
    q_seed=(0.9, -0.9, -0.9),
    p1=(0.9, -0.3, 0.0),
    p2=(0.9, 0.5, 0.0),
    obstacles=[ObstacleSpec("obstacle", 0.1, (0.75, 0.75, 0.0))],
    d_m=0.15,
    d_i=0.3,
    methods=("dls", "ex", "exact-2d"),
    showcase="ex",
))

register(Scenario(
    name="lwr-moving",
    description="7-DOF LWR: the tool holds a line while a 0.1 m sphere sweeps through the elbow at 0.3 m/s.",
    robot="lwr",
    q_seed=(0.0, -0.5, 0.0, 1.6, 0.0, -1.0, 0.0),
    p1=(0.53, -0.1, 0.39),
    p2=(0.53, 0.1, 0.39),
    obstacles=[ObstacleSpec("ball", 0.1, (0.2, 0.9, 0.66), velocity=(0.0, -0.3, 0.0))],
    axes="xyz",
    v_max=0.05,
    extra_time=1.0,
    dt=0.002,
    gain=20.0,
    paper_damping=0.02,
    plane="yz",
    methods=("dls", "ex", "ap", "primary", "smooth", "pwdls", "wqp", "hqp"),
))


@dataclass
class PrioritiesScenario(ScenarioBase):
    """Fig. 14: planar 4-DOF arm, three 2-D control-point tasks (ends of links 2, 3, 4), PWDLS with the four
    priority sets p = [1,1,1], [1,a,a²], [a,1,a²], [a,a²,1] (a = 5, λ = 1e-8): each point follows its own line
    (``shifts``, in conflicting directions), the six rows exceed the four joints, and the residuals rank by
    priority."""

    name: str = "planar4-priorities"
    description: str = "Fig. 14: three 2-D control-point tasks on a 4-DOF arm under four PWDLS priority sets."
    robot: str = "planar4"
    q_seed: tuple[float, ...] = (0.9, -0.9, -0.6, -0.5)
    frames: tuple[str, ...] = ("joint3", "joint4", "ee")
    shifts: tuple[tuple[float, float, float], ...] = ((-0.1, 0.1, 0.0), (0.0, 0.2, 0.0), (-0.2, -0.1, 0.0))  # m
    a: float = 5.0
    damping: float = 1e-8       # λ of the Fig. 14 mappings (the paper's value)
    sim_damping: float = 1e-3   # λ of the closed-loop runs (1e-8 lets a stretched arm blow up)
    gain: float = 10.0
    duration: float = 2.0
    dt: float = 0.002
    v_max: float = 0.4
    a_max: float = 4.0
    methods: tuple[str, ...] = ("p111", "p1aa2", "pa1a2", "paa21")
    plane: str = "xy"
    showcase: str = "p1aa2"
    d_m: float | None = None
    d_s: float | None = None
    notes: list[str] = field(default_factory=list)

    def priorities(self, method: str) -> list[float]:
        a = self.a
        sets = {"p111": [1.0, 1.0, 1.0], "p1aa2": [1.0, a, a * a], "pa1a2": [a, 1.0, a * a],
                "paa21": [a, a * a, 1.0]}
        if method not in sets:
            raise UnknownNameError("method", method, list(sets))
        return sets[method]

    def start_configuration(self, robot: Robot) -> np.ndarray:
        return np.array(self.q_seed, dtype=float)

    def run(self, method: str, progress: bool | None = None, on_step: Callable | None = None,
            duration: float | None = None) -> SimLog:
        robot, scene = self.setup()
        q0 = self.start_configuration(robot)
        state = State(robot, q0)
        tasks, lines = [], []
        for frame, p, shift in zip(self.frames, self.priorities(method), self.shifts, strict=True):
            task = PositionTask(frame, gain=self.gain, axes="xy", weight=1.0 / p, name=f"point:{frame}")
            start = state.frame_position(frame)
            tasks.append(task)
            lines.append(LineTrajectory(start, start + np.array(shift), self.v_max, self.a_max, t0=0.1))
        followers = _Followers(tasks[:-1], lines[:-1])
        log = simulate(robot, scene, q0, [tasks], tasks[-1], lines[-1],
                       duration if duration is not None else self.duration, self.dt, "pwdls",
                       damping=self.sim_damping, scenario=self.name, progress=progress,
                       on_step=on_step, before_step=followers.advance)
        log.method = method
        return log


class _Followers:
    """Moves the targets of the extra control-point tasks along their lines (the tool is moved by simulate)."""

    def __init__(self, tasks: list[PositionTask], lines: list[LineTrajectory]) -> None:
        self.tasks, self.lines = tasks, lines

    def advance(self, t: float, dt: float) -> None:
        for task, line in zip(self.tasks, self.lines, strict=True):
            position = line.sample(t)[0]
            task.set_target(position, velocity=(line.sample(t + dt)[0] - position) / dt)


register(PrioritiesScenario())  # type: ignore[arg-type]

# the other scenario modules register themselves (dmp-sphere, dual-lwr-ball, lwr-human, dual-lwr-plate)
from . import scenarios_dmp, scenarios_human  # noqa: E402, F401
