"""Obstacles (spheres, capsules, boxes, point clouds), possibly moving, and the Scene that holds them.

Positions are in the world frame (m), velocities in m/s. An obstacle moves either because the user assigns
``position``/``velocity`` every step, or because it has a ``motion``: a function of time ``t`` (s) returning its
position (velocity then by central difference) or a ``(position, velocity)`` pair, applied by ``Scene.set_time``.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterable, Iterator, Sequence

import numpy as np

from ._checks import as_matrix, as_vector, positive
from .exceptions import InvalidInputError, UnknownNameError

Motion = Callable[[float], "np.ndarray | tuple[np.ndarray, np.ndarray]"]
_counter = itertools.count()


class Obstacle:
    """Base class: a named rigid obstacle with a world position (m), rotation and linear velocity (m/s)."""

    kind = "obstacle"

    def __init__(self, position: Sequence[float], name: str | None, velocity: Sequence[float] | None,
                 rotation: np.ndarray | None, motion: Motion | None) -> None:
        self.name = name if name is not None else f"{self.kind}{next(_counter)}"
        self._scenes: list[Scene] = []
        self._position = as_vector(position, 3, f"{self.name}.position")
        self._velocity = np.zeros(3) if velocity is None else as_vector(velocity, 3, f"{self.name}.velocity")
        self._rotation = np.eye(3) if rotation is None else _rotation_matrix(rotation, self.name)
        self.motion = motion

    # -- pose and velocity -----------------------------------------------------------------------------
    @property
    def position(self) -> np.ndarray:
        """World position of the obstacle's centre, m (read-only view; assign to move it)."""
        view = self._position.view()
        view.flags.writeable = False
        return view

    @position.setter
    def position(self, value: Sequence[float]) -> None:
        self._position = as_vector(value, 3, f"{self.name}.position")
        self._touch(moved=True)

    @property
    def velocity(self) -> np.ndarray:
        """Linear velocity, m/s, used by avoidance tasks and collision constraints."""
        view = self._velocity.view()
        view.flags.writeable = False
        return view

    @velocity.setter
    def velocity(self, value: Sequence[float]) -> None:
        self._velocity = as_vector(value, 3, f"{self.name}.velocity")
        self._touch(moved=True)

    @property
    def rotation(self) -> np.ndarray:
        """World rotation matrix of the obstacle (3 x 3)."""
        return self._rotation.copy()

    @rotation.setter
    def rotation(self, value: np.ndarray) -> None:
        self._rotation = _rotation_matrix(value, self.name)
        self._touch(moved=True)

    def __setattr__(self, name: str, value: object) -> None:
        super().__setattr__(name, value)
        if name in ("radius", "length", "size") and "_scenes" in self.__dict__:
            self._touch(moved=False)  # a new shape: states rebuild their collision data

    def set_time(self, t: float) -> None:
        """Apply ``motion(t)`` if the obstacle has one (position, and velocity when it is returned)."""
        if self.motion is None:
            return
        out = self.motion(t)
        if isinstance(out, tuple):
            position, velocity = out
        else:
            h = 1e-4
            position = out
            velocity = (np.asarray(self.motion(t + h), float) - np.asarray(self.motion(t - h), float)) / (2 * h)
        self._position = as_vector(position, 3, f"{self.name}.motion(t)")
        self._velocity = as_vector(velocity, 3, f"{self.name}.motion(t) velocity")
        self._touch(moved=True)

    def _touch(self, moved: bool) -> None:
        for scene in self._scenes:
            scene._changed(structure=not moved)

    def __repr__(self) -> str:
        p = np.array2string(self._position, precision=3)
        return f"{type(self).__name__}(name={self.name!r}, position={p} m)"


class Sphere(Obstacle):
    """Sphere of ``radius`` (m) centred at ``position``."""

    kind = "sphere"

    def __init__(self, radius: float, position: Sequence[float] = (0.0, 0.0, 0.0), name: str | None = None,
                 velocity: Sequence[float] | None = None, motion: Motion | None = None) -> None:
        self.radius = positive(radius, "Sphere.radius")
        super().__init__(position, name, velocity, None, motion)


class Capsule(Obstacle):
    """Capsule: segment of ``length`` (m) along the obstacle's local z axis, swept by ``radius`` (m)."""

    kind = "capsule"

    def __init__(self, radius: float, length: float, position: Sequence[float] = (0.0, 0.0, 0.0),
                 rotation: np.ndarray | None = None, name: str | None = None,
                 velocity: Sequence[float] | None = None, motion: Motion | None = None) -> None:
        self.radius = positive(radius, "Capsule.radius")
        self.length = positive(length, "Capsule.length", allow_zero=True)
        super().__init__(position, name, velocity, rotation, motion)

    @classmethod
    def between(cls, a: Sequence[float], b: Sequence[float], radius: float, **kwargs: object) -> Capsule:
        """Capsule whose axis runs from point ``a`` to point ``b`` (m)."""
        a = as_vector(a, 3, "Capsule.between a")
        b = as_vector(b, 3, "Capsule.between b")
        return cls(radius, float(np.linalg.norm(b - a)), position=(a + b) / 2,
                   rotation=rotation_z_to(b - a), **kwargs)  # type: ignore[arg-type]

    def endpoints(self) -> tuple[np.ndarray, np.ndarray]:
        """World positions of the two ends of the axis, m."""
        half = 0.5 * self.length * self._rotation[:, 2]
        return self._position - half, self._position + half


class Box(Obstacle):
    """Box with full edge lengths ``size`` = (x, y, z) in m, centred at ``position``."""

    kind = "box"

    def __init__(self, size: Sequence[float], position: Sequence[float] = (0.0, 0.0, 0.0),
                 rotation: np.ndarray | None = None, name: str | None = None,
                 velocity: Sequence[float] | None = None, motion: Motion | None = None) -> None:
        size_arr = as_vector(size, 3, "Box.size")
        if np.any(size_arr <= 0):
            raise InvalidInputError(f"Box.size: every edge length must be > 0 m, received {size_arr}")
        self.size = size_arr
        super().__init__(position, name, velocity, rotation, motion)


class PointCloud(Obstacle):
    """A set of points (m, world frame), e.g. from a depth camera, each inflated by ``radius`` (m, may be 0).

    ``position`` is the centroid; assign ``points`` to replace the cloud. ``velocity`` is one velocity for the
    whole cloud or one per point (P x 3).
    """

    kind = "pointcloud"

    def __init__(self, points: np.ndarray, radius: float = 0.0, name: str | None = None,
                 velocity: np.ndarray | None = None) -> None:
        self.radius = positive(radius, "PointCloud.radius", allow_zero=True)
        pts = self._check_points(points, name)
        self._points = pts
        super().__init__(pts.mean(axis=0), name, None, None, None)
        self._point_velocities = np.zeros_like(pts)
        if velocity is not None:
            self.velocity = velocity  # type: ignore[assignment]

    @staticmethod
    def _check_points(points: np.ndarray, name: str | None) -> np.ndarray:
        pts = as_matrix(points, (None, 3), f"{name or 'PointCloud'}.points")
        if pts.shape[0] == 0:
            raise InvalidInputError(f"{name or 'PointCloud'}.points: a point cloud needs at least one point")
        return pts

    @property
    def points(self) -> np.ndarray:
        """The points, P x 3, m."""
        return self._points

    @points.setter
    def points(self, value: np.ndarray) -> None:
        pts = self._check_points(value, self.name)
        resized = pts.shape[0] != self._points.shape[0]
        self._points = pts
        self._position = pts.mean(axis=0)
        if resized:
            self._point_velocities = np.zeros_like(pts)
        self._touch(moved=not resized)

    @property
    def velocity(self) -> np.ndarray:
        return self._velocity

    @velocity.setter
    def velocity(self, value: np.ndarray) -> None:
        arr = np.asarray(value, dtype=float)
        if arr.shape == (3,):
            self._point_velocities = np.broadcast_to(arr, self._points.shape).copy()
        else:
            self._point_velocities = as_matrix(arr, (self._points.shape[0], 3), f"{self.name}.velocity")
        if not np.all(np.isfinite(self._point_velocities)):
            raise InvalidInputError(f"{self.name}.velocity: contains NaN or inf")
        self._velocity = self._point_velocities.mean(axis=0)
        self._touch(moved=True)

    @property
    def point_velocities(self) -> np.ndarray:
        """Velocity of every point, P x 3, m/s."""
        return self._point_velocities

    @Obstacle.position.setter
    def position(self, value: Sequence[float]) -> None:
        new = as_vector(value, 3, f"{self.name}.position")
        self.points = self._points + (new - self._position)


class Scene:
    """The obstacles around the robot, indexed by name.

    A ``State`` reads the scene at every ``update``: moved obstacles are seen at the next update; added or
    removed obstacles make the state rebuild its collision pairs.
    """

    def __init__(self, obstacles: Iterable[Obstacle] = ()) -> None:
        self._obstacles: dict[str, Obstacle] = {}
        self.structure_version = 0
        self.motion_version = 0
        self.time = 0.0
        for obstacle in obstacles:
            self.add(obstacle)

    def add(self, obstacle: Obstacle) -> Obstacle:
        """Add an obstacle; its name must be new in this scene."""
        if not isinstance(obstacle, Obstacle):
            raise InvalidInputError(f"Scene.add: expected a Sphere, Capsule, Box or PointCloud, "
                                    f"received {type(obstacle).__name__}")
        if obstacle.name in self._obstacles:
            raise InvalidInputError(f"Scene.add: an obstacle named {obstacle.name!r} is already in the scene")
        self._obstacles[obstacle.name] = obstacle
        obstacle._scenes.append(self)
        self._changed(structure=True)
        return obstacle

    def remove(self, name: str) -> Obstacle:
        """Remove the obstacle called ``name`` and return it."""
        obstacle = self[name]
        del self._obstacles[name]
        obstacle._scenes.remove(self)
        self._changed(structure=True)
        return obstacle

    def set_time(self, t: float) -> None:
        """Move every obstacle that has a ``motion`` to time ``t`` (s)."""
        self.time = float(t)
        for obstacle in self._obstacles.values():
            obstacle.set_time(self.time)

    def _changed(self, structure: bool) -> None:
        self.motion_version += 1
        if structure:
            self.structure_version += 1

    def __getitem__(self, name: str) -> Obstacle:
        try:
            return self._obstacles[name]
        except KeyError:
            raise UnknownNameError("obstacle", name, list(self._obstacles)) from None

    def __contains__(self, name: object) -> bool:
        return name in self._obstacles

    def __iter__(self) -> Iterator[Obstacle]:
        return iter(list(self._obstacles.values()))

    def __len__(self) -> int:
        return len(self._obstacles)

    @property
    def names(self) -> list[str]:
        """Names of the obstacles, in insertion order."""
        return list(self._obstacles)

    def __repr__(self) -> str:
        return f"Scene({list(self._obstacles.values())!r})"


def _rotation_matrix(value: object, name: str) -> np.ndarray:
    R = as_matrix(value, (3, 3), f"{name}.rotation")
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise InvalidInputError(f"{name}.rotation: not a proper rotation matrix (R R^T = I, det R = 1)")
    return R


def rotation_z_to(axis: np.ndarray) -> np.ndarray:
    """A rotation whose z column is the unit vector along ``axis`` (identity for a zero axis)."""
    norm = np.linalg.norm(axis)
    if norm < 1e-12:
        return np.eye(3)
    z = axis / norm
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])
