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

    distance: np.ndarray          # (K,) m, signed, one per key of ``Referee.keys``
    min_distance: float           # m
    min_key: int                  # index into ``Referee.keys`` of the closest pair
    min_point: np.ndarray         # (3,) world point on the robot of the closest pair, m
    min_normal: np.ndarray        # (3,) unit normal of the closest pair, from the obstacle to the robot


class Referee:
    """coal distances of ``robot`` to ``obstacles``; ``judge(q)`` after the obstacles have moved."""

    def __init__(self, robot: tq.Robot, obstacles: Sequence[tq.Obstacle]) -> None:
        self.robot = robot
        self.obstacles = list(obstacles)
        self.geometry = robot.collision_model.copy()
        self.data = robot.model.createData()
        shapes = robot.links  # one LinkShape per robot geometry, in GeometryModel order
        robot_geoms = [(shape.geometry_index, shape.name, shape.primitive) for shape in shapes]
        self._obstacle_geoms: list[tuple[int, tq.Obstacle, int]] = []  # (geometry id, obstacle, point index)
        for obstacle in self.obstacles:
            for point, shape in enumerate(_coal_shapes(obstacle)):
                gid = self.geometry.addGeometryObject(
                    pin.GeometryObject(f"referee:{obstacle.name}:{point}", 0, pin.SE3.Identity(), shape))
                self._obstacle_geoms.append((gid, obstacle, point))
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
        self.geometry_data = pin.GeometryData(self.geometry)
        for request in self.geometry_data.distanceRequests:
            request.gjk_tolerance = GJK_TOLERANCE
            request.epa_tolerance = GJK_TOLERANCE

    def judge(self, q: np.ndarray) -> Verdict:
        """True distances at ``q`` (rad) with the obstacles where they are now."""
        for gid, obstacle, index in self._obstacle_geoms:
            if isinstance(obstacle, tq.PointCloud):
                placement = pin.SE3(np.eye(3), np.array(obstacle.points[index]))
            else:
                placement = pin.SE3(obstacle.rotation, np.array(obstacle.position))
            self.geometry.geometryObjects[gid].placement = placement
        pin.computeDistances(self.robot.model, self.data, self.geometry, self.geometry_data, q)
        results = self.geometry_data.distanceResults
        pair = np.array([r.min_distance for r in results])
        distance = np.full(len(self.keys), np.inf)
        np.minimum.at(distance, self._pair_key, pair)
        best = int(np.argmin(pair))
        point = np.array(results[best].getNearestPoint1())
        normal = -np.array(results[best].normal)  # coal's normal points from the robot shape to the obstacle
        return Verdict(distance, float(pair[best]), int(self._pair_key[best]), point, normal)

    def library_distances(self, state: tq.State) -> np.ndarray:
        """The library's figure for every key (m): the minimum of ``state.critical_set(inf)`` per (link,
        obstacle); NaN for a key the library does not report."""
        critical = state.critical_set(np.inf)
        index = {key: k for k, key in enumerate(self.keys)}
        out = np.full(len(self.keys), np.nan)
        for link, obstacle, d in zip(critical.links, critical.obstacles, critical.distance, strict=True):
            k = index.get((link, obstacle))
            if k is not None:
                out[k] = d if np.isnan(out[k]) else min(out[k], d)
        return out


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
