"""Robot: a pinocchio model with its collision geometry (``shapes.py``), limits, tool frames and names."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from .._checks import as_vector, positive
from .._checks import frozen as _frozen  # a read-only copy: changes go through the setters, which bump version
from ..exceptions import InvalidInputError, UnknownNameError, URDFError
from ..geometry.pair_kernels import all_finite
from ..urdf import read_urdf, srdf_disabled_pairs
from .home import checked_home, least_singular_home
from .loading import adjacent_links, lock_joints, unreadable_mesh
from .shapes import MESH_MODES, LinkShape, capsules_from_cylinders, link_shapes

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
        self.links: list[LinkShape] = link_shapes(model, collision_model, mesh, mesh_parts)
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
        lower = as_vector(q_min, self.model.nq, f"q_min for robot {self.name!r} (nq={self.model.nq})", allow_inf=True)
        upper = as_vector(q_max, self.model.nq, f"q_max for robot {self.name!r} (nq={self.model.nq})", allow_inf=True)
        bad = np.flatnonzero(lower > upper)
        if bad.size:
            raise InvalidInputError(f"robot {self.name!r}: q_min must be <= q_max; joints {bad.tolist()} have "
                                    f"q_min {lower[bad]} > q_max {upper[bad]} (set_position_limits sets both)")
        return _frozen(lower), _frozen(upper)

    def _check_v_max(self, value: object) -> np.ndarray:
        v_max = as_vector(value, self.model.nv, f"v_max for robot {self.name!r} (nv={self.model.nv})",
                          allow_inf=True)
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
            raise URDFError(f"cannot load the collision geometry of {path.name}: {unreadable_mesh(text.meshes)}"
                            f" ({exc})") from None
        model, geometry, fixed = lock_joints(model, geometry, joints, locked, path)
        if model.nv == 0:
            raise URDFError(f"URDF {path} has no movable joint")
        frames = [f.name for f in model.frames]
        for frame in end_effectors or []:
            if frame not in frames:
                raise URDFError(f"{path.name}: tool frame {frame!r} does not exist; frames: {', '.join(frames)}")
        ignored = adjacent_links(model)
        if srdf is not None:
            ignored |= srdf_disabled_pairs(srdf)
        robot = cls(model, capsules_from_cylinders(geometry), name or text.name, end_effectors, None,
                    mesh=mesh, mesh_parts=mesh_parts)
        robot.ignored_pairs = ignored
        robot.locked = fixed
        robot.urdf_xml, robot.package_dirs = text.xml, dirs
        robot.q_home = least_singular_home(robot) if q_home is None else checked_home(robot, q_home)
        return robot

    def _find_tool_frames(self) -> list[str]:
        tools = [n for n in self.frame_names if n == "ee" or n.endswith("_ee")]
        if tools:
            return tools
        bodies = [f.name for f in self.model.frames if f.type == pin.FrameType.BODY]
        return [bodies[-1]] if bodies else [self.frame_names[-1]]

    @property
    def a_max(self) -> np.ndarray:
        """Joint acceleration limits (rad/s², m/s² for prismatic joints), nv values. Bundled robots: stated in
        taskqp/robots/generate.py. Other URDFs: ``v_max / DEFAULT_ACCELERATION_TIME`` (``DEFAULT_ACCELERATION`` where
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
