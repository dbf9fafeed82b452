"""The paper's scenarios (Fig. 2-5, 8-11, 14, Sec. 4.2) and lwr-moving, each with every parameter in one place.

The paper gives the planar 5-DOF arm, the trapezoidal profile (4 m/s², 0.4 m/s), d_m = 0.2 m and the obstacle
radii (0.2 m beside the line, 0.4 m on the path); link lengths, P1, P2, obstacle position and start
configuration are ours, chosen from Fig. 2 and Fig. 8 so that the obstacle obstructs the motion.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..exceptions import UnknownNameError
from ..robot import Robot
from ..sim import SimLog, simulate
from ..state import State
from ..tasks import PositionTask
from ..trajectories.line import LineTrajectory
from .base import ObstacleSpec, Scenario, ScenarioBase, register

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
                       on_step=on_step, before_step=followers.advance,
                       closed_form_limits=self.closed_form_limits)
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


register(PrioritiesScenario())

