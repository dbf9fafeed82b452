"""Section 6 scenarios: a DMP with the obstacle coupling term as the task source of the velocity controllers.

- ``dmp-sphere`` (Fig. 17): the LWR's tool reaches 0.44 m along a straight line learned from a minimum-jerk
  demonstration; a sphere sits on that line. Without the coupling term (49)-(54) the DMP path goes through
  the sphere; with it the path bends over the sphere and returns to the learned motion, while the links are
  kept away by the QP collision constraint (``"hqp"``) or by the null-space avoidance of EX (``"ex"``).
- ``dual-lwr-ball`` (Fig. 18-19): the two arms of ``dual_lwr`` carry an imaginary plate: the left tool follows
  a DMP along a straight line, the right tool holds its pose relative to the left one (``RelativeFrameTask``);
  a ball on the left tool's line is avoided through the DMP coupling, the right arm adapts to keep the
  relative pose, and the links avoid the ball below d_i = 0.25 m (the paper's value).

The paper gives d_i = 0.25 m and the shape of the experiment only; every other number is ours, chosen so that
the obstacle lies on the path, and listed with its unit in the dataclasses below (``params()``).

Registration: importing this module registers both scenarios in ``taskqp.scenarios.SCENARIOS``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ..constraints import AccelerationLimits, CollisionConstraint, JointLimits, VelocityLimits
from ..exceptions import UnknownNameError
from ..robot import Robot
from ..scene import Scene
from ..sim import SimLog, simulate
from ..solvers.ik import inverse_kinematics
from ..state import State
from ..tasks import AvoidanceTask, OrientationTask, PositionTask, PostureTask, RelativeFrameTask
from ..trajectories.dmp import DMP, ObstacleCoupling
from ..trajectories.dmp_source import DMPTarget
from .base import ObstacleSpec, ScenarioBase, register

__all__ = ["DMPSphereScenario", "DualArmBallScenario", "learn_reach", "minimum_jerk"]

_LWR_SEED = (0.0, -0.5, 0.0, 1.6, 0.0, -1.0, 0.0)   # rad, the LWR's home configuration
_TOOL_DOWN = np.diag([-1.0, 1.0, -1.0])   # R_y(pi): the tool z axis pointing down


def minimum_jerk(p0: ArrayLike, p1: ArrayLike, duration: float,
                 samples: int = 301) -> tuple[np.ndarray, np.ndarray]:
    """A straight minimum-jerk reach from ``p0`` to ``p1`` (m) in ``duration`` s: times (T,) s, positions (T, 3) m.

    ``s(t) = 10 u^3 - 15 u^4 + 6 u^5`` with ``u = t / duration``: rest to rest, peak speed 1.875 |p1 - p0| / T.
    """
    t = np.linspace(0.0, float(duration), int(samples))
    u = t / float(duration)
    s = 10.0 * u**3 - 15.0 * u**4 + 6.0 * u**5
    a, b = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
    return t, a + np.outer(s, b - a)


def learn_reach(p0: ArrayLike, p1: ArrayLike, duration: float, n_basis: int = 30,
                coupling: ObstacleCoupling | None = None) -> DMP:
    """A 3-D DMP (44)-(48) fitted to ``minimum_jerk(p0, p1, duration)``; ``coupling`` its term (49)-(53)."""
    t, y = minimum_jerk(p0, p1, duration)
    return DMP(n_basis=n_basis, coupling=coupling).fit(t, y)


def _coupling_of(spec: dict[str, float]) -> ObstacleCoupling:
    return ObstacleCoupling(gamma=spec["gamma"], beta=spec["beta"], eta=spec["eta"], d=spec["d"])


def _default_coupling() -> dict[str, float]:
    c = ObstacleCoupling()
    return {"gamma": c.gamma, "beta": c.beta, "eta": c.eta, "d": c.d}


def _new_figure(size: tuple[float, float]) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=120, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png", dpi=120)
    return path


def _sphere_mesh(center: np.ndarray, radius: float, n: int = 16) -> tuple[np.ndarray, ...]:
    u, v = np.meshgrid(np.linspace(0.0, 2.0 * np.pi, 2 * n), np.linspace(0.0, np.pi, n))
    return (center[0] + radius * np.cos(u) * np.sin(v), center[1] + radius * np.sin(u) * np.sin(v),
            center[2] + radius * np.cos(v))


# ------------------------------------------------------------------------------------------------------------
# dmp-sphere (Fig. 17)
# ------------------------------------------------------------------------------------------------------------
class _LearnedReach(ScenarioBase):
    """What the DMP scenarios share: a reach P1 -> P2 of duration tau learned as a DMP, run for 1.2 tau."""

    if TYPE_CHECKING:  # fields and methods of both DMP scenario dataclasses
        p1: tuple[float, float, float]
        p2: tuple[float, float, float]
        tau: float
        n_basis: int
        coupling: dict[str, float]
        t_start: float
        extra_time: float
        dt: float

        def start_configuration(self, robot: Robot) -> np.ndarray: ...

    @property
    def duration(self) -> float:
        """Simulated time, s: ``t_start + 1.2 tau + extra_time``."""
        return self.t_start + 1.2 * self.tau + self.extra_time

    def dmp(self) -> DMP:
        """The (tool's) DMP learned from the straight minimum-jerk demonstration, with the scenario's coupling."""
        return learn_reach(self.p1, self.p2, self.tau, self.n_basis, _coupling_of(self.coupling))

    def _simulate(self, robot: Robot, scene: Scene, stack: list[Any], tracked: PositionTask, source: DMPTarget,
                  method: str, solver: str, constraints: list[Any], options: dict[str, Any],
                  progress: bool | None, on_step: Callable | None, duration: float | None) -> SimLog:
        """Run ``solver`` on ``stack`` from the start configuration, ``tracked`` following ``source``; the log
        is labelled ``method`` and keeps the DMP path the source generated in ``info["dmp_path"]``."""
        log = simulate(robot, scene, self.start_configuration(robot), stack, tracked, source,
                       duration if duration is not None else self.duration, self.dt, solver, constraints,
                       scenario=self.name, progress=progress, on_step=on_step,
                       closed_form_limits=self.closed_form_limits, **options)
        log.method = method
        path = source.path()
        log.info["dmp_path"] = {"t": path.t, "y": path.y, "yd": path.yd}
        return log


@dataclass
class DMPSphereScenario(_LearnedReach):
    """Fig. 17: the LWR's tool reaches along a learned straight line past a sphere placed on it.

    The DMP is learned from a minimum-jerk demonstration ``p1 -> p2`` of ``tau`` s and started at ``t_start``
    (s). The coupling term (49)-(54) sees the sphere inflated by ``margin`` (m: the tool's 0.05 m flange radius
    plus clearance). Methods:

    - ``"plain"``: DMP without coupling, ``"hqp"`` on [tool, posture] with joint position/velocity limits
      only: the tool follows the learned line through the sphere (negative distance).
    - ``"plain-qp"``: DMP without coupling, ``"hqp"`` with the collision constraint as well: the links are
      kept ``d_s`` away, so the tool is pushed around the sphere and lags its target.
    - ``"dmp"``: DMP with coupling, ``"hqp"`` on [tool, posture] with joint limits and the collision
      constraint (d_s, d_i, xi) for the links.
    - ``"dmp-ex"``: DMP with coupling, the paper's EX (17)-(20) on [tool, avoidance] (closed form, links
      avoiding in the null space of the tool task, d_m, d_i, v_o).
    """

    name: str = "dmp-sphere"
    description: str = ("Fig. 17: LWR tool on a learned straight reach past a sphere on the path; the DMP coupling "
                        "term bends the tool path, the links avoid through the QP or the null space.")
    robot: str = "lwr"
    q_seed: tuple[float, ...] = _LWR_SEED       # rad; the start is the IK solution at p1 nearest to it
    p1: tuple[float, float, float] = (0.53, -0.22, 0.39)   # m, demonstration start
    p2: tuple[float, float, float] = (0.53, 0.22, 0.39)    # m, demonstration goal (0.44 m reach)
    tau: float = 2.5              # s, duration of the demonstration (and of the DMP, (44)-(48))
    n_basis: int = 30             # basis functions (47)
    obstacles: list[ObstacleSpec] = field(
        default_factory=lambda: [ObstacleSpec("sphere", 0.06, (0.53, 0.0, 0.37))])   # 2 cm below the line
    margin: float = 0.06          # m, added to the sphere's radius for the coupling term
    coupling: dict[str, float] = field(default_factory=_default_coupling)   # gamma, beta (1/rad), eta (1/m), d (m)
    d_m: float = 0.03             # m, critical distance of the avoidance task ("dmp-ex")
    d_i: float = 0.15             # m, influence distance (avoidance task and collision constraint)
    v_o: float = 0.3              # m/s, nominal avoiding speed (15)
    d_s: float = 0.005            # m, safety distance of the collision constraint
    xi: float = 0.5               # m/s, velocity-damper gain of the collision constraint
    ex_damping: float = 0.02      # λ of "dmp-ex"
    gain: float = 20.0            # 1/s, tool-position gain K
    max_feedback: float = 0.5     # m/s, cap on ‖K e‖
    posture_gain: float = 1.0     # 1/s
    posture_weight: float = 1e-3
    t_start: float = 0.1          # s, the DMP starts after this
    extra_time: float = 0.3       # s, simulated after 1.2 tau
    dt: float = 0.002             # s, control period
    methods: tuple[str, ...] = ("plain", "plain-qp", "dmp", "dmp-ex")
    plane: str = "yz"             # plane of the arm-motion figure (the detour is in y-z)
    showcase: str = "dmp"
    notes: list[str] = field(default_factory=list)

    def source(self, scene: Scene | None, coupled: bool = True) -> DMPTarget:
        """The DMP task source: coupled to ``scene``'s obstacles (their current positions, every step) or plain."""
        return DMPTarget(self.dmp(), obstacles=scene if coupled else None, margin=self.margin, t0=self.t_start,
                         max_step=self.dt)

    def start_configuration(self, robot: Robot) -> np.ndarray:
        """The configuration (rad) with the tool at ``p1``, by damped Newton steps from ``q_seed``."""
        task = PositionTask("ee", gain=1.0)
        task.set_target(self.p1)
        return inverse_kinematics(robot, self.q_seed, [task])

    def run(self, method: str, progress: bool | None = None, on_step: Callable | None = None,
            duration: float | None = None) -> SimLog:
        """Simulate ``method`` (``duration`` shortens the run, s). ``log.info["dmp_path"]`` holds the DMP path
        (t, y, yd: (T,), (T, 3) m, (T, 3) m/s) the source generated."""
        if method not in self.methods:
            raise UnknownNameError("method", method, list(self.methods))
        robot, scene = self.setup()
        coupled = method in ("dmp", "dmp-ex")
        source = self.source(scene, coupled)
        ee = PositionTask("ee", gain=self.gain, max_feedback=self.max_feedback)
        posture = PostureTask(robot.q_home, gain=self.posture_gain, weight=self.posture_weight)
        limits: list[Any] = [JointLimits(), VelocityLimits(), AccelerationLimits()]
        collision = CollisionConstraint(d_s=self.d_s, d_i=self.d_i, xi=self.xi)
        options: dict[str, Any] = {}
        if method == "plain":
            stack, constraints, solver = [ee, posture], limits, "hqp"
        elif method in ("plain-qp", "dmp"):
            stack, constraints, solver = [ee, posture], [*limits, collision], "hqp"
        else:
            avoid = AvoidanceTask(d_m=self.d_m, d_i=self.d_i, v_o=self.v_o)
            stack, constraints, solver = [ee, avoid], [], "ex"
            options["damping"] = self.ex_damping
        log = self._simulate(robot, scene, stack, ee, source, method, solver, constraints, options, progress,
                             on_step, duration)
        log.info["coupled"] = coupled
        return log

    def extra_figures(self, logs: dict[str, SimLog], out: Path) -> list[Path]:
        """Fig. 17: the tool paths of every run (the plain DMP's straight one in green, the coupled ones in blue)
        with the sphere, in 3-D and in the y-z plane of the detour (m). Returns the PNG written."""
        from matplotlib.patches import Circle

        _, scene = self.setup()
        fig = _new_figure((12.0, 5.2))
        grid = fig.add_gridspec(1, 2, width_ratios=(1.0, 1.25))
        ax3 = fig.add_subplot(grid[0, 0], projection="3d")
        ax = fig.add_subplot(grid[0, 1])
        styles = {"plain": ("green", "-", 2.0), "plain-qp": ("C1", "-", 1.6), "dmp": ("blue", "-", 2.4),
                  "dmp-ex": ("deepskyblue", "--", 1.6)}
        dmp_path = None
        for k, (method, log) in enumerate(logs.items()):
            color, ls, lw = styles.get(method, (f"C{k}", "-", 1.6))
            p = log.ee_position
            ax3.plot(p[:, 0], p[:, 1], p[:, 2], color=color, ls=ls, lw=lw, label=f"{method}: tool")
            ax.plot(p[:, 1], p[:, 2], color=color, ls=ls, lw=lw, label=f"{method}: tool")
            if log.info.get("coupled") and dmp_path is None:
                dmp_path = log.info["dmp_path"]["y"]
        if dmp_path is not None:
            ax.plot(dmp_path[:, 1], dmp_path[:, 2], color="black", ls=":", lw=1.0, label="coupled DMP path (target)")
        for obstacle in scene:
            c, r = np.asarray(obstacle.position), float(getattr(obstacle, "radius", 0.0))
            ax3.plot_surface(*_sphere_mesh(c, r), color="black", alpha=0.4, linewidth=0)
            ax.add_patch(Circle((c[1], c[2]), r, color="black", alpha=0.7))
            ax.add_patch(Circle((c[1], c[2]), r + self.margin, fill=False, ec="0.5", ls="--", lw=0.8,
                                label=f"sphere + margin {self.margin:g} m (seen by the coupling)"))
        lo = np.minimum(self.p1, self.p2) - 0.05
        hi = np.maximum(self.p1, self.p2) + 0.05
        half = float(np.max(hi - lo)) / 2.0
        mid = (lo + hi) / 2.0
        ax3.set_xlim(mid[0] - half, mid[0] + half)
        ax3.set_ylim(mid[1] - half, mid[1] + half)
        ax3.set_zlim(mid[2] - half / 2.0, mid[2] + 1.5 * half)
        ax3.set_box_aspect((1.0, 1.0, 1.0))
        ax3.view_init(elev=12.0, azim=-25.0)
        ax3.set_xlabel("x [m]")
        ax3.set_ylabel("y [m]")
        ax3.set_zlabel("z [m]")
        ax3.set_title("tool paths (3-D)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("y [m]")
        ax.set_ylabel("z [m]")
        ax.grid(True, alpha=0.3)
        ax.set_title("y-z plane of the detour")
        ax.legend(loc="lower left", fontsize="x-small")
        fig.suptitle("Fig. 17: DMP without (green) and with (blue) the obstacle coupling term (49)-(54)")
        return [_save(fig, Path(out) / f"{self.name}_paths.png")]


# ------------------------------------------------------------------------------------------------------------
# dual-lwr-ball (Fig. 18-19)
# ------------------------------------------------------------------------------------------------------------
@dataclass
class DualArmBallScenario(_LearnedReach):
    """Fig. 18-19: two LWRs carry an imaginary plate; a ball on the left tool's line is avoided by the DMP.

    The left tool's position follows a DMP learned from a straight minimum-jerk demonstration ``p1 -> p2``
    (tau s), coupled to the ball (radius + ``margin`` m); its orientation is held (tool pointing down). The right
    tool starts ``offset`` (m) from the left one with the same orientation and holds that relative pose
    (``RelativeFrameTask``), so when the left tool bends over the ball the right arm follows. Its nominal line
    (the plain DMP shifted by ``offset``) is logged as the error ``"right tool (nominal line)"``. The links avoid
    the ball below d_i = 0.25 m (the paper's value). Methods:

    - ``"ex"``: the paper's EX (17)-(20): level 1 = [left position, left orientation, relative pose] (12 rows),
      the 1-D avoidance rows in its null space (damping ``ex_damping``).
    - ``"nullspace"``: the exact compensating null-space solution over [left position + orientation],
      [relative pose], [avoidance] (damping ``nullspace_damping``).
    - ``"hqp"``: strict-hierarchy QP [left tool] > [relative pose] > [posture] with joint position/velocity
      limits and the collision constraint (d_s, d_i = 0.25 m, xi) on every link.
    """

    name: str = "dual-lwr-ball"
    description: str = ("Fig. 18-19: dual LWR, left tool on a learned straight line past a ball (DMP coupling), "
                        "right tool holding its pose relative to the left; links avoid below 0.25 m.")
    robot: str = "dual_lwr"
    q_seed: tuple[float, ...] = _LWR_SEED + _LWR_SEED   # rad
    p1: tuple[float, float, float] = (0.50, 0.45, 0.40)   # m, left tool: demonstration start
    p2: tuple[float, float, float] = (0.50, 0.05, 0.40)   # m, left tool: demonstration goal (0.4 m sideways)
    offset: tuple[float, float, float] = (0.0, -0.4, 0.0)  # m, right tool position minus left tool position
    tau: float = 3.0              # s, duration of the demonstration
    n_basis: int = 30
    obstacles: list[ObstacleSpec] = field(
        default_factory=lambda: [ObstacleSpec("ball", 0.06, (0.50, 0.25, 0.38))])   # on the left line
    margin: float = 0.06          # m, added to the ball's radius for the coupling term
    coupling: dict[str, float] = field(default_factory=_default_coupling)
    d_m: float = 0.03             # m, critical distance of the avoidance task
    d_i: float = 0.25             # m, avoidance active below this (paper)
    v_o: float = 0.3              # m/s
    d_s: float = 0.005            # m, safety distance of the collision constraint ("hqp")
    xi: float = 1.0               # m/s, velocity-damper gain (0.5 binds the fast wrist and costs tracking)
    ex_damping: float = 0.02
    nullspace_damping: float = 0.02
    gain: float = 20.0            # 1/s, left tool gain (position and orientation)
    relative_gain: float = 20.0   # 1/s
    max_feedback: float = 0.5     # m/s
    posture_gain: float = 1.0     # 1/s
    posture_weight: float = 1e-3
    t_start: float = 0.1          # s
    extra_time: float = 0.3       # s
    dt: float = 0.002             # s
    methods: tuple[str, ...] = ("ex", "nullspace", "hqp")
    plane: str = "yz"             # the motion and the detour are in y-z
    showcase: str = "hqp"
    notes: list[str] = field(default_factory=list)

    def start_poses(self) -> tuple[pin.SE3, pin.SE3]:
        """World poses of the left and right tools at the start (tool z axis down)."""
        left = pin.SE3(_TOOL_DOWN, np.array(self.p1, dtype=float))
        right = pin.SE3(_TOOL_DOWN, np.array(self.p1, dtype=float) + np.array(self.offset, dtype=float))
        return left, right

    def start_configuration(self, robot: Robot) -> np.ndarray:
        """Both tools at their start poses, by damped Newton steps from ``q_seed`` (rad)."""
        from ..tasks import FrameTask

        left, right = self.start_poses()
        tasks = [FrameTask("left_ee", gain=1.0), FrameTask("right_ee", gain=1.0)]
        tasks[0].set_target(left)
        tasks[1].set_target(right)
        return inverse_kinematics(robot, self.q_seed, tasks)

    def run(self, method: str, progress: bool | None = None, on_step: Callable | None = None,
            duration: float | None = None) -> SimLog:
        """Simulate ``method``; besides the stack's tasks, ``log.errors["right tool (nominal line)"]`` (m) is the
        right tool's distance to its nominal straight line, ``log.info["dmp_path"]`` the left DMP path."""
        if method not in self.methods:
            raise UnknownNameError("method", method, list(self.methods))
        robot, scene = self.setup()
        source = DMPTarget(self.dmp(), obstacles=scene, margin=self.margin, t0=self.t_start, max_step=self.dt)
        left, right = self.start_poses()
        left_position = PositionTask("left_ee", gain=self.gain, max_feedback=self.max_feedback,
                                     name="left tool position")
        left_rotation = OrientationTask("left_ee", gain=self.gain, name="left tool orientation")
        left_rotation.set_target(left.rotation)
        relative = RelativeFrameTask("left_ee", "right_ee", gain=self.relative_gain, name="relative pose")
        relative.set_target(left.actInv(right))
        avoid = AvoidanceTask(d_m=self.d_m, d_i=self.d_i, v_o=self.v_o)
        posture = PostureTask(robot.q_home, gain=self.posture_gain, weight=self.posture_weight)
        options: dict[str, Any] = {}
        constraints: list[Any] = []
        if method == "ex":
            stack: list[Any] = [[left_position, left_rotation, relative], avoid]
            options["damping"] = self.ex_damping
        elif method == "nullspace":
            stack = [[left_position, left_rotation], relative, avoid]
            options["damping"] = self.nullspace_damping
        else:
            stack = [[left_position, left_rotation], relative, posture]
            constraints = [JointLimits(), VelocityLimits(), AccelerationLimits(),
                           CollisionConstraint(d_s=self.d_s, d_i=self.d_i, xi=self.xi)]
        log = self._simulate(robot, scene, stack, left_position, source, method, method, constraints, options,
                             progress, on_step, duration)
        nominal = DMPTarget(self.dmp(), t0=self.t_start, max_step=self.dt)
        shift = np.array(self.offset, dtype=float)
        state = State(robot, log.q[0])
        right_positions = np.empty((len(log.t), 3))
        right_errors = np.empty(len(log.t))
        for k, t in enumerate(log.t):
            state.update(log.q[k])
            right_positions[k] = state.frame_position("right_ee")
            right_errors[k] = float(np.linalg.norm(nominal.sample(float(t))[0] + shift - right_positions[k]))
        log.errors["right tool (nominal line)"] = right_errors
        log.info["right_ee_position"] = right_positions
        return log

    def extra_figures(self, logs: dict[str, SimLog], out: Path) -> list[Path]:
        """Fig. 19 per method (distance ball-nearest link with d_i, joint velocities of each arm, task errors)
        and Fig. 18's tool paths of every method with the ball (x-z and x-y projections). Returns the PNGs."""
        written: list[Path] = []
        for method, log in logs.items():
            written.append(_save(self.fig19(log), Path(out) / f"{self.name}_{method}_fig19.png"))
        written.append(_save(self.paths_figure(logs), Path(out) / f"{self.name}_paths.png"))
        return written

    def fig19(self, log: SimLog) -> Any:
        """The four panels of Fig. 19 over time (s): distance (m), left and right joint velocities (rad/s),
        task errors (m, rad; log axis)."""
        fig = _new_figure((8.0, 10.0))
        ax_d, ax_l, ax_r, ax_e = fig.subplots(4, 1, sharex=True)
        t = log.t
        ax_d.plot(t, log.min_distance, color="C0", lw=1.6, label="ball - nearest link")
        ax_d.axhline(self.d_i, color="C3", ls="--", lw=1.0, label=f"d_i = {self.d_i:g} m (avoidance active below)")
        ax_d.set_ylabel("distance [m]")
        ax_d.set_title("distance between the ball and the nearest link")
        ax_d.legend(loc="best", fontsize="small")
        n = log.qdot.shape[1] // 2
        for ax, cols, side in ((ax_l, range(n), "left"), (ax_r, range(n, 2 * n), "right")):
            for k in cols:
                ax.plot(t, log.qdot[:, k], lw=1.1, label=f"joint {k % n + 1}")
            ax.set_ylabel("joint velocity [rad/s]")
            ax.set_title(f"{side} arm joint velocities")
            ax.legend(loc="upper right", fontsize="x-small", ncol=4)
        for name, values in log.errors.items():
            if name in ("avoidance", "posture"):
                continue
            ax_e.semilogy(t, np.maximum(values, 1e-12), lw=1.3, label=name)
        ax_e.set_ylabel("task error [m | rad]")
        ax_e.set_xlabel("time [s]")
        ax_e.set_title("task errors (left tool, relative pose, right tool to its nominal line)")
        ax_e.legend(loc="best", fontsize="x-small")
        for ax in (ax_d, ax_l, ax_r, ax_e):
            ax.grid(True, alpha=0.3)
        fig.suptitle(f"Fig. 19: {self.name} - {log.method}")
        return fig

    def paths_figure(self, logs: dict[str, SimLog]) -> Any:
        """Both tools' paths of every method with the ball, in the y-z plane of the detour (m)."""
        from matplotlib.patches import Circle

        _, scene = self.setup()
        fig = _new_figure((11.0, 4.6))
        ax = fig.add_subplot(1, 1, 1)
        for k, (method, log) in enumerate(logs.items()):
            left = log.ee_position
            right = log.info.get("right_ee_position")
            ax.plot(left[:, 1], left[:, 2], color=f"C{k}", lw=2.0, label=f"{method}: left tool")
            if right is not None:
                ax.plot(right[:, 1], right[:, 2], color=f"C{k}", lw=1.4, ls="--", label=f"{method}: right tool")
        for obstacle in scene:
            c, r = np.asarray(obstacle.position), float(getattr(obstacle, "radius", 0.0))
            ax.add_patch(Circle((c[1], c[2]), r, color="orange", alpha=0.85, label=f"ball, r = {r:g} m"))
        start = np.array(self.p1, dtype=float)
        shift = np.array(self.offset, dtype=float)
        for p, q, label in ((start, np.array(self.p2), "left line"), (start + shift, np.array(self.p2) + shift,
                                                                       "right line")):
            ax.plot([p[1], q[1]], [p[2], q[2]], color="0.6", lw=0.8, ls=":")
            ax.annotate(label, (q[1], q[2]), textcoords="offset points", xytext=(0, -12), fontsize="x-small",
                        color="0.4", ha="center")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("y [m]")
        ax.set_ylabel("z [m]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize="x-small", ncol=2)
        ax.set_title("y-z plane: the left tool bends over the ball, the right tool keeps the relative pose")
        fig.suptitle("Fig. 18: bimanual motion with a DMP avoiding the ball")
        return fig


register(DMPSphereScenario())
register(DualArmBallScenario())
