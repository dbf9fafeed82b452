"""Obstacles (spheres, capsules, boxes, point clouds), possibly moving, and the Scene that holds them.

Positions are in the world frame (m), velocities in m/s. An obstacle moves either because the user assigns
``position``/``velocity`` every step, or because it has a ``motion``: a function of time ``t`` (s) returning its
position (velocity then by central difference) or a ``(position, velocity)`` pair, applied by ``Scene.set_time``.
"""

from __future__ import annotations

import copy
import itertools
from collections.abc import Callable, Iterable, Iterator

import numpy as np
from numpy.typing import ArrayLike

from ._checks import as_matrix, as_vector, positive
from ._checks import frozen as _frozen  # a read-only copy: changes go through the setters, which tell the scenes
from .exceptions import InvalidInputError, UnknownNameError

Motion = Callable[[float], "np.ndarray | tuple[np.ndarray, np.ndarray]"]
_counter = itertools.count()


class Obstacle:
    """Base class: a named rigid obstacle with a world position (m), rotation and linear velocity (m/s)."""

    kind = "obstacle"

    def __init__(self, position: ArrayLike, name: str | None, velocity: ArrayLike | None,
                 rotation: np.ndarray | None, motion: Motion | None) -> None:
        self._scenes: list[Scene] = []
        self._name = _check_name(name) if name is not None else f"{self.kind}{next(_counter)}"
        self._position = _frozen(as_vector(position, 3, f"{self.name}.position"))
        self._velocity = _frozen(np.zeros(3) if velocity is None else as_vector(velocity, 3, f"{self.name}.velocity"))
        self._rotation = _frozen(np.eye(3) if rotation is None else _rotation_matrix(rotation, self.name))
        self.motion = motion

    # -- name and motion -------------------------------------------------------------------------------
    @property
    def name(self) -> str:
        """The obstacle's name, unique in every scene that holds it (renaming re-indexes those scenes)."""
        return self._name

    @name.setter
    def name(self, value: str) -> None:
        new = _check_name(value)
        if new == self._name:
            return
        for scene in self._scenes:
            if new in scene:
                raise InvalidInputError(f"{self._name}.name: an obstacle named {new!r} is already in the scene")
        old, self._name = self._name, new
        for scene in self._scenes:
            scene._renamed(old, self)

    @property
    def motion(self) -> Motion | None:
        """A function of time t (s) returning the position (m) or (position, velocity); None when static."""
        return self._motion

    @motion.setter
    def motion(self, value: Motion | None) -> None:
        if value is not None and not callable(value):
            raise InvalidInputError(f"{self._name}.motion: expected a function of time t (s) or None, "
                                    f"received {type(value).__name__}")
        self._motion = value

    # -- pose and velocity -----------------------------------------------------------------------------
    @property
    def position(self) -> np.ndarray:
        """World position of the obstacle's centre, m (read-only; assign to move it)."""
        return self._position

    @position.setter
    def position(self, value: ArrayLike) -> None:
        self._position = _frozen(as_vector(value, 3, f"{self.name}.position"))
        self._touch(moved=True)

    @property
    def velocity(self) -> np.ndarray:
        """Linear velocity, m/s, used by avoidance tasks and collision constraints (read-only)."""
        return self._velocity

    @velocity.setter
    def velocity(self, value: ArrayLike) -> None:
        self._velocity = _frozen(as_vector(value, 3, f"{self.name}.velocity"))
        self._touch(moved=True)

    @property
    def rotation(self) -> np.ndarray:
        """World rotation matrix of the obstacle (3 x 3, read-only)."""
        return self._rotation

    @rotation.setter
    def rotation(self, value: np.ndarray) -> None:
        self._rotation = _frozen(_rotation_matrix(value, self.name))
        self._touch(moved=True)

    def set_time(self, t: float) -> None:
        """Apply ``motion(t)`` if the obstacle has one (position, and velocity when it is returned)."""
        if self._motion is None:
            return
        position, velocity = self._motion_at(t)
        self._position, self._velocity = _frozen(position), _frozen(velocity)
        self._touch(moved=True)

    def _motion_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(position m, velocity m/s) of ``motion`` at time ``t`` (s); velocity by central difference when
        the motion returns only a position."""
        motion = self._motion
        out = motion(t)  # type: ignore[misc]
        if isinstance(out, tuple):
            position, velocity = out
        else:
            h = 1e-4
            position = out
            ahead = as_vector(motion(t + h), 3, f"{self.name}.motion(t)")  # type: ignore[misc]
            behind = as_vector(motion(t - h), 3, f"{self.name}.motion(t)")  # type: ignore[misc]
            velocity = (ahead - behind) / (2 * h)
        return (as_vector(position, 3, f"{self.name}.motion(t)"),
                as_vector(velocity, 3, f"{self.name}.motion(t) velocity"))

    def _touch(self, moved: bool) -> None:
        """Tell the scenes holding this obstacle: a motion (states re-read poses) or a new shape (states rebuild
        their collision data)."""
        for scene in self._scenes:
            scene._changed(structure=not moved)

    def _set_radius(self, value: float, allow_zero: bool) -> None:
        self._radius = positive(value, f"{type(self).__name__}.radius", allow_zero=allow_zero)
        self._touch(moved=False)

    def __copy__(self) -> Obstacle:
        """The same obstacle in no scene (a copy added to a scene does not tell the original's scenes)."""
        new = object.__new__(type(self))
        new.__dict__.update(self.__dict__)
        new._scenes = []
        return new

    def __deepcopy__(self, memo: dict) -> Obstacle:
        """A deep copy; it belongs to the copies of its scenes made by the same ``deepcopy`` call, if any."""
        new = object.__new__(type(self))
        memo[id(self)] = new
        for key, value in self.__dict__.items():
            if isinstance(value, np.ndarray):
                new.__dict__[key] = _frozen(value)
            elif key != "_scenes":
                new.__dict__[key] = copy.deepcopy(value, memo)
        new._scenes = [memo[id(scene)] for scene in self._scenes if id(scene) in memo]
        return new

    def __repr__(self) -> str:
        p = np.array2string(self._position, precision=3)
        return f"{type(self).__name__}(name={self.name!r}, position={p} m)"


class Sphere(Obstacle):
    """Sphere of ``radius`` (m) centred at ``position``."""

    kind = "sphere"

    def __init__(self, radius: float, position: ArrayLike = (0.0, 0.0, 0.0), name: str | None = None,
                 velocity: ArrayLike | None = None, motion: Motion | None = None) -> None:
        self._radius = positive(radius, "Sphere.radius")
        super().__init__(position, name, velocity, None, motion)

    @property
    def radius(self) -> float:
        """Radius, m (> 0)."""
        return self._radius

    @radius.setter
    def radius(self, value: float) -> None:
        self._set_radius(value, allow_zero=False)


class Capsule(Obstacle):
    """Capsule: segment of ``length`` (m) along the obstacle's local z axis, swept by ``radius`` (m)."""

    kind = "capsule"

    def __init__(self, radius: float, length: float, position: ArrayLike = (0.0, 0.0, 0.0),
                 rotation: np.ndarray | None = None, name: str | None = None,
                 velocity: ArrayLike | None = None, motion: Motion | None = None) -> None:
        self._radius = positive(radius, "Capsule.radius")
        self._length = positive(length, "Capsule.length", allow_zero=True)
        super().__init__(position, name, velocity, rotation, motion)

    @property
    def radius(self) -> float:
        """Radius swept around the axis, m (> 0)."""
        return self._radius

    @radius.setter
    def radius(self, value: float) -> None:
        self._set_radius(value, allow_zero=False)

    @property
    def length(self) -> float:
        """Length of the axis, m (>= 0; 0 is a sphere)."""
        return self._length

    @length.setter
    def length(self, value: float) -> None:
        self._length = positive(value, "Capsule.length", allow_zero=True)
        self._touch(moved=False)

    @classmethod
    def between(cls, a: ArrayLike, b: ArrayLike, radius: float, name: str | None = None,
                velocity: ArrayLike | None = None, motion: Motion | None = None) -> Capsule:
        """Capsule whose axis runs from point ``a`` to point ``b`` (m); the other arguments as the constructor's."""
        start = as_vector(a, 3, "Capsule.between a")
        end = as_vector(b, 3, "Capsule.between b")
        return cls(radius, float(np.linalg.norm(end - start)), position=(start + end) / 2,
                   rotation=rotation_z_to(end - start), name=name, velocity=velocity, motion=motion)

    def endpoints(self) -> tuple[np.ndarray, np.ndarray]:
        """World positions of the two ends of the axis, m."""
        half = 0.5 * self.length * self._rotation[:, 2]
        return self._position - half, self._position + half


class Box(Obstacle):
    """Box with full edge lengths ``size`` = (x, y, z) in m, centred at ``position``."""

    kind = "box"

    def __init__(self, size: ArrayLike, position: ArrayLike = (0.0, 0.0, 0.0),
                 rotation: np.ndarray | None = None, name: str | None = None,
                 velocity: ArrayLike | None = None, motion: Motion | None = None) -> None:
        self._size = _frozen(_check_size(size))
        super().__init__(position, name, velocity, rotation, motion)

    @property
    def size(self) -> np.ndarray:
        """Full edge lengths (x, y, z), m, each > 0 (read-only; assign to resize)."""
        return self._size

    @size.setter
    def size(self, value: ArrayLike) -> None:
        self._size = _frozen(_check_size(value))
        self._touch(moved=False)


class PointCloud(Obstacle):
    """A set of points (m, world frame), e.g. from a depth camera, each inflated by ``radius`` (m, may be 0).

    ``position`` is the centroid; assign ``points`` to replace the cloud. ``velocity`` is one velocity for the
    whole cloud or one per point (P x 3).
    """

    kind = "pointcloud"

    def __init__(self, points: np.ndarray, radius: float = 0.0, name: str | None = None,
                 velocity: np.ndarray | None = None) -> None:
        self._radius = positive(radius, "PointCloud.radius", allow_zero=True)
        pts = self._check_points(points, name)
        self._points = _frozen(pts)
        super().__init__(pts.mean(axis=0), name, None, None, None)
        self._point_velocities = _frozen(np.zeros_like(pts))
        if velocity is not None:
            self.velocity = velocity

    @staticmethod
    def _check_points(points: np.ndarray, name: str | None) -> np.ndarray:
        pts = as_matrix(points, (None, 3), f"{name or 'PointCloud'}.points")
        if pts.shape[0] == 0:
            raise InvalidInputError(f"{name or 'PointCloud'}.points: a point cloud needs at least one point")
        return pts

    @property
    def radius(self) -> float:
        """Inflation radius of every point, m (>= 0)."""
        return self._radius

    @radius.setter
    def radius(self, value: float) -> None:
        self._set_radius(value, allow_zero=True)

    @property
    def points(self) -> np.ndarray:
        """The points, P x 3, m (read-only; assign to replace the cloud)."""
        return self._points

    @points.setter
    def points(self, value: np.ndarray) -> None:
        pts = self._check_points(value, self.name)
        resized = pts.shape[0] != self._points.shape[0]
        self._points = _frozen(pts)
        self._position = _frozen(pts.mean(axis=0))
        if resized:
            self._point_velocities = _frozen(np.zeros_like(pts))
        self._touch(moved=not resized)

    @property
    def velocity(self) -> np.ndarray:
        """Mean velocity of the points, m/s (read-only); assign one 3-vector or one per point (P x 3)."""
        return self._velocity

    @velocity.setter
    def velocity(self, value: ArrayLike) -> None:
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(f"{self.name}.velocity: cannot be read as numbers ({exc})") from None
        if arr.shape == (3,):
            self._point_velocities = _frozen(np.broadcast_to(arr, self._points.shape))
        else:
            self._point_velocities = _frozen(as_matrix(arr, (self._points.shape[0], 3), f"{self.name}.velocity"))
        if not np.all(np.isfinite(self._point_velocities)):
            raise InvalidInputError(f"{self.name}.velocity: contains NaN or inf")
        self._velocity = _frozen(self._point_velocities.mean(axis=0))
        self._touch(moved=True)

    @property
    def point_velocities(self) -> np.ndarray:
        """Velocity of every point, P x 3, m/s (read-only)."""
        return self._point_velocities

    @property
    def position(self) -> np.ndarray:
        """Centroid of the points, m (read-only; assign to translate the whole cloud)."""
        return self._position

    @position.setter
    def position(self, value: ArrayLike) -> None:
        new = as_vector(value, 3, f"{self.name}.position")
        self.points = self._points + (new - self._position)

    def set_time(self, t: float) -> None:
        """Translate the whole cloud to ``motion(t)`` (its centroid), with that velocity for every point."""
        if self._motion is None:
            return
        position, velocity = self._motion_at(t)
        self._points = _frozen(self._points + (position - self._position))
        self._position = _frozen(position)
        self._point_velocities = _frozen(np.broadcast_to(velocity, self._points.shape))
        self._velocity = _frozen(velocity)
        self._touch(moved=True)


class Scene:
    """The obstacles around the robot, indexed by name.

    A ``State`` reads the scene at every ``update``: every setter of an obstacle (pose, velocity, radius,
    length, size, points, name) bumps ``motion_version`` (and ``structure_version`` for a new shape or an
    added, removed or renamed obstacle), so the change is seen at the next update. The arrays an obstacle
    returns are read-only: assign a new value instead of writing into them.
    """

    def __init__(self, obstacles: Iterable[Obstacle] = ()) -> None:
        self._obstacles: dict[str, Obstacle] = {}
        self._structure_version = 0
        self._motion_version = 0
        self._time = 0.0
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

    def __copy__(self) -> Scene:
        """A new Scene holding the same obstacle objects (adding to or removing from it leaves this one alone)."""
        new = Scene(self)
        new._time = self._time
        return new

    @property
    def structure_version(self) -> int:
        """Incremented when an obstacle is added, removed, renamed or changes shape (read-only)."""
        return self._structure_version

    @property
    def motion_version(self) -> int:
        """Incremented on every change of an obstacle, motion included (read-only)."""
        return self._motion_version

    @property
    def time(self) -> float:
        """Time of the last ``set_time``, s; assigning it is ``set_time``."""
        return self._time

    @time.setter
    def time(self, t: float) -> None:
        self.set_time(t)

    def set_time(self, t: float) -> None:
        """Move every obstacle that has a ``motion`` to time ``t`` (s, finite)."""
        try:
            time = float(t)
        except (TypeError, ValueError):
            raise InvalidInputError(f"Scene.set_time: the time is a number of seconds, received {t!r}") from None
        if not np.isfinite(time):
            raise InvalidInputError(f"Scene.set_time: the time must be finite, received {t!r} s")
        self._time = time
        for obstacle in self._obstacles.values():
            obstacle.set_time(time)

    def _renamed(self, old: str, obstacle: Obstacle) -> None:
        """Re-index ``obstacle`` after it was renamed from ``old`` (insertion order kept)."""
        self._obstacles = {(obstacle.name if key == old else key): o for key, o in self._obstacles.items()}
        self._changed(structure=True)

    def _changed(self, structure: bool) -> None:
        self._motion_version += 1
        if structure:
            self._structure_version += 1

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


def _check_name(value: object) -> str:
    if not isinstance(value, str) or not value:
        raise InvalidInputError(f"obstacle name: expected a non-empty string, received {value!r}")
    return value


def _check_size(value: object) -> np.ndarray:
    size = as_vector(value, 3, "Box.size")
    if np.any(size <= 0):
        raise InvalidInputError(f"Box.size: every edge length must be > 0 m, received {size}")
    return size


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
