"""What every scenario shares: obstacle specs, the planar line scenario class, the registry.

The paper gives the planar 5-DOF arm, the trapezoidal profile (4 m/s², 0.4 m/s), d_m = 0.2 m and the obstacle
radii (0.2 m beside the line, 0.4 m on the path); link lengths, P1, P2, obstacle position and start
configuration are ours, chosen from Fig. 2 and Fig. 8 so that the obstacle obstructs the motion.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..constraints import AccelerationLimits, CollisionConstraint, JointLimits, VelocityLimits
from ..exceptions import UnknownNameError
from ..robot import Robot, load_robot
from ..scene import Scene, Sphere
from ..sim import SimLog, simulate
from ..solvers.ik import inverse_kinematics
from ..tasks import AvoidanceTask, PositionTask, PostureTask
from ..trajectories.line import LineTrajectory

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

    if TYPE_CHECKING:  # fields of every scenario dataclass
        name: str
        robot: str

    #: Run the closed forms within the velocity and acceleration limits (``simulate(closed_form_limits=True)``);
    #: ``with_closed_form_limits()`` gives such a copy.
    closed_form_limits: bool = False

    def with_closed_form_limits(self) -> Any:
        """A copy of this scenario whose closed forms run within the robot's velocity and acceleration limits."""
        twin = copy.copy(self)
        twin.closed_form_limits = True
        return twin

    def params(self) -> dict[str, Any]:
        """Every parameter (SI units), as printed with the results and written into the JSON."""
        out = asdict(self)  # type: ignore[call-overload]
        out.pop("description")
        out.pop("notes")
        if hasattr(self, "duration"):
            out["duration"] = self.duration
        if self.closed_form_limits:
            out["closed_form_limits"] = True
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
        limits = [JointLimits(), VelocityLimits(), AccelerationLimits(),
                  CollisionConstraint(d_s=self.d_s, d_i=self.d_i, xi=self.xi)]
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
                       constraints, scenario=self.name, progress=progress, on_step=on_step,
                       closed_form_limits=self.closed_form_limits, **options)
        log.method = method
        return log


SCENARIOS: dict[str, Any] = {}


def register(scenario: Any) -> Any:
    SCENARIOS[scenario.name] = scenario
    return scenario


def get_scenario(name: str) -> Any:
    """The scenario called ``name``; an unknown name lists the valid ones."""
    if name not in SCENARIOS:
        raise UnknownNameError("scenario", name, list(SCENARIOS))
    return SCENARIOS[name]
