"""The referee: every robot–obstacle distance recomputed by coal, independently of taskqp's own kernels.

The robot's collision ``GeometryModel`` (its URDF shapes, cylinders read as capsules exactly as the robot
does) is copied, the obstacles are added to it as coal objects fixed to the world, and one
``pinocchio.computeDistances`` call per step gives the distance of every (robot shape, obstacle shape) pair
with pinocchio's own forward kinematics. A point cloud becomes one coal sphere per point. Distances are
signed (m, negative inside), reduced to one figure per (link, obstacle) name pair, the minimum over the
shapes, as ``State.critical_set`` reports them.

Primitive pairs (a robot sphere or capsule against a sphere, capsule or point cloud) have closed-form
distances in coal and in taskqp, so the two must agree to round-off; pairs with a box go through coal's GJK
(tolerance ``GJK_TOLERANCE``) and are compared separately.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

import taskqp as tq

#: coal's GJK/EPA tolerance for the box pairs, m (coal's default of 1e-6 would dominate the comparison).
GJK_TOLERANCE = 1e-12


@dataclass
class Verdict:
    """The referee's figures at one step: per (link, obstacle) key the true distance (m) and the closest pair."""

    distance: np.ndarray          # (K,) m, signed, one per key of ``Referee.keys``; NaN where not computed exactly
    lower: np.ndarray             # (K,) m, a lower bound of each key's distance (equal to it where computed)
    min_distance: float           # m
    min_key: int                  # index into ``Referee.keys`` of the closest pair
    min_point: np.ndarray         # (3,) world point on the robot of the closest pair, m
    min_normal: np.ndarray        # (3,) unit normal of the closest pair, from the obstacle to the robot


class Referee:
    """coal distances of ``robot`` to ``obstacles``; ``judge(q)`` after the obstacles have moved.

    ``near`` (m) is the distance up to which every (link, obstacle) figure is computed exactly (beyond it only
    the overall minimum is); ``pairs_computed`` counts the coal queries made so far.
    """

    def __init__(self, robot: tq.Robot, obstacles: Sequence[tq.Obstacle], near: float = 0.5) -> None:
        self.robot = robot
        self.obstacles = list(obstacles)
        self.near = float(near)
        self.pairs_computed = 0
        self.geometry = robot.collision_model.copy()
        self.geometry.removeAllCollisionPairs()
        self.data = robot.model.createData()
        shapes = robot.links  # one LinkShape per robot geometry, in GeometryModel order
        robot_geoms = [(shape.geometry_index, shape.name, shape.primitive) for shape in shapes]
        self._robot_gids = [gid for gid, _, _ in robot_geoms]
        robot_shapes = [self.geometry.geometryObjects[gid].geometry for gid, _, _ in robot_geoms]
        # a capsule is bounded by its own segment and radius, any other shape by a sphere about its origin
        self._robot_half_lengths = np.array([float(g.halfLength) if isinstance(g, coal.Capsule) else 0.0
                                             for g in robot_shapes])
        self._robot_radii = np.array([float(g.radius) if isinstance(g, coal.Capsule) else _bounding_radius(g)
                                      for g in robot_shapes])
        self._obstacle_geoms: list[tuple[int, tq.Obstacle, int]] = []  # (geometry id, obstacle, point index)
        radii: list[float] = []
        for obstacle in self.obstacles:
            for point, shape in enumerate(_coal_shapes(obstacle)):
                gid = self.geometry.addGeometryObject(
                    pin.GeometryObject(f"referee:{obstacle.name}:{point}", 0, pin.SE3.Identity(), shape))
                self._obstacle_geoms.append((gid, obstacle, point))
                radii.append(_bounding_radius(shape))
        self._obstacle_radii = np.array(radii)
        self._pair_radii = self._robot_radii[:, None] + self._obstacle_radii[None, :]
        self._obstacle_centres = np.zeros((len(radii), 3))  # bounding-sphere centres (m), where the obstacles are
        self._stale = np.ones(len(radii), dtype=bool)        # coal object not yet placed there
        self._placed: list[tuple[np.ndarray, ...] | None] = [None] * len(self.obstacles)  # pose arrays last read
        keys: dict[tuple[str, str], int] = {}
        primitive: list[bool] = []
        pair_key: list[int] = []
        for gid_robot, link, robot_primitive in robot_geoms:
            for gid, obstacle, _ in self._obstacle_geoms:
                key = (link, obstacle.name)
                if key not in keys:
                    keys[key] = len(keys)
                    primitive.append(robot_primitive and not isinstance(obstacle, tq.Box))
                pair_key.append(keys[key])
                self.geometry.addCollisionPair(pin.CollisionPair(gid_robot, gid))
        self.keys: list[tuple[str, str]] = list(keys)
        self.primitive = np.array(primitive, dtype=bool)
        self._pair_key = np.array(pair_key, dtype=np.int64)
        self._library_index: tuple[tuple[str, ...], tuple[str, ...], np.ndarray] | None = None
        self.geometry_data = pin.GeometryData(self.geometry)
        for request in self.geometry_data.distanceRequests:
            request.gjk_tolerance = GJK_TOLERANCE
            request.epa_tolerance = GJK_TOLERANCE

    def _sync_obstacles(self) -> None:
        """Read where the obstacles are now into the bounding-sphere centres and mark the coal objects of those
        that moved as stale (an obstacle whose pose arrays are the ones last read has not moved: its setters
        replace them); a stale object is placed only when one of its pairs is computed (``_place``)."""
        start = 0
        for index, obstacle in enumerate(self.obstacles):
            pose: tuple[np.ndarray, ...]
            if isinstance(obstacle, tq.PointCloud):
                pose, count = (obstacle.points,), len(obstacle.points)
            else:
                pose, count = (obstacle.position, obstacle.rotation), 1
            last = self._placed[index]
            if last is None or any(a is not b for a, b in zip(pose, last, strict=True)):
                self._placed[index] = pose
                self._obstacle_centres[start:start + count] = pose[0]  # every obstacle shape is centred on its frame
                self._stale[start:start + count] = True
            start += count

    def _place(self, column: int) -> None:
        """Put obstacle object ``column``'s coal shape where its obstacle is now, in the model (for the next
        updates) and in this update's world placements."""
        gid, obstacle, _ = self._obstacle_geoms[column]
        rotation = _IDENTITY if isinstance(obstacle, tq.PointCloud) else obstacle.rotation
        placement = pin.SE3(rotation, self._obstacle_centres[column].copy())
        self.geometry.geometryObjects[gid].placement = placement
        self.geometry_data.oMg[gid] = placement
        self._stale[column] = False

    def judge(self, q: np.ndarray) -> Verdict:
        """True distances at ``q`` (rad) with the obstacles where they are now.

        Every pair's distance is bounded below by the distance from the robot shape's axis (a capsule's segment,
        any other shape's origin) to the obstacle shape's centre, less the radii that contain the two shapes
        about them (the bound also holds for a penetration depth). coal computes the pairs in increasing order of
        that bound until the bound passes both ``near`` and the smallest distance found: the minimum is exact, so
        is every (link, obstacle) figure at or below ``near``, and every other key has a lower bound
        (``Verdict.lower``).
        """
        self._sync_obstacles()
        pin.updateGeometryPlacements(self.robot.model, self.data, self.geometry, self.geometry_data, q)
        oMg = self.geometry_data.oMg
        placement = np.array([oMg[gid].homogeneous for gid in self._robot_gids])
        half = placement[:, :3, 2] * self._robot_half_lengths[:, None]  # a capsule's half axis (local z), m
        start, axis = placement[:, :3, 3] - half, 2.0 * half
        # distance from each robot segment (a point for the other shapes) to each obstacle's bounding centre
        offset = self._obstacle_centres[None, :, :] - start[:, None, :]
        length2 = np.einsum("ik,ik->i", axis, axis)
        along = np.einsum("ijk,ik->ij", offset, axis) / np.where(length2 > 0.0, length2, 1.0)[:, None]
        offset -= np.clip(along, 0.0, 1.0)[:, :, None] * axis[:, None, :]
        bound = (np.sqrt(np.einsum("ijk,ijk->ij", offset, offset)) - self._pair_radii).ravel()
        values = bound.copy()  # per pair: coal's distance where computed, the bound elsewhere
        bounds = bound.tolist()
        columns, stale, near = len(self._obstacle_radii), self._stale, self.near
        best, best_pair, best_result = np.inf, -1, None
        computed: list[int] = []
        for p in np.argsort(bound).tolist():
            if bounds[p] > near and bounds[p] >= best:
                break
            if stale[p % columns]:
                self._place(p % columns)
            result = pin.computeDistance(self.geometry, self.geometry_data, p)
            d = result.min_distance
            values[p] = d
            computed.append(p)
            if d < best:
                best, best_pair, best_result = d, p, result
        self.pairs_computed += len(computed)
        lower = np.full(len(self.keys), np.inf)
        np.minimum.at(lower, self._pair_key, values)
        distance = np.full(len(self.keys), np.inf)
        np.minimum.at(distance, self._pair_key[computed], values[computed])
        best_key = int(self._pair_key[best_pair])
        judged = distance <= near
        judged[best_key] = True
        distance[~judged] = np.nan
        point = np.array(best_result.getNearestPoint1())  # type: ignore[union-attr]
        normal = -np.array(best_result.normal)  # type: ignore[union-attr]  # coal's: robot shape → obstacle
        return Verdict(distance, lower, float(best), best_key, point, normal)

    def library_distances(self, state: tq.State) -> np.ndarray:
        """The library's figure for every key (m): the minimum of ``state.critical_set(inf)`` per (link,
        obstacle); NaN for a key the library does not report."""
        critical = state.critical_set(np.inf)
        links, obstacles = tuple(critical.links), tuple(critical.obstacles)
        cached = self._library_index
        if cached is None or cached[0] != links or cached[1] != obstacles:
            index = {key: k for k, key in enumerate(self.keys)}
            rows = np.array([index.get(key, -1) for key in zip(links, obstacles, strict=True)], dtype=np.int64)
            cached = self._library_index = (links, obstacles, rows)
        rows = cached[2]
        known = rows >= 0
        out = np.full(len(self.keys), np.inf)
        np.minimum.at(out, rows[known], np.asarray(critical.distance)[known])
        out[np.isinf(out)] = np.nan
        return out


_IDENTITY = np.eye(3)


def _bounding_radius(shape: object) -> float:
    """Radius (m) of a sphere about the shape's frame origin that contains it (exact for spheres and capsules,
    the half-diagonal of coal's local bounding box otherwise)."""
    if isinstance(shape, coal.Sphere):
        return float(shape.radius)
    if isinstance(shape, coal.Capsule):
        return float(shape.radius + shape.halfLength)
    shape.computeLocalAABB()  # type: ignore[attr-defined]
    return float(np.linalg.norm(shape.aabb_center) + shape.aabb_radius)  # type: ignore[attr-defined]


def _coal_shapes(obstacle: tq.Obstacle) -> list[object]:
    """The coal shapes of one obstacle, in its own frame (a point cloud: one sphere per point)."""
    if isinstance(obstacle, tq.Sphere):
        return [coal.Sphere(obstacle.radius)]
    if isinstance(obstacle, tq.Capsule):
        return [coal.Capsule(obstacle.radius, obstacle.length)]
    if isinstance(obstacle, tq.Box):
        return [coal.Box(*np.asarray(obstacle.size, float))]
    if isinstance(obstacle, tq.PointCloud):
        return [coal.Sphere(obstacle.radius) for _ in range(len(obstacle.points))]
    raise tq.InvalidInputError(f"referee: obstacle {obstacle.name!r} of type {type(obstacle).__name__} has no coal "
                               "shape; expected a Sphere, Capsule, Box or PointCloud")
