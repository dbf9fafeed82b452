"""State: kinematics and robot–obstacle distances computed once per ``update(q)``, read-only to tasks.

One update is one pass of pinocchio forward kinematics with joint Jacobians and frame placements, and one
batched distance computation between the robot's capsules/spheres and the scene's point-like obstacles
(spheres and point clouds). Capsule and box obstacles, meshes and self-collision pairs go through coal.
Critical points (eq. 9–14) are built from these arrays only for the pairs within the requested influence.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import coal
import numpy as np
import pinocchio as pin

from ._checks import LazyList
from .exceptions import InvalidInputError
from .robot import Robot
from .scene import Box, Capsule, Obstacle, PointCloud, Scene, Sphere

_WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class CriticalPoint:
    """The closest pair of points between one robot link and one obstacle (eq. 9–14): row ``k`` of a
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

    ``jacobian_1d`` (K x nv, eq. 14) is computed directly; the full (K, 3, nv) ``jacobian`` on first use. For a
    self-collision pair ``jacobian_1d`` is the rate of the distance, n^T (J_robot − J_other).
    """

    def __init__(self, links: Sequence[str], obstacles: Sequence[str], distance: np.ndarray, point_robot: np.ndarray,
                 point_obstacle: np.ndarray, normal: np.ndarray, obstacle_velocity: np.ndarray,
                 J_world: np.ndarray, mask: np.ndarray, other_mask: np.ndarray | None = None) -> None:
        self.links = links
        self.obstacles = obstacles
        self.distance = distance                    # (K,) m, signed
        self.point_robot = point_robot              # (K, 3) m
        self.point_obstacle = point_obstacle        # (K, 3) m
        self.normal = normal                        # (K, 3) unit, obstacle -> robot
        self.obstacle_velocity = obstacle_velocity  # (K, 3) m/s
        self._J_world = J_world                     # (6, nv) world-frame joint Jacobians (a copy)
        self._mask = mask                           # (K, nv) joints that move each point
        lin, ang = J_world[:3], J_world[3:]
        # n^T (J_v − [p]× J_ω) = n^T J_v − (n × p)^T J_ω
        self.jacobian_1d = (normal @ lin - _cross_rows(normal, point_robot) @ ang) * mask
        if other_mask is not None and other_mask.any():  # self-collision: the other point moves too
            self.jacobian_1d -= (normal @ lin - _cross_rows(normal, point_obstacle) @ ang) * other_mask
        self._jacobian: np.ndarray | None = None

    @property
    def jacobian(self) -> np.ndarray:
        """(K, 3, nv) Jacobians J_o of the robot points fixed to their links (eq. 9)."""
        if self._jacobian is None:
            self._jacobian = _point_jacobians(self._J_world, self.point_robot, self._mask)
        return self._jacobian

    def __len__(self) -> int:
        return len(self.distance)

    def points(self) -> list[CriticalPoint]:
        """The rows as CriticalPoint objects (views of this set)."""
        return [CriticalPoint(self, k) for k in range(len(self.distance))]


class State:
    """Kinematic state of ``robot`` at ``q`` among the obstacles of ``scene``.

    ``self_collision=True`` adds the robot's non-adjacent shape pairs (e.g. between the two arms of
    dual_lwr) to the critical points, with the other link's name in ``obstacle``.
    """

    def __init__(self, robot: Robot, q: np.ndarray | None = None, scene: Scene | None = None,
                 self_collision: bool = False) -> None:
        if not isinstance(robot, Robot):
            raise InvalidInputError(f"State: expected a taskqp Robot, received {type(robot).__name__}")
        self.robot = robot
        self.scene = scene if scene is not None else Scene()
        if not isinstance(self.scene, Scene):
            raise InvalidInputError(f"State: expected a taskqp Scene, received {type(self.scene).__name__}")
        self.self_collision = self_collision
        self.model = robot.model
        self.data = robot.model.createData()
        self._J_world = None  # view of data.J after the first update
        shapes = [s for s in robot.links if s.primitive]
        self._prim_joints = np.array([s.joint for s in shapes], dtype=int)
        self._prim_names = [s.name for s in shapes]
        self._prim_radius = np.array([s.radius for s in shapes])
        self._prim_local = np.array([np.stack([np.append(s.a_local, 1.0), np.append(s.b_local, 1.0)], axis=1)
                                     for s in shapes]).reshape(len(shapes), 4, 2)
        length2 = np.array([float(np.sum((s.b_local - s.a_local) ** 2)) for s in shapes])
        self._prim_inv_len2 = np.where(length2 > 1e-18, 1.0 / np.maximum(length2, 1e-300), 0.0)
        self._unique_joints = sorted(set(self._prim_joints.tolist()))
        self._joint_slot = np.array([self._unique_joints.index(j) for j in self._prim_joints], dtype=int)
        self._slots_identity = bool(np.array_equal(self._joint_slot, np.arange(len(self._unique_joints))))
        self._H = np.empty((len(self._unique_joints), 4, 4))
        self._support = np.zeros((self.model.njoints, robot.nv), dtype=bool)
        for j in range(1, self.model.njoints):
            for k in self.model.supports[j]:
                if k > 0:
                    jm = self.model.joints[k]
                    self._support[j, jm.idx_v:jm.idx_v + jm.nv] = True
        self._q_shape = (robot.nq,)
        self._structure_version = -1
        self._motion_version = -1
        self._cache: dict[float, CriticalSet] = {}
        self.q = robot.q_home.copy() if q is None else robot.check_q(q)
        self.update(self.q)

    # -- the one update per step ---------------------------------------------------------------------------
    def update(self, q: np.ndarray) -> State:
        """Recompute kinematics, Jacobians, frame placements and distances at ``q`` (rad)."""
        if not (type(q) is np.ndarray and q.dtype == np.float64 and q.shape == self._q_shape
                and math.isfinite(q.sum())):
            q = self.robot.check_q(q)
        self.q = q
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        if self._J_world is None:
            self._J_world = data.J
        if self.scene.structure_version != self._structure_version:
            self._rebuild_obstacles()
        if self.scene.motion_version != self._motion_version:
            self._read_obstacle_motion()
        self._compute_distances()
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
        return pin.getFrameJacobian(self.model, self.data, self.robot.frame_id(frame), _WORLD_ALIGNED)

    def point_jacobian(self, link: str, point: np.ndarray) -> np.ndarray:
        """3 x nv Jacobian of the world ``point`` (m) rigidly attached to ``link`` (a frame name)."""
        joint = self.model.frames[self.robot.frame_id(link)].parentJoint
        point = np.asarray(point, float).reshape(1, 3)
        return _point_jacobians(self._J_world, point, self._support[[joint]])[0]

    def critical_set(self, influence: float) -> CriticalSet:
        """Every (link, obstacle) pair closer than ``influence`` (m) as stacked arrays."""
        influence = float(influence)
        cached = self._cache.get(influence)
        if cached is not None:
            return cached
        rows = np.flatnonzero(self._pair_distance < influence)
        p_robot, p_obstacle, normal, joint, velocity, other = self._take(rows)
        links, obstacles = self._pair_links, self._pair_obstacles
        result = CriticalSet(LazyList(lambda: [links[r] for r in rows]), LazyList(lambda: [obstacles[r] for r in rows]),
                             self._pair_distance[rows], p_robot, p_obstacle, normal, velocity, self._J_world.copy(),
                             self._support[joint], self._support[other])
        self._cache[influence] = result
        return result

    def critical_points(self, influence: float = np.inf) -> list[CriticalPoint]:
        """One critical point per (robot link, obstacle) pair closer than ``influence`` (m)."""
        return self.critical_set(influence).points()

    def pair_count(self) -> int:
        """Number of candidate (link, obstacle) pairs at this update (all distances computed)."""
        return int(self._pair_distance.shape[0])

    def min_distance(self) -> tuple[float, str, str]:
        """(distance in m, link, obstacle) of the closest pair; (inf, "", "") without obstacles."""
        if self._pair_distance.size == 0:
            return np.inf, "", ""
        k = int(np.argmin(self._pair_distance))
        return float(self._pair_distance[k]), self._pair_links[k], self._pair_obstacles[k]

    # -- internals ---------------------------------------------------------------------------------------------
    def _rebuild_obstacles(self) -> None:
        """Split the scene into point-like obstacles (batched) and coal-handled ones; build the pair tables."""
        self._structure_version = self.scene.structure_version
        self._motion_version = -1
        obstacles = list(self.scene)
        self._point_obstacles = [o for o in obstacles if isinstance(o, Sphere | PointCloud)]
        self._coal_obstacles = [o for o in obstacles if isinstance(o, Capsule | Box)]
        for o in obstacles:
            if not isinstance(o, Sphere | PointCloud | Capsule | Box):
                raise InvalidInputError(f"obstacle {o.name!r}: unsupported type {type(o).__name__}")
        counts = [len(o.points) if isinstance(o, PointCloud) else 1 for o in self._point_obstacles]
        self._group_start = np.cumsum([0, *counts])[:-1].astype(int)
        self._group_count = np.array(counts, dtype=int)
        self._has_clouds = any(c > 1 for c in counts)
        self._coal_obstacle_geoms = {o.name: _coal_shape(o) for o in self._coal_obstacles}
        self._self_pairs = self.robot.self_collision_pairs() if self.self_collision else []
        # coal handles capsule/box obstacles, self-collision, and point obstacles near non-primitive links
        self._needs_coal = bool(self._coal_obstacles or self._self_pairs
                                or (self._point_obstacles and not all(s.primitive for s in self.robot.links)))

    def _read_obstacle_motion(self) -> None:
        self._motion_version = self.scene.motion_version
        pts, vel, rad = [], [], []
        for o in self._point_obstacles:
            if isinstance(o, PointCloud):
                pts.append(o.points)
                vel.append(o.point_velocities)
                rad.append(np.full(len(o.points), o.radius))
            else:
                pts.append(o.position[None])
                vel.append(o.velocity[None])
                rad.append(np.array([o.radius]))
        self._pts = np.concatenate(pts) if pts else np.zeros((0, 3))
        self._pts_vel = np.concatenate(vel) if vel else np.zeros((0, 3))
        self._pts_radius = np.concatenate(rad) if rad else np.zeros(0)
        self._radius_sum = self._prim_radius[:, None] + self._pts_radius[None, :]
        self._pts_owner = [o.name for o, c in zip(self._point_obstacles, self._group_count, strict=True)
                           for _ in range(c)]
        n_links, n_pts = len(self._prim_joints), len(self._pts)
        self._pair_rows = np.repeat(np.arange(n_links), n_pts)
        self._pair_cols = np.tile(np.arange(n_pts), n_links)
        self._pair_link_names = [self._prim_names[r] for r in self._pair_rows]
        self._pair_obstacle_names = [self._pts_owner[c] for c in self._pair_cols]

    def _compute_distances(self) -> None:
        """Distances of every candidate pair; the points, normals and joints of a pair are built on demand
        (``_take``) for the pairs a caller selects."""
        self._nb = 0
        self._coal_part: tuple | None = None
        if not (len(self._pts) or self._needs_coal):
            self._set_empty_tables()
            return
        oMi = self.data.oMi
        H = self._H
        for slot, joint in enumerate(self._unique_joints):
            H[slot] = oMi[joint].homogeneous
        distance, links, obstacles = self._batched_point_pairs(H)
        self._nb = len(distance)
        if self._needs_coal:
            part = self._coal_pair_table()
            if len(part[0]):
                self._coal_part = part
                distance = np.concatenate([distance, part[0]])
                links, obstacles = links + part[6], obstacles + part[7]
        self._pair_distance, self._pair_links, self._pair_obstacles = distance, links, obstacles

    def _take(self, rows: np.ndarray) -> tuple[np.ndarray, ...]:
        """(robot point, obstacle point, normal, joint, obstacle velocity, other joint) of the pairs ``rows``."""
        nb, part = self._nb, self._coal_part
        if part is None:
            if nb == 0:
                empty = np.zeros((0, 3))
                return empty, empty, empty, np.zeros(0, int), empty, np.zeros(0, int)
            return self._take_batched(rows)
        if nb == 0:
            return tuple(c[rows] for c in (part[1], part[2], part[3], part[4], part[5], part[8]))
        inside = rows < nb
        coal_rows = rows[~inside] - nb
        first = self._take_batched(rows[inside])
        second = tuple(c[coal_rows] for c in (part[1], part[2], part[3], part[4], part[5], part[8]))
        return tuple(np.concatenate([a, b]) for a, b in zip(first, second, strict=True))

    def _take_batched(self, rows: np.ndarray) -> tuple[np.ndarray, ...]:
        delta, norm, dist = self._b_delta[rows], self._b_norm[rows], self._b_dist[rows]
        link_rows, cols = self._b_rows[rows], self._b_cols[rows]
        degenerate = norm < 1e-12
        normal = delta / np.where(degenerate, 1.0, norm)[:, None]
        if degenerate.any():  # obstacle point on the link axis: a deterministic direction perpendicular to it
            normal[degenerate] = _perpendicular(self._b_AB[link_rows[degenerate]])
        point_obstacle = self._pts[cols] + normal * self._pts_radius[cols][:, None]
        point_robot = point_obstacle + normal * dist[:, None]
        return (point_robot, point_obstacle, normal, self._prim_joints[link_rows], self._pts_vel[cols],
                np.zeros(len(rows), dtype=int))

    def _set_empty_tables(self) -> None:
        self._nb, self._coal_part = 0, None
        self._pair_distance = np.zeros(0)
        self._pair_links, self._pair_obstacles = [], []

    def _batched_point_pairs(self, H: np.ndarray) -> tuple[np.ndarray, list[str], list[str]]:
        """Capsule (robot) – point (obstacle) distances for every pair in a few vectorised operations."""
        n_links = len(self._prim_joints)
        n_pts = len(self._pts)
        if n_links == 0 or n_pts == 0:
            return np.zeros(0), [], []
        slots = H if self._slots_identity else H[self._joint_slot]
        ends = np.matmul(slots, self._prim_local)                  # (L, 4, 2) capsule axis ends, world
        A = ends[:, :3, 0]
        AB = ends[:, :3, 1] - A
        AP = self._pts[None, :, :] - A[:, None, :]                  # (L, P, 3)
        t = np.einsum("lpk,lk->lp", AP, AB)
        t *= self._prim_inv_len2[:, None]
        np.clip(t, 0.0, 1.0, out=t)
        delta = t[..., None] * AB[:, None, :] - AP                  # obstacle point -> closest axis point
        norm = np.sqrt(np.einsum("lpk,lpk->lp", delta, delta))
        dist = norm - self._radius_sum
        self._b_AB = AB
        if not self._has_clouds:
            self._b_delta, self._b_norm = delta.reshape(-1, 3), norm.reshape(-1)
            self._b_dist, self._b_rows, self._b_cols = dist.reshape(-1), self._pair_rows, self._pair_cols
            return self._b_dist, self._pair_link_names, self._pair_obstacle_names
        # per (link, cloud) keep the closest point only
        best = np.stack([s + np.argmin(dist[:, s:s + c], axis=1)
                         for s, c in zip(self._group_start, self._group_count, strict=True)], axis=1)
        rows = np.repeat(np.arange(n_links), best.shape[1])
        cols = best.reshape(-1)
        flat = rows * n_pts + cols
        self._b_delta, self._b_norm = delta.reshape(-1, 3)[flat], norm.reshape(-1)[flat]
        self._b_dist, self._b_rows, self._b_cols = dist.reshape(-1)[flat], rows, cols
        return (self._b_dist, [self._prim_names[r] for r in rows], [self._pts_owner[c] for c in cols])

    def _coal_pair_table(self) -> tuple:
        """Pairs involving a non-point obstacle, a non-primitive robot shape, or two robot shapes (coal)."""
        request = coal.DistanceRequest()
        links = self.robot.links
        geoms = self.robot.collision_model.geometryObjects
        shapes = [geoms[s.geometry_index].geometry for s in links]
        placements = [coal.Transform3s(self.data.oMi[s.joint] * geoms[s.geometry_index].placement) for s in links]
        entries = []
        for o in self._coal_obstacles:
            tf = coal.Transform3s(o.rotation, o.position)
            geom = self._coal_obstacle_geoms[o.name]
            entries += [self._coal_entry(i, shapes[i], placements[i], geom, tf, o.name, o.velocity, request)
                        for i in range(len(links))]
        for i, shape in enumerate(links):
            if shape.primitive:
                continue
            for o in self._point_obstacles:  # batched above for primitive links only
                pts = o.points if isinstance(o, PointCloud) else o.position[None]
                sphere = coal.Sphere(max(o.radius, 1e-9))
                candidates = [self._coal_entry(i, shapes[i], placements[i], sphere,
                                               coal.Transform3s(np.eye(3), p), o.name, o.velocity, request)
                              for p in pts]
                entries.append(min(candidates, key=lambda e: e[0]))
        for i, j in self._self_pairs:
            entries.append(self._coal_entry(i, shapes[i], placements[i], shapes[j], placements[j],
                                            links[j].name, np.zeros(3), request, other_joint=links[j].joint))
        if not entries:
            return (np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, int),
                    np.zeros((0, 3)), [], [], np.zeros(0, int))
        d, pr, po, nrm, jt, vel, ln, on, oj = zip(*entries, strict=True)
        return (np.array(d), np.array(pr), np.array(po), np.array(nrm), np.array(jt, dtype=int), np.array(vel),
                list(ln), list(on), np.array(oj, dtype=int))

    def _coal_entry(self, i: int, shape: object, tf_robot: coal.Transform3s, other_shape: object,
                    tf_other: coal.Transform3s, other: str, velocity: np.ndarray,
                    request: coal.DistanceRequest, other_joint: int = 0) -> tuple:
        """One coal distance query between robot shape ``i`` and another shape, as a table row."""
        result = coal.DistanceResult()
        d = coal.distance(shape, tf_robot, other_shape, tf_other, request, result)
        p_robot = np.array(result.getNearestPoint1())
        p_other = np.array(result.getNearestPoint2())
        normal = -np.array(result.normal)  # coal's normal points from shape 1 (robot) to shape 2
        if np.linalg.norm(normal) < 1e-12:
            normal = _unit(p_robot - p_other)
        link = self.robot.links[i]
        return (d, p_robot, p_other, normal, link.joint, np.asarray(velocity, float), link.name, other, other_joint)


_LEVI_CIVITA = np.zeros((3, 3, 3))
_LEVI_CIVITA[0, 1, 2] = _LEVI_CIVITA[1, 2, 0] = _LEVI_CIVITA[2, 0, 1] = 1.0
_LEVI_CIVITA[0, 2, 1] = _LEVI_CIVITA[2, 1, 0] = _LEVI_CIVITA[1, 0, 2] = -1.0
_CROSS = _LEVI_CIVITA.reshape(3, 9).T.copy()  # (a ⊗ b).ravel() @ _CROSS = a × b


def _cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product a x b of two (K, 3) arrays (two numpy calls; np.cross costs more for small K)."""
    return (a[:, :, None] * b[:, None, :]).reshape(-1, 9) @ _CROSS


def _point_jacobians(J_world: np.ndarray, points: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(K, 3, nv) Jacobians of world points: J_v − [p]× J_ω with the world-frame joint Jacobians, masked."""
    K = len(points)
    skew = np.zeros((K, 3, 3))
    skew[:, 0, 1], skew[:, 0, 2] = -points[:, 2], points[:, 1]
    skew[:, 1, 0], skew[:, 1, 2] = points[:, 2], -points[:, 0]
    skew[:, 2, 0], skew[:, 2, 1] = -points[:, 1], points[:, 0]
    return (J_world[None, :3] - skew @ J_world[3:]) * mask[:, None, :]


def _coal_shape(obstacle: Obstacle) -> object:
    if isinstance(obstacle, Capsule):
        return coal.Capsule(obstacle.radius, obstacle.length)
    if isinstance(obstacle, Box):
        return coal.Box(*obstacle.size)
    raise InvalidInputError(f"obstacle {obstacle.name!r}: no coal shape for {type(obstacle).__name__}")


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 1e-12 else np.array([1.0, 0.0, 0.0])


def _perpendicular(axes: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to each row of ``axes`` (deterministic; any unit vector for zero rows)."""
    helper = np.where(np.abs(axes[:, [0]]) < 0.9 * np.linalg.norm(axes, axis=1, keepdims=True) + 1e-300,
                      np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    out = np.cross(axes, helper)
    n = np.linalg.norm(out, axis=1, keepdims=True)
    out = np.where(n > 1e-12, out / np.maximum(n, 1e-300), np.array([[0.0, 0.0, 1.0]]))
    return out
