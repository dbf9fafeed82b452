"""Robot: a pinocchio model with its collision geometry, limits and tool frames; the bundled robots.

Collision shapes come from the URDF's ``<collision>`` tags. pinocchio's URDF parser does not read ``<capsule>``,
so robot links are described with cylinders and spheres; taskqp reads every robot cylinder as the capsule of
the same radius and length (a swept link has rounded ends), which keeps distances smooth and lets the
sphere/capsule distances be computed in one batched call.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from ._checks import as_vector, positive
from .exceptions import InvalidInputError, ShapeError, UnknownNameError, URDFError
from .geometry.hulls import ConvexPart, convex_part, convex_parts, mesh_is_convex
from .geometry.pair_kernels import all_finite
from .robots.generate import acceleration_limits
from .urdf import read_urdf, srdf_disabled_pairs

#: How mesh links enter the distances: their convex hull (exact for convex meshes), the hulls of a few
#: clusters of their triangles, or only the capsules that contain them (fastest, conservative).
MESH_MODES = ("hull", "parts", "capsules")


@dataclass(frozen=True)
class LinkShape:
    """One robot collision shape as a capsule (a sphere has zero length), in its parent joint's frame."""

    name: str              # link (body frame) name
    geometry_index: int    # index in the robot's collision GeometryModel
    joint: int             # parent joint id
    a_local: np.ndarray    # one end of the capsule axis, parent joint frame, m
    b_local: np.ndarray    # the other end, m
    radius: float          # m
    primitive: bool        # True: the capsule is the shape (URDF sphere or cylinder); False: it contains it
    hull: ConvexPart | None = None  # the exact convex shape (box, convex mesh or part), joint frame; None: capsule


def _bundled_dir() -> Path:
    try:
        path = Path(str(resources.files("taskqp.robots")))
        if (path / "lwr.urdf").exists():
            return path
    except ModuleNotFoundError:  # pragma: no cover - running from a source tree without install
        pass
    return Path(__file__).resolve().parent.parent / "robots"


# Home configurations (rad): planar arms slightly bent so that the first step is not singular; the LWR with
# a bent elbow and the tool pointing forward and down.
_LWR_HOME = [0.0, -0.5, 0.0, 1.6, 0.0, -1.0, 0.0]
BUNDLED: dict[str, dict] = {
    "planar3": {"file": "planar3.urdf", "q_home": [0.4, -0.6, -0.6]},
    "planar4": {"file": "planar4.urdf", "q_home": [0.3, -0.4, -0.5, -0.5]},
    "planar5": {"file": "planar5.urdf", "q_home": [0.3, -0.3, -0.4, -0.4, -0.3]},
    "lwr": {"file": "lwr.urdf", "q_home": _LWR_HOME},
    "dual_lwr": {"file": "dual_lwr.urdf", "q_home": _LWR_HOME + _LWR_HOME},
}


def load_robot(name: str) -> Robot:
    """Load a bundled robot: ``"planar3"``, ``"planar4"``, ``"planar5"``, ``"lwr"`` or ``"dual_lwr"``."""
    if name not in BUNDLED:
        raise UnknownNameError("robot", name, list(BUNDLED))
    spec = BUNDLED[name]
    robot = Robot.from_urdf(_bundled_dir() / spec["file"], name=name)
    robot.ignored_pairs = None
    robot.q_home = robot.clip(np.array(spec["q_home"], dtype=float))
    robot.a_max = np.array(acceleration_limits(name))  # stated in robots/generate.py (URDF has no such field)
    return robot


#: Time (s) in which a joint of a user URDF is assumed to reach its velocity limit: its default acceleration
#: limit is v_max / DEFAULT_ACCELERATION_TIME (URDF has no acceleration field); set ``robot.a_max`` to override.
DEFAULT_ACCELERATION_TIME = 0.2
#: Default acceleration limit (rad/s² or m/s²) of a joint without a velocity limit.
DEFAULT_ACCELERATION = 10.0


class Robot:
    """A kinematic chain (pinocchio ``Model``) with its collision ``GeometryModel``, limits and tool frames.

    Attributes: ``nq``, ``nv``, ``joint_names``, ``q_min``/``q_max`` (rad or m), ``v_max`` (rad/s or m/s),
    ``a_max`` (rad/s² or m/s²), ``q_home``, ``end_effectors`` (tool frame names), ``links`` (the collision shapes:
    capsules, and for boxes and meshes the convex hull with a capsule containing it), ``ignored_pairs`` (link
    pairs never checked for self-collision), ``locked`` (joints held fixed by ``from_urdf``).

    The limits and ``q_home`` are validated properties returning read-only arrays: assign a new vector to
    change them (``set_position_limits`` moves both position bounds at once). Every change increments
    ``version``, which solvers that cache limits compare to know when to read them again.
    """

    def __init__(self, model: pin.Model, collision_model: pin.GeometryModel, name: str = "robot",
                 end_effectors: list[str] | None = None, q_home: np.ndarray | None = None,
                 v_max: np.ndarray | None = None, mesh: str = "hull", mesh_parts: int = 4) -> None:
        self.model = model
        self.collision_model = collision_model
        self.name = name
        self.nq = model.nq
        self.nv = model.nv
        self.joint_names = [model.names[j] for j in range(1, model.njoints)]
        self._version = 0
        self._q_min, self._q_max = self._check_position_limits(model.lowerPositionLimit, model.upperPositionLimit)
        if v_max is None:  # a URDF velocity of 0 means "not given": unbounded
            urdf_v_max = np.array(model.velocityLimit, dtype=float)
            urdf_v_max[urdf_v_max <= 0] = np.inf
            self._v_max = self._check_v_max(urdf_v_max)
        else:
            self._v_max = self._check_v_max(v_max)
        self.frame_names = [f.name for f in model.frames]
        self._frame_ids = {f.name: i for i, f in enumerate(model.frames)}
        self.end_effectors = end_effectors if end_effectors is not None else self._find_tool_frames()
        for frame in self.end_effectors:
            self.frame_id(frame)
        self.mesh, self.mesh_parts = mesh, mesh_parts
        self.links = self._link_shapes()
        #: Link-name pairs skipped by self-collision (None: the bundled robots' rule, see self_collision_pairs).
        self.ignored_pairs: set[frozenset[str]] | None = None
        self.locked: dict[str, float] = {}  # joints locked by from_urdf -> their values (rad or m)
        self.urdf_xml: str | None = None     # the URDF as from_urdf read it (absolute mesh paths)
        self.package_dirs: list[str] = []    # the folders from_urdf searched for package:// meshes
        self.link_names = sorted({shape.name for shape in self.links})
        neutral = pin.neutral(model)
        self._q_home = _frozen(self.clip(neutral) if q_home is None else self.check_q(q_home, "q_home"))

    # -- limits (validated on every write; each change bumps ``version``) ---------------------------------
    @property
    def version(self) -> int:
        """Incremented on every change of ``q_min``, ``q_max``, ``v_max`` or ``q_home``: a cache of these
        values is current while its recorded version equals this one."""
        return self._version

    def _limits_changed(self) -> None:
        self._version += 1

    @property
    def q_min(self) -> np.ndarray:
        """Lower position limits, rad or m (nq,), -inf where unbounded (read-only)."""
        return self._q_min

    @q_min.setter
    def q_min(self, value: np.ndarray) -> None:
        self._q_min, _ = self._check_position_limits(value, self._q_max)
        self._limits_changed()

    @property
    def q_max(self) -> np.ndarray:
        """Upper position limits, rad or m (nq,), +inf where unbounded (read-only)."""
        return self._q_max

    @q_max.setter
    def q_max(self, value: np.ndarray) -> None:
        _, self._q_max = self._check_position_limits(self._q_min, value)
        self._limits_changed()

    def set_position_limits(self, q_min: np.ndarray, q_max: np.ndarray) -> None:
        """Replace both position limits at once (rad or m), checked together: q_min <= q_max."""
        self._q_min, self._q_max = self._check_position_limits(q_min, q_max)
        self._limits_changed()

    @property
    def v_max(self) -> np.ndarray:
        """Velocity limits |q̇_i| <= v_max_i, rad/s or m/s (nv,), each > 0, +inf where unbounded (read-only)."""
        return self._v_max

    @v_max.setter
    def v_max(self, value: np.ndarray) -> None:
        self._v_max = self._check_v_max(value)
        self._limits_changed()

    @property
    def q_home(self) -> np.ndarray:
        """Home configuration, rad or m (nq,), finite (read-only)."""
        return self._q_home

    @q_home.setter
    def q_home(self, value: np.ndarray) -> None:
        self._q_home = _frozen(self.check_q(value, "q_home"))
        self._limits_changed()

    def _check_position_limits(self, q_min: object, q_max: object) -> tuple[np.ndarray, np.ndarray]:
        lower = _limit_vector(q_min, self.model.nq, f"q_min for robot {self.name!r} (nq={self.model.nq})")
        upper = _limit_vector(q_max, self.model.nq, f"q_max for robot {self.name!r} (nq={self.model.nq})")
        bad = np.flatnonzero(lower > upper)
        if bad.size:
            raise InvalidInputError(f"robot {self.name!r}: q_min must be <= q_max; joints {bad.tolist()} have "
                                    f"q_min {lower[bad]} > q_max {upper[bad]} (set_position_limits sets both)")
        return _frozen(lower), _frozen(upper)

    def _check_v_max(self, value: object) -> np.ndarray:
        v_max = _limit_vector(value, self.model.nv, f"v_max for robot {self.name!r} (nv={self.model.nv})")
        if np.any(v_max <= 0):
            raise InvalidInputError(f"v_max for robot {self.name!r}: every limit must be > 0 (rad/s or m/s; "
                                    f"inf for none), received {v_max}")
        return _frozen(v_max)

    # -- construction ------------------------------------------------------------------------------------
    @classmethod
    def from_urdf(cls, path: str | Path, name: str | None = None, end_effectors: list[str] | None = None,
                  q_home: np.ndarray | None = None, package_dirs: list[str | Path] | None = None, *,
                  joints: list[str] | None = None, locked: dict[str, float] | None = None,
                  srdf: str | Path | None = None, mesh: str = "hull", mesh_parts: int = 4) -> Robot:
        """Load any URDF with its ``<collision>`` geometry (cylinders are read as capsules, meshes and boxes as
        convex hulls with a containing capsule, see ``mesh``).

        ``package_dirs``: folders holding ``package://`` packages (the URDF's folder and its parents are searched
        too); ``name``: default ``<robot name=...>``; ``end_effectors``: tool frames (default a frame named
        ``ee``/``*_ee``, else the last body); ``joints``: the joints to control, the others locked at ``locked``
        (joint name -> rad or m; default the neutral value clipped into the limits), e.g. a gripper's fingers;
        ``srdf``: its ``<disable_collisions>`` pairs are skipped by self-collision (adjacent links always are);
        ``mesh``: ``"hull"`` (exact for convex meshes, the hull of a non-convex one: never farther),
        ``"parts"`` (hulls of ``mesh_parts`` clusters of a non-convex mesh's triangles) or ``"capsules"``.
        ``q_home``: checked not to be singular for the first tool frame (InvalidInputError); by default the
        least singular of the clipped neutral configuration, the middle of the limits and their average (if all
        three are singular, of 16 seeded random configurations in the middle half of the limits).
        """
        path = Path(path).expanduser()
        if not path.is_file():
            raise URDFError(f"URDF file not found: {path}")
        if mesh not in MESH_MODES:
            raise InvalidInputError(f"mesh={mesh!r}: valid values are {', '.join(MESH_MODES)}")
        text = read_urdf(path, package_dirs)
        dirs = [str(f) for f in text.folders]
        try:
            model = pin.buildModelFromXML(text.xml)
        except (RuntimeError, ValueError) as exc:
            raise URDFError(f"cannot parse URDF {path}: {exc}") from None
        try:
            geometry = pin.buildGeomFromUrdfString(model, text.xml, pin.COLLISION, package_dirs=dirs)
        except (RuntimeError, ValueError, OSError) as exc:
            raise URDFError(f"cannot load the collision geometry of {path.name}: {_unreadable_mesh(text.meshes)}"
                            f" ({exc})") from None
        model, geometry, fixed = _lock_joints(model, geometry, joints, locked, path)
        if model.nv == 0:
            raise URDFError(f"URDF {path} has no movable joint")
        frames = [f.name for f in model.frames]
        for frame in end_effectors or []:
            if frame not in frames:
                raise URDFError(f"{path.name}: tool frame {frame!r} does not exist; frames: {', '.join(frames)}")
        ignored = _adjacent_links(model)
        if srdf is not None:
            ignored |= srdf_disabled_pairs(srdf)
        robot = cls(model, _capsules_from_cylinders(geometry), name or text.name, end_effectors, None,
                    mesh=mesh, mesh_parts=mesh_parts)
        robot.ignored_pairs = ignored
        robot.locked = fixed
        robot.urdf_xml, robot.package_dirs = text.xml, dirs
        robot.q_home = _least_singular_home(robot) if q_home is None else _checked_home(robot, q_home)
        return robot

    def _find_tool_frames(self) -> list[str]:
        tools = [n for n in self.frame_names if n == "ee" or n.endswith("_ee")]
        if tools:
            return tools
        bodies = [f.name for f in self.model.frames if f.type == pin.FrameType.BODY]
        return [bodies[-1]] if bodies else [self.frame_names[-1]]

    def _link_shapes(self) -> list[LinkShape]:
        """The collision shapes: spheres and capsules as they are; meshes as their convex parts; the boxes of
        one link (e.g. a finger's pads) merged into one hull (conservative: it contains them), each with the
        capsule that contains it."""
        shapes: list[LinkShape] = []
        boxes: dict[tuple[str, int], list[np.ndarray]] = {}  # a link's box corners
        placeholders: list[int] = []
        for index, obj in enumerate(self.collision_model.geometryObjects):
            geometry = obj.geometry
            placement = obj.placement
            link = self.model.frames[obj.parentFrame].name if obj.parentFrame < len(self.model.frames) \
                else self.model.names[obj.parentJoint]
            joint = int(obj.parentJoint)
            if isinstance(geometry, coal.Capsule | coal.Sphere):
                half = np.array([0.0, 0.0, geometry.halfLength if isinstance(geometry, coal.Capsule) else 0.0])
                shapes.append(LinkShape(link, index, joint, placement.act(-half), placement.act(half),
                                        float(geometry.radius), True))
                continue
            for part in self._convex_parts(obj):
                local = np.array([placement.act(p) for p in part.points])
                if isinstance(geometry, coal.Box):
                    group = boxes.setdefault((link, joint), [])
                    group.append(local)
                    if len(group) == 1:  # the link's first box: its place in the list, filled below
                        placeholders.append(len(shapes))
                        shapes.append(LinkShape(link, index, joint, local[0], local[0], 0.0, False))
                    continue
                shapes.append(self._hull_shape(link, index, joint, local, part.exact, obj.name))
        for k in placeholders:  # one hull over all the link's boxes
            shape = shapes[k]
            group = boxes[(shape.name, shape.joint)]
            shapes[k] = self._hull_shape(shape.name, shape.geometry_index, shape.joint, np.concatenate(group),
                                         len(group) == 1, shape.name)
        return shapes

    @property
    def a_max(self) -> np.ndarray:
        """Joint acceleration limits (rad/s², m/s² for prismatic joints), nv values. Bundled robots: stated in
        robots/generate.py. Other URDFs: ``v_max / DEFAULT_ACCELERATION_TIME`` (``DEFAULT_ACCELERATION`` where
        v_max is infinite) until set; the setter takes a scalar or nv finite values > 0."""
        a = self.__dict__.get("_a_max")
        if a is not None:
            return a
        cached = self.__dict__.get("_a_max_default")  # derived from v_max: recomputed when the limits change
        if cached is None or cached[0] != self._version:
            a = np.where(np.isfinite(self.v_max), self.v_max / DEFAULT_ACCELERATION_TIME, DEFAULT_ACCELERATION)
            a.flags.writeable = False
            cached = self._a_max_default = (self._version, a)
        return cached[1]

    @a_max.setter
    def a_max(self, value: float | np.ndarray) -> None:
        arr = np.asarray(value, dtype=float)
        a = as_vector(np.full(self.nv, float(arr)) if arr.ndim == 0 else arr, self.nv,
                      f"a_max for robot {self.name!r} (nv={self.nv}, rad/s^2)")
        if np.any(a <= 0):
            raise InvalidInputError(f"a_max for robot {self.name!r}: every limit must be > 0 rad/s^2, received {a}")
        a = a.copy()
        a.flags.writeable = False
        self._a_max = a
        self._limits_changed()

    def _hull_shape(self, link: str, index: int, joint: int, points: np.ndarray, exact: bool,
                    name: str) -> LinkShape:
        hull = convex_part(points, exact, name)
        return LinkShape(link, index, joint, hull.a, hull.b, hull.radius, False,
                         None if self.mesh == "capsules" else hull)

    def _convex_parts(self, obj: pin.GeometryObject) -> list[ConvexPart]:
        """Convex parts of a box or mesh in its own frame (see ``mesh``)."""
        geometry = obj.geometry
        if isinstance(geometry, coal.Box):
            h = np.asarray(geometry.halfSide, dtype=float)
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
            return [convex_part(corners, True, obj.name)]
        if isinstance(geometry, coal.BVHModelBase):
            vertices = np.array(geometry.vertices(), dtype=float).reshape(-1, 3)
            triangles = np.array([[t[0], t[1], t[2]] for t in (geometry.tri_indices(i)
                                                               for i in range(geometry.num_tris))], dtype=np.int64)
            convex = mesh_is_convex(vertices, triangles)
            if convex or self.mesh != "parts":
                return [convex_part(vertices, convex, obj.name)]
            return [convex_part(v, False, obj.name) for v in convex_parts(vertices, triangles, self.mesh_parts)]
        if isinstance(geometry, coal.ConvexBase):
            return [convex_part(np.array(geometry.points(), dtype=float), True, obj.name)]
        raise InvalidInputError(f"collision shape {obj.name!r}: {type(geometry).__name__} is not supported "
                                "(spheres, cylinders, capsules, boxes and meshes are)")

    # -- names and checks --------------------------------------------------------------------------------
    def frame_id(self, name: str) -> int:
        """pinocchio frame id of ``name``; an unknown name lists the robot's frames."""
        try:
            return self._frame_ids[name]
        except (KeyError, TypeError):
            raise UnknownNameError("frame", name, self.frame_names) from None

    def joint_index(self, name: str) -> int:
        """Index of joint ``name`` in q̇ (velocity vector)."""
        if name not in self.joint_names:
            raise UnknownNameError("joint", name, self.joint_names)
        return self.model.joints[self.model.getJointId(name)].idx_v

    def check_q(self, q: object, what: str = "q") -> np.ndarray:
        """``q`` as a finite vector of size ``nq`` (TaskqpError otherwise)."""
        return as_vector(q, self.nq, f"{what} for robot {self.name!r} (nq={self.nq})")

    def clip(self, q: np.ndarray) -> np.ndarray:
        """``q`` clipped into the joint limits."""
        return np.clip(q, self.q_min, self.q_max)

    def random_configuration(self, rng: np.random.Generator | None = None, margin: float = 0.0) -> np.ndarray:
        """A uniformly random configuration within the limits shrunk by ``margin`` (rad) on each side."""
        rng = rng or np.random.default_rng()
        lo = np.where(np.isfinite(self.q_min), self.q_min + margin, -np.pi)
        hi = np.where(np.isfinite(self.q_max), self.q_max - margin, np.pi)
        return rng.uniform(lo, hi)

    def integrate(self, q: np.ndarray, qdot: np.ndarray, dt: float) -> np.ndarray:
        """q ⊕ q̇ dt on the configuration manifold (pinocchio ``integrate``): ``q`` finite (nq,), ``qdot``
        finite (nv,) in rad/s or m/s, ``dt`` finite and >= 0 in s."""
        if not (type(q) is np.ndarray and q.dtype == np.float64 and q.shape == (self.nq,)
                and all_finite(q)):
            q = self.check_q(q)
        if not (type(qdot) is np.ndarray and qdot.dtype == np.float64 and qdot.shape == (self.nv,)
                and all_finite(qdot)):
            qdot = as_vector(qdot, self.nv, f"qdot for robot {self.name!r} (nv={self.nv})")
        if not (type(dt) is float and 0.0 <= dt < np.inf):
            dt = positive(dt, "integrate dt (s)", allow_zero=True)
        return pin.integrate(self.model, q, qdot * dt)

    def self_collision_pairs(self) -> list[tuple[int, int]]:
        """Pairs of robot shapes that may collide (indices into ``links``), on moving links. Robots loaded by
        ``from_urdf``: links not adjacent in the chain (nor on the same joint) and not in ``ignored_pairs`` (the
        SRDF's). Bundled robots: more than two joints apart, or on different branches (the arms of dual_lwr)."""
        def chain_gap(a: int, b: int) -> int:  # joints between a and b along the tree, large if unrelated
            for start, goal in ((a, b), (b, a)):
                steps, j = 0, start
                while j > 0 and j != goal:
                    j, steps = self.model.parents[j], steps + 1
                if j == goal:
                    return steps
            return 1_000_000

        links, ignored = self.links, self.ignored_pairs
        if ignored is None:  # the bundled robots: more than two joints apart
            return [(i, j) for i, a in enumerate(links) for j in range(i + 1, len(links))
                    if a.joint > 0 and links[j].joint > 0 and chain_gap(a.joint, links[j].joint) > 2]
        return [(i, j) for i, a in enumerate(links) for j in range(i + 1, len(links))
                if a.joint > 0 and links[j].joint > 0 and chain_gap(a.joint, links[j].joint) > 1
                and frozenset((a.name, links[j].name)) not in ignored]

    def __repr__(self) -> str:
        return (f"Robot({self.name!r}, nq={self.nq}, end_effectors={self.end_effectors}, "
                f"{len(self.links)} collision shapes)")


def _frozen(array: np.ndarray) -> np.ndarray:
    """A read-only copy: the robot keeps its own limits (the caller's array may change later) and hands them
    out without a copy; changes go through the setters, which bump ``version``."""
    frozen = np.array(array, dtype=float)
    frozen.flags.writeable = False
    return frozen


def _limit_vector(value: object, size: int, what: str) -> np.ndarray:
    """``value`` as a float vector of length ``size`` whose entries are numbers or ±inf, never NaN."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{what}: cannot be read as numbers ({exc})") from None
    if arr.ndim == 0 and size == 1:
        arr = arr.reshape(1)
    if arr.shape != (size,):
        raise ShapeError(what, (size,), arr.shape)
    if np.isnan(arr).any():
        raise InvalidInputError(f"{what}: contains NaN (use ±inf for an unbounded joint): {arr}")
    return arr


def _capsules_from_cylinders(geometry: pin.GeometryModel) -> pin.GeometryModel:
    """Replace every cylinder of a collision model by the capsule of the same radius and length."""
    for obj in geometry.geometryObjects:
        shape = obj.geometry
        if isinstance(shape, coal.Cylinder):
            obj.geometry = coal.Capsule(shape.radius, 2.0 * shape.halfLength)
        elif isinstance(shape, coal.Sphere | coal.Capsule) and shape.radius <= 0:
            raise InvalidInputError(f"collision shape {obj.name!r} has a non-positive radius")
    return geometry


def _unreadable_mesh(meshes: list[Path]) -> str:
    """The first collision mesh coal cannot read, named (or a general message)."""
    loader = coal.MeshLoader()
    for mesh in meshes:
        try:
            loader.load(str(mesh), np.ones(3))
        except (RuntimeError, ValueError, OSError) as exc:
            return f"mesh {str(mesh)!r} cannot be read: {exc}"
    return "a collision shape cannot be built"


def _lock_joints(model: pin.Model, geometry: pin.GeometryModel, joints: list[str] | None,
                 locked: dict[str, float] | None, path: Path
                 ) -> tuple[pin.Model, pin.GeometryModel, dict[str, float]]:
    """The reduced model in which only ``joints`` move; the others fixed at ``locked`` (or the clipped neutral)."""
    names = [model.names[j] for j in range(1, model.njoints)]
    locked = dict(locked or {})
    for joint in [*(joints or []), *locked]:
        if joint not in names:
            raise URDFError(f"{path.name}: joint {joint!r} does not exist; joints: {', '.join(names)}")
    if joints is None and not locked:
        return model, geometry, {}
    moving = set(joints) if joints is not None else set(names) - set(locked)
    reference = np.clip(pin.neutral(model), model.lowerPositionLimit, model.upperPositionLimit)
    fixed: dict[str, float] = {}
    for j in range(1, model.njoints):
        name = model.names[j]
        if name in moving:
            continue
        jm = model.joints[j]
        if jm.nq != 1:
            raise URDFError(f"{path.name}: joint {name!r} has {jm.nq} coordinates: only 1-DOF joints can be locked")
        value = float(locked.get(name, reference[jm.idx_q]))
        lo, hi = model.lowerPositionLimit[jm.idx_q], model.upperPositionLimit[jm.idx_q]
        if not lo - 1e-12 <= value <= hi + 1e-12:
            raise URDFError(f"{path.name}: locked value {value} of joint {name!r} is outside its limits [{lo}, {hi}]")
        reference[jm.idx_q] = fixed[name] = value
    ids = [model.getJointId(n) for n in fixed]
    reduced, reduced_geometry = pin.buildReducedModel(model, geometry, ids, reference)
    return reduced, reduced_geometry, fixed


def _adjacent_links(model: pin.Model) -> set[frozenset[str]]:
    """Body-frame name pairs on the same joint or on a joint and its parent (never checked for self-collision)."""
    bodies: dict[int, list[str]] = {}
    for frame in model.frames:
        if frame.type == pin.FrameType.BODY:
            bodies.setdefault(int(frame.parentJoint), []).append(frame.name)
    pairs = set()
    for joint, names in bodies.items():
        near = names + bodies.get(int(model.parents[joint]), []) if joint > 0 else names
        pairs |= {frozenset((a, b)) for a in names for b in near if a != b}
    return pairs


def _singularity(robot: Robot, q: np.ndarray) -> float:
    """Smallest of the min(6, nv) singular values of the first tool frame's Jacobian at q (m/rad and 1)."""
    data = robot.model.createData()
    frame = robot.frame_id(robot.end_effectors[0])
    J = pin.computeFrameJacobian(robot.model, data, q, frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    return float(np.linalg.svd(np.reshape(J, (6, robot.nv)), compute_uv=False)[min(6, robot.nv) - 1])


#: Smallest singular value of the tool Jacobian below which a home configuration counts as singular.
SINGULAR_HOME = 1e-3


def _home_candidates(robot: Robot) -> list[np.ndarray]:
    neutral = robot.clip(pin.neutral(robot.model))
    middle = np.where(np.isfinite(robot.q_min) & np.isfinite(robot.q_max), 0.5 * (robot.q_min + robot.q_max),
                      neutral)
    return [neutral, middle, 0.5 * (neutral + middle)]


def _least_singular_home(robot: Robot) -> np.ndarray:
    """The default q_home: the least singular candidate (``_home_candidates``) for the first tool frame; when all
    are singular, the least singular of 16 seeded random configurations in the middle half of the limits
    (limits wider than ±π taken as ±π)."""
    best = max(_home_candidates(robot), key=lambda q: _singularity(robot, q))
    if _singularity(robot, best) >= SINGULAR_HOME:
        return best
    lo, hi = np.maximum(robot.q_min, -np.pi), np.minimum(robot.q_max, np.pi)
    centre, half = 0.5 * (lo + hi), 0.25 * (hi - lo)
    rng = np.random.default_rng(0)
    samples = [robot.clip(centre + half * rng.uniform(-1.0, 1.0, robot.nq)) for _ in range(16)]
    return max(samples, key=lambda q: _singularity(robot, q))


def _checked_home(robot: Robot, q_home: object) -> np.ndarray:
    q = robot.check_q(q_home, "q_home")
    sigma = _singularity(robot, q)
    if sigma < SINGULAR_HOME:
        raise InvalidInputError(f"q_home is singular for tool frame {robot.end_effectors[0]!r}: smallest singular "
                                f"value of its Jacobian {sigma:.2e} < {SINGULAR_HOME}; bend a joint (e.g. the elbow), "
                                "or pass q_home=None for taskqp's choice")
    return q
