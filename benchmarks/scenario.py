"""The one problem every library solves: lwr tracking a circle, with matched gains, weights and limits.

Conventions (taskqp → mink/pink). taskqp asks ``J q̇ = ẋ_d + K e`` with K in 1/s and weights w on squared
residuals; mink and pink solve for the displacement Δq = q̇ dt with ``J Δq = −α e`` and weights cost² on
squared residuals. So α = K dt, cost = √w, and their Tikhonov ``damping`` δ on ‖Δq‖² is taskqp's λ².
mink and pink have no feed-forward velocity on a frame task: the timed loops give taskqp its target's
velocity (its normal use) and the peers the pose only; the agreement check (``check.py``) compares all of
them without feed-forward at the same configurations and targets.

Collision rows. taskqp's damper is ``ḋ ≥ −ξ (d − d_s)/(d_i − d_s)`` for pairs closer than d_i; pink's
barrier ``ḋ ≥ −γ (d − d_min)`` on every pair (γ = ξ/(d_i − d_s), d_min = d_s); mink's
``CollisionAvoidanceLimit`` writes ``−ḋ dt ≤ g (d − d_min)/dt`` on the displacement (its bound is divided by
dt once more than its rows are), i.e. ``ḋ ≥ −(g/dt²)(d − d_min)``, so g = ξ dt²/(d_i − d_s) matches.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

import taskqp as tq
from taskqp.robot import _bundled_dir
from taskqp.trajectories.line import CircleTrajectory

DT = 0.01               # s, control period
RADIUS = 0.1            # m, circle radius around the home tool position
PERIOD = 2.0            # s, one revolution
NORMAL = (0.0, 0.0, 1.0)
GAIN_EE = 10.0          # 1/s, frame task gain K (mink/pink α = K dt)
GAIN_POSTURE = 1.0      # 1/s
WEIGHT_POSTURE = 1e-2   # taskqp weight (mink/pink cost = √w)
DAMPING = 1e-3          # taskqp λ; mink/pink damping = λ²
LIMIT_GAIN = 0.5        # joint position limits: q̇ ≤ gain (q_max − q)/dt, the same in all three libraries
D_S = 0.05              # m, collision safety distance
D_I = 0.3               # m, collision influence distance (mink: collision_detection_distance)
XI = 0.5                # m/s, velocity-damper gain of taskqp's CollisionConstraint
SPHERE_RADIUS = 0.04    # m
SPHERE_COUNTS = (1, 5, 10, 20)
FAR = np.array([5.0, 5.0, 5.0])  # m, a sphere no link comes near


def urdf_path() -> Path:
    """The bundled lwr URDF: pinocchio (taskqp, pink) and MuJoCo (mink) load this same file."""
    return _bundled_dir() / "lwr.urdf"


@dataclass
class Scenario:
    """The shared reference: robot, home pose, sampled targets (one revolution) and the sphere set."""

    robot: tq.Robot
    q_home: np.ndarray
    home: pin.SE3
    positions: np.ndarray       # (S, 3) target positions over one period, m
    velocities: np.ndarray      # (S, 3) their time derivatives, m/s
    spheres: np.ndarray         # (20, 3) sphere centres near the arm, m
    poses: list[pin.SE3] = field(default_factory=list)
    twists: list[np.ndarray] = field(default_factory=list)
    tool: str = "ee"            # the tool frame
    urdf: Path | None = None    # the URDF MuJoCo (mink) loads; None: the bundled lwr

    @property
    def samples(self) -> int:
        return len(self.positions)

    def scene(self, n: int, far: bool = False) -> tq.Scene:
        """A taskqp Scene with the first ``n`` spheres (or one far-away sphere)."""
        centres = [FAR] if far else list(self.spheres[:n])
        return tq.Scene([tq.Sphere(SPHERE_RADIUS, c, name=f"sphere_{k}") for k, c in enumerate(centres)])


def build_scenario(robot: tq.Robot | None = None, tool: str = "ee", urdf: Path | None = None) -> Scenario:
    """lwr (or ``robot``) at home, the tool target on a circle (radius 0.1 m, period 2 s) and 20 spheres close
    to the arm."""
    robot = robot if robot is not None else tq.load_robot("lwr")
    q_home = robot.q_home.copy()
    state = tq.State(robot, q_home)
    home = state.frame_pose(tool)
    traj = CircleTrajectory(home.translation, RADIUS, NORMAL, PERIOD)
    times = np.arange(round(PERIOD / DT)) * DT
    positions, velocities = traj.sample(times)
    spheres = place_spheres(robot, q_home, positions, 20)
    sc = Scenario(robot, q_home, home, np.asarray(positions), np.asarray(velocities), spheres, tool=tool, urdf=urdf)
    for p, v in zip(sc.positions, sc.velocities, strict=True):
        sc.poses.append(pin.SE3(home.rotation.copy(), p.copy()))
        sc.twists.append(np.concatenate([v, np.zeros(3)]))
    return sc


def _segments(robot: tq.Robot, q: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """World capsule axes (a, b, radius) of the robot's collision shapes at ``q``."""
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    out = []
    for s in robot.links:
        M = data.oMi[s.joint]
        out.append((M.act(s.a_local), M.act(s.b_local), s.radius))
    return out


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    L2 = float(ab @ ab)
    t = 0.0 if L2 < 1e-18 else min(max(float((p - a) @ ab) / L2, 0.0), 1.0)
    return float(np.linalg.norm(a + t * ab - p))


def place_spheres(robot: tq.Robot, q: np.ndarray, tool_path: np.ndarray, n: int, seed: int = 7) -> np.ndarray:
    """``n`` sphere centres 6–16 cm from the surface of some link at ``q`` (so that their rows are active,
    d < d_i), at least 6 cm from every link and 12 cm from the tool's path (so that tracking stays feasible)."""
    rng = np.random.default_rng(seed)
    segs = _segments(robot, q)
    movable = [k for k, s in enumerate(robot.links) if s.joint >= 2]  # around the arm, not the base column
    flange = [tool_path + np.array([0.0, 0.0, dz]) for dz in (0.0, 0.04, 0.08)]
    path = np.concatenate(flange)
    centres: list[np.ndarray] = []
    tries = 0
    while len(centres) < n:
        tries += 1
        if tries > 200000:  # pragma: no cover - the geometry above always admits 20
            raise RuntimeError("could not place the benchmark spheres")
        a, b, r = segs[int(rng.choice(movable))]
        base = a + rng.uniform(0.0, 1.0) * (b - a)
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        c = base + direction * (r + SPHERE_RADIUS + rng.uniform(0.06, 0.16))
        surface = [_segment_distance(c, sa, sb) - sr - SPHERE_RADIUS for sa, sb, sr in segs]
        if min(surface) < 0.06 or c[2] < 0.05:
            continue
        if np.min(np.linalg.norm(path - c, axis=1)) < 0.12 + SPHERE_RADIUS:
            continue
        if centres and np.min(np.linalg.norm(np.array(centres) - c, axis=1)) < 2 * SPHERE_RADIUS + 0.03:
            continue
        centres.append(c)
    return np.array(centres)


# -- pinocchio collision model for pink and the native floor ------------------------------------------------
def pin_collision_model(model: pin.Model, spheres: np.ndarray, urdf: str | Path | None = None) -> pin.GeometryModel:
    """The URDF's collision shapes (cylinders as capsules, as taskqp reads them) plus ``spheres`` fixed to the
    world, with one collision pair per (robot shape, sphere): the pairs taskqp evaluates."""
    import coal

    geom = pin.buildGeomFromUrdf(model, str(urdf if urdf is not None else urdf_path()), pin.COLLISION)
    for obj in geom.geometryObjects:
        if isinstance(obj.geometry, coal.Cylinder):
            obj.geometry = coal.Capsule(obj.geometry.radius, 2.0 * obj.geometry.halfLength)
    n_robot = len(geom.geometryObjects)
    for k, c in enumerate(spheres):
        geom.addGeometryObject(pin.GeometryObject(f"sphere_{k}", 0, 0, pin.SE3(np.eye(3), np.asarray(c, float)),
                                                  coal.Sphere(SPHERE_RADIUS)))
    for k in range(len(spheres)):
        for i in range(n_robot):
            geom.addCollisionPair(pin.CollisionPair(i, n_robot + k))
    return geom


# -- MuJoCo model for mink -----------------------------------------------------------------------------------
def mujoco_model(spheres: np.ndarray, urdf: Path | None = None) -> object:
    """The same URDF in MuJoCo (cylinders as capsules of the same size, meshes as MuJoCo's convex hulls, geoms
    named ``robot_i``) plus one
    mocap body per sphere (a mocap body is its own weld, so mink pairs every robot geom with it; a geom on the
    world body would skip link 1, whose parent is welded to the world)."""
    import mujoco

    spec = mujoco.MjSpec.from_file(str(urdf if urdf is not None else urdf_path()))
    for i, g in enumerate(spec.geoms):
        if g.type == mujoco.mjtGeom.mjGEOM_CYLINDER:
            g.type = mujoco.mjtGeom.mjGEOM_CAPSULE
        g.name = f"robot_{i}"
    for k, c in enumerate(spheres):
        body = spec.worldbody.add_body(name=f"obstacle_{k}", pos=list(map(float, c)), mocap=True)
        body.add_geom(name=f"sphere_{k}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[SPHERE_RADIUS, 0.0, 0.0])
    return spec.compile()


# -- the Franka Panda (example-robot-data) ---------------------------------------------------------------------
def build_panda_scenario(folder: Path, mesh: str = "hull") -> Scenario:
    """The same circle and 20 spheres around the Panda's tool (panda_hand_tcp); meshes as ``mesh``."""
    from taskqp.scenarios.real import load_example_robot, write_mujoco_urdf

    robot = load_example_robot("panda", mesh=mesh)
    return build_scenario(robot, "panda_hand_tcp", write_mujoco_urdf(robot, folder / "panda_mujoco.urdf"))
