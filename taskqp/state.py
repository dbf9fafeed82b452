"""State: kinematics and robot–obstacle distances computed once per ``update(q)``, read-only to tasks.

One update is one pass of pinocchio forward kinematics with joint Jacobians and frame placements, and one
compiled pass over every pair of a robot capsule/sphere with an obstacle (sphere, point cloud, capsule, box)
or with another robot capsule (self-collision). Mesh and box links enter as the capsule that contains them;
when a caller reads the pairs within some distance (critical points, collision rows, the minimum), a second
compiled pass replaces the rows of those links within that distance by the exact distance of their convex hulls
(GJK, ``geometry.hull_table``), once per update; rows no caller reads keep the capsule's (smaller) distance.
Critical points (eq. 9–14) are built from these arrays only for the pairs within the requested influence.
"""

from __future__ import annotations

import copy
import ctypes
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pinocchio as pin

from ._checks import LazyList, as_vector
from .exceptions import InvalidInputError
from .geometry import convex_kernels, hull_table
from .geometry import pair_kernels as kernels
from .geometry import solid_kernels as solid_kernels
from .robot import Robot
from .scene import Box, Capsule, PointCloud, Scene, Sphere

_WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class CriticalPoint:
    """The closest pair of points between one robot link and one obstacle (eq. (9)–eq. (14)): row ``k`` of a
    CriticalSet, read through (so a list of critical points costs no copies).

    ``distance`` is signed (m, negative inside), ``normal`` the unit vector from the obstacle to the robot
    point, ``jacobian`` (3 x nv) the Jacobian J_o of the robot point fixed to its link, ``jacobian_1d``
    (1 x nv) its projection n^T J_o (eq. 14), ``obstacle_velocity`` the obstacle point's velocity (m/s).
    """

    __slots__ = ("_k", "_set")

    def __init__(self, critical_set: CriticalSet, k: int) -> None:
        self._set, self._k = critical_set, k

    @property
    def link(self) -> str:
        return self._set.links[self._k]

    @property
    def obstacle(self) -> str:
        return self._set.obstacles[self._k]

    @property
    def distance(self) -> float:
        return float(self._set.distance[self._k])

    @property
    def point_robot(self) -> np.ndarray:
        return self._set.point_robot[self._k]

    @property
    def point_obstacle(self) -> np.ndarray:
        return self._set.point_obstacle[self._k]

    @property
    def normal(self) -> np.ndarray:
        return self._set.normal[self._k]

    @property
    def jacobian(self) -> np.ndarray:
        return self._set.jacobian[self._k]

    @property
    def jacobian_1d(self) -> np.ndarray:
        return self._set.jacobian_1d[self._k:self._k + 1]

    @property
    def obstacle_velocity(self) -> np.ndarray:
        return self._set.obstacle_velocity[self._k]

    def __repr__(self) -> str:
        return f"CriticalPoint({self.link} – {self.obstacle}: {self.distance:.4f} m)"


class CriticalSet:
    """All critical points within an influence distance as stacked arrays (K rows): the solvers' input.

    ``jacobian`` (K x 3 x nv) holds the Jacobians J_o of the robot points fixed to their links (eq. (9)) and
    ``jacobian_1d`` (K x nv) their projections n^T J_o (eq. (14)). For a self-collision pair ``jacobian_1d`` is the
    rate of the distance, n^T (J_robot − J_other). ``points()`` gives the rows as CriticalPoint views.
    """

    def __init__(self, links: Sequence[str], obstacles: Sequence[str], distance: np.ndarray, point_robot: np.ndarray,
                 point_obstacle: np.ndarray, normal: np.ndarray, obstacle_velocity: np.ndarray,
                 jacobian: np.ndarray, jacobian_1d: np.ndarray) -> None:
        self.links = links
        self.obstacles = obstacles
        self.distance = distance                    # (K,) m, signed
        self.point_robot = point_robot              # (K, 3) m
        self.point_obstacle = point_obstacle        # (K, 3) m
        self.normal = normal                        # (K, 3) unit, obstacle -> robot
        self.obstacle_velocity = obstacle_velocity  # (K, 3) m/s
        self.jacobian = jacobian                    # (K, 3, nv)
        self.jacobian_1d = jacobian_1d              # (K, nv)

    def __len__(self) -> int:
        return len(self.distance)

    def points(self) -> list[CriticalPoint]:
        """The rows as CriticalPoint objects (views of this set)."""
        return [CriticalPoint(self, k) for k in range(len(self.distance))]


class State:
    """Kinematic state of ``robot`` at ``q`` among the obstacles of ``scene``.

    ``self_collision=True`` adds the robot's non-adjacent shape pairs (e.g. between the two arms of
    dual_lwr) to the critical points, with the other link's name in ``obstacle``. ``data`` (pinocchio) belongs
    to the State, which reads its placements through views: read it, do not replace it.
    """

    def __init__(self, robot: Robot, q: np.ndarray | None = None, scene: Scene | None = None,
                 self_collision: bool = False) -> None:
        if not isinstance(robot, Robot):
            raise InvalidInputError(f"State: expected a taskqp Robot, received {type(robot).__name__}")
        self._robot = robot
        self._scene = _check_scene(scene if scene is not None else Scene())
        self._self_collision = _check_flag(self_collision, "State.self_collision")
        self.model = robot.model
        self.data = robot.model.createData()
        shapes = robot.links
        self._capsule_names = [s.name for s in shapes]
        self._capsule_joint = np.array([s.joint for s in shapes], dtype=np.int64)
        self._capsules = np.zeros((len(shapes), kernels.CAPSULE_COLUMNS))
        for row, s in zip(self._capsules, shapes, strict=True):
            length2 = float(np.sum((s.b_local - s.a_local) ** 2))
            row[:] = [*s.a_local, *s.b_local, s.radius, 1.0 / length2 if length2 > 1e-18 else 0.0]
        self._hulls = _hull_arrays(shapes)
        # support[j, v] = 1 where velocity v moves the body of joint j (row 0, the world, stays 0)
        self._support = np.zeros((self.model.njoints, robot.nv))
        for j in range(1, self.model.njoints):
            for k in self.model.supports[j]:
                if k > 0:
                    jm = self.model.joints[k]
                    self._support[j, jm.idx_v:jm.idx_v + jm.nv] = 1.0
        # zero-copy views of data.oMi and data.oMf (they stay valid: self.data lives as long as the State)
        self._placements = _placement_rows(self.data.oMi, self.model.njoints)
        self._frames = _placement_rows(self.data.oMf, self.model.nframes)
        self._q_shape = (robot.nq,)
        self._structure_version = -1
        self._motion_version = -1
        self._cache: dict[float, CriticalSet] = {}
        self.q = robot.q_home.copy() if q is None else robot.check_q(q)
        self.update(self.q)

    # -- what the state is built on -----------------------------------------------------------------------
    @property
    def robot(self) -> Robot:
        """The robot (fixed for the life of the State: build a new State for another robot)."""
        return self._robot

    @property
    def scene(self) -> Scene:
        """The obstacles. Assigning another Scene rebuilds the collision pairs and distances at the current q."""
        return self._scene

    @scene.setter
    def scene(self, value: Scene) -> None:
        self._scene = _check_scene(value)
        self._refresh_obstacles()

    @property
    def self_collision(self) -> bool:
        """Whether the robot's non-adjacent shape pairs are among the critical points; assigning rebuilds them."""
        return self._self_collision

    @self_collision.setter
    def self_collision(self, value: bool) -> None:
        self._self_collision = _check_flag(value, "State.self_collision")
        self._refresh_obstacles()

    def _refresh_obstacles(self) -> None:
        """Rebuild the pair layout and the distances at the current q, without new kinematics (the recorded
        versions are those of the new scene: another scene's counters say nothing about this one)."""
        self._rebuild_obstacles()
        self._read_obstacle_motion()
        self._fill_table(self._placements if self._placements is not None else _copy_placement_rows(self.data.oMi))
        self._cache.clear()

    def __copy__(self) -> State:
        """A new State at the same q on the same robot and scene, with its own pinocchio data: updating the
        copy never moves this State's frames."""
        return State(self._robot, self.q.copy(), self._scene, self._self_collision)

    def __deepcopy__(self, memo: dict) -> State:
        """A new State at the same q among a copy of the scene (its own pinocchio data and placement views)."""
        return State(self._robot, self.q.copy(), copy.deepcopy(self._scene, memo), self._self_collision)

    # -- the one update per step ---------------------------------------------------------------------------
    def update(self, q: np.ndarray) -> State:
        """Recompute kinematics, Jacobians, frame placements and distances at ``q`` (rad)."""
        if not (type(q) is np.ndarray and q.dtype == np.float64 and q.shape == self._q_shape
                and kernels.all_finite(q)):
            q = self.robot.check_q(q)
        self.q = q
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        scene = self._scene
        if scene.structure_version != self._structure_version:
            self._rebuild_obstacles()
        if scene.motion_version != self._motion_version:
            self._read_obstacle_motion()
        placements = self._placements
        if placements is None:  # pinocchio's SE3 layout could not be viewed: copy the placements
            placements = _copy_placement_rows(data.oMi)
        self._fill_table(placements)
        self._cache.clear()
        return self

    # -- accessors ---------------------------------------------------------------------------------------------
    def frame_pose(self, frame: str) -> pin.SE3:
        """World pose of ``frame`` (pinocchio.SE3, m)."""
        return pin.SE3(self.data.oMf[self.robot.frame_id(frame)])

    def frame_position(self, frame: str) -> np.ndarray:
        """World position of ``frame``, m."""
        return self.data.oMf[self.robot.frame_id(frame)].translation.copy()

    def frame_jacobian(self, frame: str) -> np.ndarray:
        """6 x nv Jacobian of ``frame``, world-aligned axes at the frame origin (linear rows first)."""
        J = pin.getFrameJacobian(self.model, self.data, self.robot.frame_id(frame), _WORLD_ALIGNED)
        return J if J.ndim == 2 else J.reshape(6, self.robot.nv)

    def frame_placements(self) -> np.ndarray:
        """World placements of every frame (nframes x 12, read-only): per row the rotation column-major (9),
        then the translation (m). Indexed by pinocchio frame id (``robot.frame_id(name)``)."""
        return self._frames if self._frames is not None else _copy_placement_rows(self.data.oMf)

    def point_jacobian(self, link: str, point: np.ndarray) -> np.ndarray:
        """3 x nv Jacobian of the world ``point`` (m) rigidly attached to ``link`` (a frame name)."""
        joint = self.model.frames[self.robot.frame_id(link)].parentJoint
        p = as_vector(point, 3, "point_jacobian point")
        J = self._joint_jacobians()
        return (J[:3] + np.cross(J[3:].T, p).T) * self._support[joint]

    def critical_set(self, influence: float) -> CriticalSet:
        """Every (link, obstacle) pair closer than ``influence`` (m) as stacked arrays (eq. 9–14)."""
        cached = self._cache.get(influence)
        if cached is not None:
            return cached
        if len(self._hulls[1]):  # mesh links: their rows refined and the critical rows written in one call
            block = hull_table.refined_critical_rows(self._refine_placements, self._joint_jacobians(), self._support,
                                                     self._table_joints, *self._hull_arguments(), float(influence))
        else:
            block = kernels.critical_rows(self._table, self._table_joints, self._support, self._joint_jacobians(),
                                          float(influence))
        k, nv = kernels, self.robot.nv
        rows = block[:, k.ROW_INDEX]
        links, obstacles = self._pair_links, self._pair_obstacles
        result = CriticalSet(LazyList(lambda: [links[int(r)] for r in rows]),
                             LazyList(lambda: [obstacles[int(r)] for r in rows]),
                             block[:, k.DISTANCE], block[:, k.POINT_ROBOT], block[:, k.POINT_OBSTACLE],
                             block[:, k.NORMAL], block[:, k.VELOCITY],
                             block[:, k.JACOBIAN_START:k.JACOBIAN_START + 3 * nv].reshape(-1, 3, nv),
                             block[:, k.JACOBIAN_START + 3 * nv:])
        self._cache[influence] = result
        return result

    def _damper_rows(self, d_s: float, d_i: float, xi: float, size: int, qdot_previous: np.ndarray | None = None,
                     a_max: np.ndarray | None = None, reaction_time: float = 0.0
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str], list[str], np.ndarray, np.ndarray]:
        """The velocity dampers of the pairs within ``d_i`` (m) straight from the pair table (eq. 14 rows):
        (G (size x nv), lower (size,), the K active rows' pair indices, the pair link and obstacle names they
        index, the K rows' distances (m) and speed margins (m)); rows K..size−1 relaxed. ``size`` must be at
        least ``pair_count()``. ``reaction_time`` > 0 (s) grows d_s and d_i per pair with its approach speed and
        the braking distance from ``qdot_previous`` (rad/s) and ``a_max`` (rad/s²). See ``CollisionConstraint``.
        Mesh rows are exact up to each active row's grown influence d_i + m: active rows still holding their
        capsule's distance are refined and the rows written again."""
        self._refine(float(d_i))
        nv = self.robot.nv
        G = np.empty((size, nv))
        lower = np.empty(size)
        rows = np.empty(self._table.shape[0], dtype=np.int64)
        margins = np.empty(self._table.shape[0])
        previous = np.zeros(nv) if qdot_previous is None else qdot_previous
        accel = np.full(nv, 1e30) if a_max is None else a_max  # no limit: no braking distance
        J = self._joint_jacobians()
        arguments = (self._table, self._table_joints, self._support, J, float(d_s), float(d_i), float(xi), G, lower,
                     rows, previous, accel, float(reaction_time), margins)
        k = kernels.damper_rows(*arguments)
        if reaction_time > 0.0 and k and len(self._hulls[1]):
            pending = self._done[rows[:k]] == 0
            if pending.any():  # refined rows only grow and their margins are recomputed: one more pass suffices
                self._refine(float(d_i + np.max(margins[:k][pending])))
                k = kernels.damper_rows(*arguments)
        rows = rows[:k]
        return (G, lower, rows, self._pair_links, self._pair_obstacles, self._table[rows, kernels.DISTANCE],
                margins[:k])

    def _lookahead_rows(self, horizon: float, d_s: float, d_i: float
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Damper rows at the moving obstacles' positions ``horizon`` (s) ahead, each moved on at its velocity, the
        arm where it is: ``n_τ^T J_o q̇ ≥ (d_s − d_τ)/τ`` for the pairs whose predicted distance d_τ is below
        ``d_i`` (m) whose obstacle still approaches the point there (n_τ^T v > 0), i.e. the pair keeps d_s (m) at
        t + τ if the arm holds q̇ (first order in the arm's motion).
        Returns (G, lower) with one row per robot–obstacle pair, the K active ones first and the rest relaxed,
        then the K rows' pair indices and predicted distances (m). Static obstacles and self-collision pairs
        get no rows (the present dampers cover them); mesh links are read as their containing capsule (a lower
        bound of the distance)."""
        n_points, n_solids = self._point_table.shape[0], self._solid_table.shape[0]
        n = n_points + n_solids
        table = self._ahead_table
        if table is None or table.shape[0] != n:
            table = self._ahead_table = np.empty((n, kernels.TABLE_COLUMNS))
        placements = self._placements if self._placements is not None else _copy_placement_rows(self.data.oMi)
        if n_points:
            points = self._points.copy()
            points[:, :3] += horizon * points[:, 4:]
            points[:, 4:] = 0.0
            kernels.pair_table(placements, self._capsules, self._capsule_joint, points, self._groups, table[:n_points])
        if n_solids:
            solids = self._solids.copy()
            solids[:, 1:4] += horizon * solids[:, 16:19]
            solids[:, 16:19] = 0.0
            solid_kernels.solid_table(placements, self._capsules, self._capsule_joint, solids, table[n_points:])
        # no row where the obstacle would not be approaching the robot point at t + τ: static (its velocity in the
        # present table is zero), or receding, having passed the point by or through it (the predicted normal then
        # points back at the obstacle as it comes)
        velocity = self._base_table[:n, kernels.VELOCITY]
        approaching = np.einsum("ij,ij->i", table[:, kernels.NORMAL], velocity) > 0.0
        table[~approaching, kernels.DISTANCE] = math.inf
        nv = self.robot.nv
        G, lower, rows = np.empty((n, nv)), np.empty(n), np.empty(n, dtype=np.int64)
        k = kernels.damper_rows(table, self._base_joints[:n], self._support, self._joint_jacobians(), float(d_s),
                                float(d_i), (d_i - d_s) / horizon, G, lower, rows, np.zeros(nv), np.full(nv, 1e30),
                                0.0, np.empty(n))
        return G, lower, rows[:k], table[rows[:k], kernels.DISTANCE]

    def critical_points(self, influence: float = np.inf) -> Sequence[CriticalPoint]:
        """One critical point per (robot link, obstacle) pair closer than ``influence`` (m), eq. (9): a
        list-like sequence of CriticalPoint views, made on first access."""
        critical = self.critical_set(influence)
        return LazyList(critical.points, len(critical))

    def pair_count(self) -> int:
        """Number of candidate (link, obstacle) pairs at this update (each with a distance: exact, or for a mesh
        link not read within any range yet, its containing capsule's)."""
        return int(self._table.shape[0])

    def min_distance(self) -> tuple[float, str, str]:
        """(distance in m, link, obstacle) of the closest pair; (inf, "", "") without obstacles."""
        if self._table.shape[0] == 0:
            return np.inf, "", ""
        k = int(np.argmin(self._table[:, kernels.DISTANCE]))
        # a capsule row: make the rows up to it exact, then look again (an empty point cloud's row stays at inf)
        while not self._done[k] and np.isfinite(self._table[k, kernels.DISTANCE]):
            self._refine(float(np.nextafter(self._table[k, kernels.DISTANCE], np.inf)), np.inf)
            k = int(np.argmin(self._table[:, kernels.DISTANCE]))
        return float(self._table[k, kernels.DISTANCE]), self._pair_links[k], self._pair_obstacles[k]

    # -- internals ---------------------------------------------------------------------------------------------
    def _joint_jacobians(self) -> np.ndarray:
        """``data.J`` (6 x nv, world frame, linear rows first); pinocchio hands a one-joint robot's back 1-D."""
        J = self.data.J
        return J if J.ndim == 2 else J.reshape(6, self.robot.nv)

    def _rebuild_obstacles(self) -> None:
        """The pair table's layout: robot capsules × point-like obstacles (spheres, clouds), × solid obstacles
        (capsules, boxes), the robot's capsule pairs (self-collision), then pairs with non-primitive robot
        shapes. Names and joints per row are fixed here; the kernels fill the numbers per update."""
        self._structure_version = self.scene.structure_version
        self._motion_version = -1
        obstacles = list(self.scene)
        for o in obstacles:
            if not isinstance(o, Sphere | PointCloud | Capsule | Box):
                raise InvalidInputError(f"obstacle {o.name!r}: unsupported type {type(o).__name__}")
        self._point_obstacles = [o for o in obstacles if isinstance(o, Sphere | PointCloud)]
        self._solid_obstacles = [o for o in obstacles if isinstance(o, Capsule | Box)]
        counts = [len(o.points) if isinstance(o, PointCloud) else 1 for o in self._point_obstacles]
        self._points = np.zeros((sum(counts), 7))  # per point: position (m), radius (m), velocity (m/s)
        self._groups = np.column_stack([np.cumsum([0, *counts])[:-1], counts]).astype(np.int64).reshape(-1, 2)
        self._solids = np.zeros((len(self._solid_obstacles), solid_kernels.SOLID_COLUMNS))
        self_pairs = self.robot.self_collision_pairs() if self.self_collision else []
        self._self_capsules = np.array(self_pairs, dtype=np.int64).reshape(-1, 2)
        n_caps = len(self._capsule_names)
        names_p = [o.name for o in self._point_obstacles]
        names_s = [o.name for o in self._solid_obstacles]
        sizes = (n_caps * len(names_p), n_caps * len(names_s), len(self._self_capsules))
        self._base_table = np.zeros((sum(sizes), kernels.TABLE_COLUMNS))
        self._point_table = self._base_table[:sizes[0]]
        self._solid_table = self._base_table[sizes[0]:sizes[0] + sizes[1]]
        self._self_table = self._base_table[sizes[0] + sizes[1]:]
        joints = np.zeros((sum(sizes), 2), dtype=np.int64)
        joints[:sizes[0], 0] = np.repeat(self._capsule_joint, len(names_p))
        joints[sizes[0]:sizes[0] + sizes[1], 0] = np.repeat(self._capsule_joint, len(names_s))
        joints[sizes[0] + sizes[1]:] = self._capsule_joint[self._self_capsules]
        self._base_joints = joints
        cap = self._capsule_names
        self._base_links = ([c for c in cap for _ in names_p] + [c for c in cap for _ in names_s]
                            + [cap[i] for i, _ in self._self_capsules])
        self._base_obstacles = names_p * n_caps + names_s * n_caps + [cap[j] for _, j in self._self_capsules]
        self._has_points, self._has_solids = bool(sizes[0]), bool(sizes[1])
        self._warm = convex_kernels.gjk_memory(sum(sizes))  # each row's last GJK simplex, kept between updates
        # rows that are exact without GJK (no hull on either side): done from the start of every update
        hull_of = self._hulls[0]
        exact = np.concatenate([np.repeat(hull_of < 0, len(names_p)), np.repeat(hull_of < 0, len(names_s)),
                                (hull_of[self._self_capsules[:, 0]] < 0) & (hull_of[self._self_capsules[:, 1]] < 0)])
        self._exact_rows = exact.astype(np.uint8)
        self._done = self._exact_rows.copy()
        self._table, self._table_joints = self._base_table, self._base_joints
        self._pair_links, self._pair_obstacles = self._base_links, self._base_obstacles

    def _read_obstacle_motion(self) -> None:
        """Positions, radii and velocities of the point-like obstacles and their groups (clouds); the world
        geometry of the solid obstacles, written in place (a cloud that changes its number of points changes the
        scene's structure: ``_rebuild_obstacles`` lays the arrays out again)."""
        self._motion_version = self.scene.motion_version
        points = self._points
        for o, (start, size) in zip(self._point_obstacles, self._groups.tolist(), strict=True):
            rows = points[start:start + size]
            if isinstance(o, PointCloud):
                rows[:, :3], rows[:, 4:] = o.points, o.point_velocities
            else:
                rows[:, :3], rows[:, 4:] = o.position, o.velocity
            rows[:, 3] = o.radius
        for row, solid in zip(self._solids, self._solid_obstacles, strict=True):
            shape: tuple[float, float, float] | np.ndarray
            if isinstance(solid, Capsule):
                row[0], shape = solid_kernels.CAPSULE, (0.5 * solid.length, solid.radius, 0.0)
            else:
                row[0], shape = solid_kernels.BOX, 0.5 * solid.size
            row[1:4], row[4:13], row[13:16], row[16:19] = (solid.position, solid.rotation.ravel(order="F"), shape,
                                                           solid.velocity)

    #: The pair table of ``_lookahead_rows`` (robot–obstacle rows), allocated at its first call.
    _ahead_table: np.ndarray | None = None

    #: (links, graph) of ``hull_table.pack`` for this robot, made at the first update (the robot never changes).
    _hull_pack: tuple[np.ndarray, np.ndarray] | None = None

    def _fill_table(self, placements: np.ndarray) -> None:
        """The capsule kernels' rows of the pair table at this update (hull rows are refined on demand)."""
        if self._has_points:
            kernels.pair_table(placements, self._capsules, self._capsule_joint, self._points, self._groups,
                               self._point_table)
        if self._has_solids:
            solid_kernels.solid_table(placements, self._capsules, self._capsule_joint, self._solids,
                                      self._solid_table)
        if len(self._self_capsules):
            solid_kernels.self_table(placements, self._capsules, self._capsule_joint, self._self_capsules,
                                     self._self_table)
        if len(self._hulls[1]):
            np.copyto(self._done, self._exact_rows)
            self._refine_placements = placements
            if self._hull_pack is None:
                hull_of, ranges, _, nb_start, nb = self._hulls
                self._hull_pack = hull_table.pack(self._capsule_joint, hull_of, ranges, nb_start, nb)

    def _hull_arguments(self) -> tuple[np.ndarray, ...]:
        """The arrays of ``hull_table.refine_rows`` after the placements, read at this call (the scene's arrays
        are laid out anew when its structure changes)."""
        links, graph = self._hull_pack  # type: ignore[misc]  # set by _fill_table whenever there are hulls
        return (self._capsules, links, self._hulls[2], graph, self._points, self._groups, self._solids,
                self._self_capsules, self._table, self._warm, self._done)

    def _refine(self, upto: float, stop_above: float | None = None) -> None:
        """Exact hull distances for the rows with a distance below ``upto`` (m) not yet refined; rows found
        beyond ``stop_above`` (default ``upto``) get that lower bound only. One compiled call for the whole
        table."""
        if len(self._hulls[1]):
            hull_table.refine_rows(self._refine_placements, *self._hull_arguments(), upto,
                                   upto if stop_above is None else stop_above)


def _hull_arrays(shapes: Sequence) -> tuple[np.ndarray, ...]:
    """The robot's convex hulls as the hull kernels read them: per shape its hull index (−1: none), per hull
    (first vertex, count), the vertices (joint frames, m) and the vertex graph (CSR, global indices)."""
    hull_of = np.full(len(shapes), -1, dtype=np.int64)
    ranges: list[tuple[int, int]] = []
    points: list[np.ndarray] = []
    starts: list[np.ndarray] = [np.zeros(1, dtype=np.int64)]
    neighbours: list[np.ndarray] = []
    first = 0
    for k, shape in enumerate(shapes):
        part = shape.hull
        if part is None:
            continue
        hull_of[k] = len(ranges)
        ranges.append((first, len(part.points)))
        points.append(part.points)
        starts.append(part.neighbours_start[1:] + starts[-1][-1])
        neighbours.append(part.neighbours + first)
        first += len(part.points)
    return (hull_of, np.array(ranges, dtype=np.int64).reshape(-1, 2),
            np.ascontiguousarray(np.concatenate(points) if points else np.zeros((0, 3))),
            np.concatenate(starts), np.concatenate(neighbours) if neighbours else np.zeros(0, dtype=np.int64))


def _placement_rows(placements: Any, count: int) -> np.ndarray | None:
    """A zero-copy (count, 12) view of pinocchio's placement vector ``data.oMi`` or ``data.oMf``: each row the
    rotation (column-major) then the translation, as pinocchio stores an SE3. None when the memory is not laid
    out that way (checked placement by placement)."""
    address = placements[0].rotation.__array_interface__["data"][0]
    for j in range(count):
        rotation, translation = placements[j].rotation, placements[j].translation
        if (rotation.__array_interface__["data"][0] != address + 96 * j or rotation.strides != (8, 24)
                or translation.__array_interface__["data"][0] != address + 96 * j + 72):
            return None
    view = np.ctypeslib.as_array((ctypes.c_double * (12 * count)).from_address(address)).reshape(count, 12)
    view.flags.writeable = False
    return view


def _check_scene(scene: object) -> Scene:
    if not isinstance(scene, Scene):
        raise InvalidInputError(f"State.scene: expected a taskqp Scene, received {type(scene).__name__}")
    return scene


def _check_flag(value: object, what: str) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise InvalidInputError(f"{what}: expected True or False, received {value!r}")
    return bool(value)


def _copy_placement_rows(placements: Any) -> np.ndarray:
    return np.array([np.concatenate([m.rotation.ravel(order="F"), m.translation]) for m in placements])
