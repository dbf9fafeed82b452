"""The paper's experiments with a tracked human: ``lwr-human`` (section 4.5) and ``dual-lwr-plate`` (section 5.3).

Both scenarios run the whole perception chain in simulation: a synthetic human arm (shoulder, elbow, wrist,
hand, :func:`taskqp.perception.synthetic_human_arm`) reaches into the workspace and is "seen" by a depth camera at
``sensor_rate`` Hz with ``sensor_noise`` m of noise, in the camera frame; the camera is calibrated to the robot
base as in the paper (the hand put at ``calibration_targets``, ≥ 4 point pairs, measured with
``calibration_noise`` m of noise, least-squares rigid fit, :func:`taskqp.perception.fit_rigid_transform`); the
tracker (:class:`taskqp.perception.HumanTracker`) turns each frame, with the *estimated* calibration, into capsules
around the arm's bones (or a point cloud) that move in the scene, with finite-difference velocities.
``simulate(before_step=...)`` feeds the frames as the simulated time reaches their stamps (sample and hold
between frames; ``before_step`` runs before the State update, so a frame reaches the controller at the first
control step at or after its stamp). ``recording`` (a CSV/NPZ path) replays a recorded stream instead of the
synthetic one.

The avoidance task uses the paper's avoiding velocity ẋ_o = α_v v_o (15) (``avoid_obstacle_velocity=False``);
the estimated human velocity enters the QP collision constraint of ``"hqp"`` (the distance may not shrink faster
than ξ (d − d_s)/(d_i − d_s) relative to the moving human). ``"hqp"`` runs with ``AccelerationLimits`` at the
robot's ``a_max`` (the LWR's assumed 12–22 rad/s², see robots/generate.py), as a real arm would: its commands
never change a joint velocity faster than that. Under that limit the damper's gain ξ and the human's reach
(2.7 s from the first keyframe to the elbow) are chosen so that the collision rows stay feasible while the
tracked human velocity (finite differences of 30 Hz frames) steps from frame to frame; the relative-pose gain
of the plate is 40 1/s so that the right hand follows the left one within 1 mm.

The paper gives the robots (KUKA LWR, two for section 5.3), the controllers (AP (23), PWDLS (42)) and that the
human is tracked by a Kinect calibrated with ≥ 4 point pairs; the camera pose, the human's path, distances and
gains are ours and are listed by ``params()``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from ..constraints import AccelerationLimits, CollisionConstraint, JointLimits, VelocityLimits
from ..exceptions import UnknownNameError
from ..perception import HumanStream, HumanTracker, StreamPlayer, fit_rigid_transform, look_at, synthetic_human_arm
from ..robot import BUNDLED, Robot, load_robot
from ..scene import Scene
from ..sim import SimLog, simulate
from ..state import State
from ..tasks import AvoidanceTask, OrientationTask, PositionTask, PostureTask, RelativeFrameTask
from .base import ScenarioBase, register

__all__ = ["HumanScenario", "LwrHumanScenario", "PlateScenario", "plate_figure"]

_LWR_HOME = tuple(BUNDLED["lwr"]["q_home"])
Keyframes = tuple[tuple[float, tuple[float, float, float]], ...]


class _Hold:
    """A 'trajectory' that stays at one position (m): the tool holds its place."""

    def __init__(self, position: np.ndarray) -> None:
        self.position = np.array(position, dtype=float)

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        return self.position.copy(), np.zeros(3)


@dataclass
class HumanScenario(ScenarioBase):
    """What both human scenarios share: robot start, camera, calibration, the human's path, distances, timing.

    Units: m, s, m/s, rad. ``keyframes`` are ``(t (s), wrist position (m, base frame))`` of the human arm,
    ``shoulder`` its fixed shoulder (m, base frame). Subclasses define the stacks and the run.
    """

    name: str
    description: str
    robot: str
    q_start: tuple[float, ...]
    shoulder: tuple[float, float, float]
    keyframes: Keyframes
    arm_lengths: tuple[float, float, float] = (0.30, 0.27, 0.08)  # m: upper arm, forearm, hand
    elbow_pole: tuple[float, float, float] = (0.0, 0.0, -1.0)     # the human's elbow bends towards this
    human_mode: str = "capsules"   # "capsules" (skeleton edges) or "cloud" (sparse depth points)
    human_radius: float = 0.06     # m, capsule radius (cloud mode: inflation of every point)
    cloud_points: int = 48         # points per frame in cloud mode
    sensor_rate: float = 30.0      # Hz, camera frame rate
    sensor_noise: float = 0.002    # m, standard deviation of every measured coordinate
    camera_eye: tuple[float, float, float] = (2.0, 0.3, 1.2)      # m, camera position (base frame)
    camera_target: tuple[float, float, float] = (0.2, 0.2, 0.6)   # m, point the camera looks at
    calibration_targets: tuple[tuple[float, float, float], ...] = (
        (0.50, 0.00, 0.40), (0.45, 0.30, 0.65), (0.30, -0.35, 0.50),
        (0.60, -0.15, 0.80), (0.35, 0.25, 0.30), (0.25, 0.35, 0.90))  # m, tool positions of the calibration
    calibration_noise: float = 0.002  # m, noise of the hand positions measured by the camera
    recording: str | None = None   # CSV/NPZ stream to replay instead of the synthetic arm
    seed: int = 0
    d_m: float = 0.2               # m, critical distance (avoidance velocity (15)-(16) below it)
    d_i: float = 0.4               # m, influence distance
    d_s: float = 0.05              # m, safety distance of the QP collision constraint
    v_o: float = 0.3               # m/s, nominal avoiding speed
    avoid_obstacle_velocity: bool = False  # True: add the human's approach speed to ẋ_o (not in (15))
    xi: float = 0.5                # m/s, velocity-damper gain of the collision constraint
    dt: float = 0.002              # s, control period
    duration: float = 4.0          # s
    methods: tuple[str, ...] = ()
    plane: str = "yz"
    showcase: str = "hqp"
    notes: list[str] = field(default_factory=list)

    # -- perception ------------------------------------------------------------------------------------
    def camera_pose(self) -> pin.SE3:
        """The true camera pose (camera → base), from ``camera_eye`` and ``camera_target``."""
        return look_at(self.camera_eye, self.camera_target)

    def calibration_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """(camera points, base points) (N, 3) m: the hand seen by the camera at the tool's positions."""
        base = np.array(self.calibration_targets, dtype=float)
        T = self.camera_pose()
        rng = np.random.default_rng(self.seed + 1000)
        camera = (base - T.translation) @ T.rotation + rng.normal(0.0, self.calibration_noise, base.shape)
        return camera, base

    def calibrate(self) -> tuple[pin.SE3, float]:
        """The estimated camera → base transform and its RMS residual (m)."""
        return fit_rigid_transform(*self.calibration_pairs())

    def calibration_error(self) -> tuple[float, float]:
        """(rotation error in deg, translation error in m) of the estimated calibration against the truth."""
        estimate, _ = self.calibrate()
        truth = self.camera_pose()
        angle = float(np.degrees(np.linalg.norm(pin.log3(estimate.rotation @ truth.rotation.T))))
        return angle, float(np.linalg.norm(estimate.translation - truth.translation))

    def stream(self) -> HumanStream:
        """The camera frames of the human: the ``recording`` if set, else the synthetic arm."""
        if self.recording is not None:
            return HumanStream.load(self.recording)
        return synthetic_human_arm([(t, p) for t, p in self.keyframes], self.shoulder, self.camera_pose(),
                                   rate=self.sensor_rate,
                                   kind="cloud" if self.human_mode == "cloud" else "skeleton",
                                   noise=self.sensor_noise, lengths=self.arm_lengths, elbow_pole=self.elbow_pole,
                                   n_cloud=self.cloud_points, duration=self.duration, seed=self.seed)

    def tracker(self, scene: Scene) -> HumanTracker:
        """A tracker with the estimated calibration that puts the human into ``scene``."""
        return HumanTracker(self.calibrate()[0], scene, mode=self.human_mode, radius=self.human_radius)

    # -- the CLI interface ------------------------------------------------------------------------------
    def params(self) -> dict[str, Any]:
        """Every parameter (SI units), plus the calibration's residual and error against the true pose."""
        out = super().params()
        _, rms = self.calibrate()
        rot, trans = self.calibration_error()
        out.update(calibration_rms=rms, calibration_rotation_error_deg=rot, calibration_translation_error=trans)
        return out

    def setup(self) -> tuple[Robot, Scene]:
        """A fresh robot and a scene with the human at its first frame."""
        robot, scene, _, _ = self._world()
        return robot, scene

    def start_configuration(self, robot: Robot) -> np.ndarray:
        """The start configuration (rad)."""
        return robot.check_q(np.array(self.q_start, dtype=float), f"{self.name} q_start")

    def _world(self) -> tuple[Robot, Scene, HumanTracker, StreamPlayer]:
        robot = load_robot(self.robot)
        scene = Scene()
        tracker = self.tracker(scene)
        player = tracker.follow(self.stream(), clock=scene)
        player.advance_to(0.0)
        return robot, scene, tracker, player

    def _check_method(self, method: str) -> None:
        if method not in self.methods:
            raise UnknownNameError("method", method, list(self.methods))

    @staticmethod
    def _limits(d_s: float, d_i: float, xi: float) -> list[Any]:
        """The hard constraints of ``"hqp"``: joint, velocity and acceleration limits (the robot's ``a_max``) and
        the collision damper."""
        return [JointLimits(), VelocityLimits(), AccelerationLimits(), CollisionConstraint(d_s=d_s, d_i=d_i, xi=xi)]

    def _finish(self, log: SimLog, method: str, tracker: HumanTracker, extra: Mapping[str, list[float]]) -> SimLog:
        log.method = method
        for key, values in extra.items():
            log.info[key] = np.array(values[:len(log.t)])
        log.info["frames_accepted"] = tracker.accepted
        log.info["frames_skipped"] = tracker.skipped
        return log


@dataclass
class LwrHumanScenario(HumanScenario):
    """Section 4.5: the LWR holds its tool pose while a tracked human arm reaches for its elbow.

    ``"ap"``: the paper's approximate solution (23), ``[[tool position, tool orientation], avoidance]`` with
    λ = ``paper_damping``. ``"hqp"``: the strict hierarchy ``[[tool position, tool orientation], avoidance,
    posture]`` with joint, velocity and collision constraints (d ≥ d_s). ``hold_orientation=False`` holds the
    tool position only (three more degrees of freedom for the avoidance).
    """

    gain: float = 20.0               # 1/s, tool position and orientation gains
    hold_orientation: bool = True
    paper_damping: float = 0.02      # λ of "ap"
    posture_weight: float = 1e-3

    def run(self, method: str, progress: bool | None = None, on_step: Callable | None = None,
            duration: float | None = None) -> SimLog:
        """Simulate ``method``; ``log.info["human_tool_distance"]`` (T,) m is the tool–human distance."""
        self._check_method(method)
        robot, scene, tracker, player = self._world()
        q0 = self.start_configuration(robot)
        tool = PositionTask("ee", gain=self.gain, name="tool")
        main: list[Any] = [tool]
        if self.hold_orientation:
            main.append(OrientationTask("ee", gain=self.gain, name="tool-orientation"))
        avoid = AvoidanceTask(d_m=self.d_m, d_i=self.d_i, v_o=self.v_o, obstacle_velocity=self.avoid_obstacle_velocity)
        if method == "ap":
            stack: list[Any] = [main, avoid]
            constraints: list[Any] = []
            options: dict[str, Any] = {"damping": self.paper_damping} if self.paper_damping else {}
        else:
            stack = [main, avoid, PostureTask(q0, gain=1.0, weight=self.posture_weight)]
            constraints = self._limits(self.d_s, self.d_i, self.xi)
            options = {}
        hold = _Hold(State(robot, q0).frame_position("ee"))
        extra: dict[str, list[float]] = {"human_tool_distance": []}

        def record(state: State, solution: Any) -> None:
            extra["human_tool_distance"].append(tracker.distance_to(state.frame_position("ee")))
            if on_step is not None:
                on_step(state, solution)

        log = simulate(robot, scene, q0, stack, tool, hold, duration if duration is not None else self.duration,
                       self.dt, method, constraints, scenario=self.name, progress=progress, on_step=record,
                       before_step=player, closed_form_limits=self.closed_form_limits, **options)
        return self._finish(log, method, tracker, extra)


@dataclass
class PlateScenario(HumanScenario):
    """Section 5.3: two LWRs hold a plate (hands' relative pose fixed, plate level) while a human arm comes
    towards the left arm.

    Tasks: ``relative`` = the right hand's pose in the left hand's frame (6 rows); ``level`` = the left hand's
    tilt about the world x and y axes (2 rows: the plate normal stays vertical, the yaw is free); ``plate`` =
    the left hand's position (the plate's place, given up to avoid); ``posture`` = the start configuration.
    ``"pwdls"`` (42): one weighted level ``[avoidance, relative, level, plate, posture]`` with p = 1/weight.
    ``"hqp"``: ``[avoidance (inequality inside d_m), [relative, level], [plate, posture]]`` with joint, velocity
    and collision constraints (d ≥ d_s). The log's tracking error is the plate's displacement (m);
    ``log.info`` holds ``plate_tilt_deg``, ``relative_position_error`` (m) and ``relative_rotation_error_deg``.
    """

    plate_gain: float = 10.0         # 1/s, relative-pose and level gains
    plate_hold_gain: float = 2.0     # 1/s, return of the plate to its place
    avoid_weight: float = 100.0      # PWDLS weights (p = 1/weight)
    plate_weight: float = 10.0
    plate_hold_weight: float = 10.0
    posture_weight: float = 0.01
    pwdls_damping: float = 0.05      # λ of PWDLS (38)

    def plate_normal_local(self, robot: Robot) -> np.ndarray:
        """The plate normal in the left hand's frame: the world vertical at the start."""
        R0 = State(robot, self.start_configuration(robot)).frame_pose("left_ee").rotation
        return R0.T @ np.array([0.0, 0.0, 1.0])

    def run(self, method: str, progress: bool | None = None, on_step: Callable | None = None,
            duration: float | None = None) -> SimLog:
        """Simulate ``method``; the plate errors per step go into ``log.info``."""
        self._check_method(method)
        robot, scene, tracker, player = self._world()
        q0 = self.start_configuration(robot)
        state0 = State(robot, q0)
        relative = RelativeFrameTask("left_ee", "right_ee", gain=self.plate_gain, name="plate-relative")
        relative.set_target(relative.relative_pose(state0))
        level = OrientationTask("left_ee", gain=self.plate_gain, axes="rxry", name="plate-level")
        level.set_target(state0.frame_pose("left_ee").rotation)
        plate = PositionTask("left_ee", gain=self.plate_hold_gain, name="plate-position")
        posture = PostureTask(q0, gain=1.0, weight=self.posture_weight)
        if method == "pwdls":
            avoid = AvoidanceTask(d_m=self.d_m, d_i=self.d_i, v_o=self.v_o, weight=self.avoid_weight,
                                  obstacle_velocity=self.avoid_obstacle_velocity)
            for task, weight in ((relative, self.plate_weight), (level, self.plate_weight),
                                 (plate, self.plate_hold_weight)):
                task.weight = weight
            stack: list[Any] = [[avoid, relative, level, plate, posture]]
            constraints: list[Any] = []
            options: dict[str, Any] = {"damping": self.pwdls_damping}
        else:
            avoid = AvoidanceTask(d_m=self.d_m, d_i=self.d_i, v_o=self.v_o, inequality=True,
                                  obstacle_velocity=self.avoid_obstacle_velocity)
            stack = [avoid, [relative, level], [plate, posture]]
            constraints = self._limits(self.d_s, self.d_i, self.xi)
            options = {}
        normal_local = self.plate_normal_local(robot)
        target = relative.target
        extra: dict[str, list[float]] = {"plate_tilt_deg": [], "relative_position_error": [],
                                         "relative_rotation_error_deg": []}

        def record(state: State, solution: Any) -> None:
            n = state.frame_pose("left_ee").rotation @ normal_local
            extra["plate_tilt_deg"].append(float(np.degrees(np.arccos(np.clip(n[2], -1.0, 1.0)))))
            error = relative.relative_pose(state).actInv(target)
            extra["relative_position_error"].append(float(np.linalg.norm(error.translation)))
            extra["relative_rotation_error_deg"].append(float(np.degrees(np.linalg.norm(pin.log3(error.rotation)))))
            if on_step is not None:
                on_step(state, solution)

        hold = _Hold(state0.frame_position("left_ee"))
        log = simulate(robot, scene, q0, stack, plate, hold, duration if duration is not None else self.duration,
                       self.dt, method, constraints, scenario=self.name, progress=progress, on_step=record,
                       before_step=player, closed_form_limits=self.closed_form_limits, **options)
        return self._finish(log, method, tracker, extra)

    def extra_figures(self, logs: Mapping[str, SimLog], out: Path | str) -> list[Path]:
        """Fig. 16 per method: human–robot distance, joint velocities of each arm, plate task errors (PNG)."""
        out = Path(out)
        return [plate_figure(log, out / f"{self.name}_{method}_fig16.png", d_m=self.d_m, d_s=self.d_s)
                for method, log in logs.items()]


def plate_figure(log: SimLog, path: Path | str, d_m: float | None = None, d_s: float | None = None) -> Path:
    """The four panels of the paper's Fig. 16 for one run, written as PNG to ``path``: closest distance between
    the human and the robot (m), joint velocities of the left and of the right arm (rad/s), plate task error
    (tilt of the plate normal in deg, relative hand position error in mm)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    t = np.asarray(log.t)
    fig = Figure(figsize=(8.0, 9.5), dpi=120, layout="constrained")
    FigureCanvasAgg(fig)
    ax_d, ax_l, ax_r, ax_e = fig.subplots(4, 1, sharex=True)
    distance = np.where(np.isfinite(log.min_distance), log.min_distance, np.nan)
    ax_d.plot(t, distance, color="C0", lw=1.5, label="human – nearest link")
    if d_m is not None:
        ax_d.axhline(d_m, color="C3", ls="--", lw=1.1, label=f"d_m = {d_m:g} m")
    if d_s is not None:
        ax_d.axhline(d_s, color="C1", ls=":", lw=1.1, label=f"d_s = {d_s:g} m")
    ax_d.set_ylabel("distance [m]")
    ax_d.set_title("closest distance between the human and the robot")
    ax_d.legend(loc="best", fontsize="small")
    names = list(log.joint_names)
    for ax, side in ((ax_l, "left"), (ax_r, "right")):
        cols = [k for k, n in enumerate(names) if n.startswith(side)] or list(range(len(names)))
        for k in cols:
            ax.plot(t, log.qdot[:, k], lw=1.1, label=names[k].replace(f"{side}_lwr_", ""))
        ax.set_ylabel("joint velocity [rad/s]")
        ax.set_title(f"joint velocities, {side} arm")
        ax.legend(loc="upper right", fontsize="x-small", ncol=4)
    tilt = log.info.get("plate_tilt_deg")
    rel = log.info.get("relative_position_error")
    if tilt is not None:
        ax_e.plot(t[:len(tilt)], tilt, color="C2", lw=1.4, label="plate tilt [deg]")
    if rel is not None:
        ax_e.plot(t[:len(rel)], 1e3 * np.asarray(rel), color="C4", lw=1.2, label="relative hand position error [mm]")
    ax_e.set_ylabel("plate task error")
    ax_e.set_xlabel("time [s]")
    ax_e.set_title("plate task error (keeping the bottle balanced)")
    ax_e.legend(loc="best", fontsize="small")
    for ax in (ax_d, ax_l, ax_r, ax_e):
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"{log.scenario} — {log.method}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png")
    return path


LWR_HUMAN = register(LwrHumanScenario(
    name="lwr-human",
    description="Section 4.5: the LWR holds its tool pose while a tracked human arm (depth camera, calibrated "
                "by a rigid fit) reaches for its elbow; AP (23) vs HQP with a collision constraint.",
    robot="lwr",
    q_start=_LWR_HOME,
    shoulder=(0.20, 0.62, 1.05),
    keyframes=((0.3, (0.20, 0.62, 0.52)), (3.0, (0.19, 0.14, 0.78)), (3.6, (0.19, 0.14, 0.78)),
               (4.6, (0.20, 0.62, 0.52))),
    duration=5.0,
    xi=1.5,
    methods=("ap", "hqp"),
    plane="yz",
))

PLATE = register(PlateScenario(
    name="dual-lwr-plate",
    description="Section 5.3: two LWRs hold a plate level (relative pose of the hands fixed) while a tracked "
                "human arm comes towards the left arm; PWDLS (42) vs HQP [collision, plate, posture].",
    robot="dual_lwr",
    q_start=_LWR_HOME + _LWR_HOME,
    shoulder=(0.20, 0.92, 1.05),
    keyframes=((0.3, (0.20, 0.92, 0.52)), (3.0, (0.19, 0.44, 0.78)), (3.6, (0.19, 0.44, 0.78)),
               (4.6, (0.20, 0.92, 0.52))),
    duration=5.0,
    dt=0.004,
    xi=1.0,
    plate_gain=40.0,
    methods=("pwdls", "hqp"),
    plane="xy",
))
