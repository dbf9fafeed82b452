"""The human tracker: camera frames to obstacles of a Scene in the robot base frame (see ``streams`` for the
data and how bad data is handled), and the player that feeds a stream to it in simulated time."""

from __future__ import annotations

import warnings
from collections import deque
from collections.abc import Sequence
from typing import cast

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from .._checks import as_vector, positive
from ..exceptions import InvalidInputError
from ..scene import Capsule, Obstacle, PointCloud, Scene, rotation_z_to
from .calibration import as_rotation_translation
from .streams import ARM_EDGES, DroppedFrameWarning, HumanFrame, InvalidPointWarning, StampOrderWarning


# --------------------------------------------------------------------------- tracker
class HumanTracker:
    """Frames → obstacles in the robot base frame, updated in place in ``scene``.

    ``camera_to_base``: the camera pose in the base frame (``pin.SE3``, 4 x 4 or ``(R, t)``), e.g. from
    :func:`~taskqp.perception.fit_rigid_transform`; a camera point p becomes R p + t. ``mode``:
    ``"capsules"`` (one :class:`~taskqp.scene.Capsule` of ``radius`` m per skeleton edge, named
    ``f"{name}_{i}_{j}"``) or ``"cloud"`` (one :class:`~taskqp.scene.PointCloud` called ``name`` whose points
    are inflated by ``radius`` m). The obstacles are created and added to the scene by the first valid frame and
    afterwards only moved.

    Velocities (m/s) are finite differences over the stamps of consecutive accepted frames, per point:
    ``v_k = (p_k − p_(k−1)) / (t_k − t_(k−1))`` (0 at the first frame). A capsule moves with its axis midpoint
    (the mean of its two joints' velocities); its length is the bone length of the first frame (a capsule's
    length is fixed in the collision model). A cloud gets one velocity per point when consecutive frames have
    the same number of points (points in correspondence), else the centroid's velocity for every point.
    ``gap_factor`` (nominal periods) flags dropped frames; ``max_gap`` (s) is the longest gap over which a
    velocity is still estimated. See the module docstring for how bad data is handled.
    """

    def __init__(self, camera_to_base: pin.SE3 | np.ndarray | tuple[np.ndarray, np.ndarray], scene: Scene,
                 mode: str = "capsules", radius: float = 0.06,
                 skeleton_edges: Sequence[tuple[int, int]] = ARM_EDGES, name: str = "human",
                 max_gap: float = 0.5, gap_factor: float = 1.5) -> None:
        self._R, self._t = as_rotation_translation(camera_to_base)
        if not isinstance(scene, Scene):
            raise InvalidInputError(f"HumanTracker: scene must be a taskqp Scene, received {type(scene).__name__}")
        if mode not in ("capsules", "cloud"):
            raise InvalidInputError(f"HumanTracker.mode: expected 'capsules' or 'cloud', received {mode!r}")
        self.scene = scene
        self.mode = mode
        self.radius = positive(radius, "HumanTracker.radius", allow_zero=(mode == "cloud"))
        edges = [(int(i), int(j)) for i, j in skeleton_edges]
        if mode == "capsules" and (not edges or any(i < 0 or j < 0 or i == j for i, j in edges)):
            raise InvalidInputError(f"HumanTracker.skeleton_edges: expected pairs of distinct joint indices >= 0, "
                                    f"received {list(skeleton_edges)}")
        self.edges = edges
        self.name = name
        self.max_gap = positive(max_gap, "HumanTracker.max_gap")
        self.gap_factor = positive(gap_factor, "HumanTracker.gap_factor")
        if self.gap_factor <= 1.0:
            raise InvalidInputError(f"HumanTracker.gap_factor: must exceed 1 (periods), received {gap_factor}")
        self.obstacles: list[Obstacle] = []
        self.positions: np.ndarray | None = None   # (P, 3) m, base frame, of the last accepted frame
        self.velocities: np.ndarray | None = None  # (P, 3) m/s
        self.last_time: float | None = None        # s, stamp of the last accepted frame
        self.accepted = 0
        self.skipped = 0
        self._lengths: list[float] = []
        self._periods: deque[float] = deque(maxlen=15)

    # -- frames -----------------------------------------------------------------------------------------
    def to_base(self, points: ArrayLike) -> np.ndarray:
        """Camera-frame points (P, 3) m in the base frame (rows with NaN or inf become non-finite rows)."""
        with np.errstate(invalid="ignore", over="ignore"):
            return np.asarray(points, dtype=float) @ self._R.T + self._t

    def update(self, frame: HumanFrame) -> bool:
        """Apply one frame; True when it moved the obstacles, False when it was skipped (with a warning)."""
        if not isinstance(frame, HumanFrame):
            raise InvalidInputError(f"HumanTracker.update: expected a HumanFrame, received {type(frame).__name__}")
        if self.mode == "capsules" and frame.kind != "skeleton":
            raise InvalidInputError(f"HumanTracker {self.name!r}: mode 'capsules' needs skeleton frames, received "
                                    f"a {frame.kind!r} frame (use mode='cloud')")
        t = frame.t
        if not np.isfinite(t):
            return self._skip(StampOrderWarning, f"frame stamp {t} s is not finite: frame skipped")
        if self.last_time is not None and t <= self.last_time:
            what = "repeats" if t == self.last_time else "goes back in time from"
            return self._skip(StampOrderWarning, f"frame stamp {t:.6f} s {what} the last accepted stamp "
                                                 f"{self.last_time:.6f} s: frame skipped, obstacles held")
        points = self.to_base(frame.points)
        lost = ~np.all(np.isfinite(points), axis=1)
        if lost.all():
            return self._skip(InvalidPointWarning, f"frame at {t:.6f} s has no valid point: frame skipped")
        if self.mode == "capsules":
            needed = 1 + max(max(e) for e in self.edges)
            if points.shape[0] < needed:
                return self._skip(InvalidPointWarning, f"skeleton frame at {t:.6f} s has {points.shape[0]} joints, "
                                                       f"the edges need {needed}: frame skipped")
        same_size = self.positions is not None and self.positions.shape == points.shape
        if lost.any():
            if same_size:
                points[lost] = self.positions[lost]  # type: ignore[index]
                action = "held at their last position"
            elif self.mode == "cloud":
                points = points[~lost]
                same_size = self.positions is not None and self.positions.shape == points.shape
                action = "dropped"
            else:
                return self._skip(InvalidPointWarning, f"skeleton frame at {t:.6f} s lost joint(s) "
                                                       f"{np.flatnonzero(lost).tolist()} with no earlier position "
                                                       "to hold: frame skipped")
            warnings.warn(f"HumanTracker {self.name!r}: frame at {t:.6f} s: {int(lost.sum())} lost point(s) "
                          f"{np.flatnonzero(lost).tolist()[:10]} {action}", InvalidPointWarning, stacklevel=2)
        velocities = self._velocities(t, points, same_size)
        self._apply(points, velocities)
        self.positions, self.velocities, self.last_time = points, velocities, t
        self.accepted += 1
        return True

    def _velocities(self, t: float, points: np.ndarray, same_size: bool) -> np.ndarray:
        if self.last_time is None or self.positions is None:
            return np.zeros_like(points)
        dt = t - self.last_time
        nominal = float(np.median(self._periods)) if self._periods else None
        if dt > self.max_gap:
            warnings.warn(f"HumanTracker {self.name!r}: {dt:.3f} s since the last frame (> max_gap {self.max_gap} s): "
                          "velocity reset to 0", DroppedFrameWarning, stacklevel=3)
            return np.zeros_like(points)
        if nominal is not None and dt > self.gap_factor * nominal:
            warnings.warn(f"HumanTracker {self.name!r}: gap of {dt:.4f} s before the frame at {t:.6f} s (nominal "
                          f"period {nominal:.4f} s, about {round(dt / nominal) - 1} frame(s) dropped): velocity is "
                          "the mean over the gap", DroppedFrameWarning, stacklevel=3)
        else:
            self._periods.append(dt)
        if same_size:
            return (points - self.positions) / dt
        centroid_velocity = (points.mean(axis=0) - self.positions.mean(axis=0)) / dt
        return np.broadcast_to(centroid_velocity, points.shape).copy()

    def _skip(self, category: type[Warning], message: str) -> bool:
        self.skipped += 1
        warnings.warn(f"HumanTracker {self.name!r}: {message}", category, stacklevel=3)
        return False

    def _apply(self, points: np.ndarray, velocities: np.ndarray) -> None:
        if self.mode == "cloud":
            if not self.obstacles:
                self.obstacles = [self.scene.add(PointCloud(points, self.radius, name=self.name,
                                                            velocity=velocities))]
                return
            cloud = cast(PointCloud, self.obstacles[0])  # the cloud added above, first call
            cloud.points = points
            cloud.velocity = velocities
            return
        if not self.obstacles:
            for i, j in self.edges:
                capsule = Capsule.between(points[i], points[j], self.radius, name=f"{self.name}_{i}_{j}")
                self._lengths.append(capsule.length)
                self.obstacles.append(self.scene.add(capsule))
        for segment, (i, j) in zip(self.obstacles, self.edges, strict=True):
            a, b = points[i], points[j]
            axis = b - a
            if np.linalg.norm(axis) > 1e-9:
                segment.rotation = rotation_z_to(axis)
            segment.position = 0.5 * (a + b)
            segment.velocity = 0.5 * (velocities[i] + velocities[j])

    # -- queries ----------------------------------------------------------------------------------------
    def distance_to(self, point: ArrayLike) -> float:
        """Distance (m) from a base-frame point to the nearest human surface (inf before the first frame)."""
        p = as_vector(point, 3, "HumanTracker.distance_to point")
        best = np.inf
        for obstacle in self.obstacles:
            if isinstance(obstacle, PointCloud):
                d = float(np.min(np.linalg.norm(obstacle.points - p, axis=1))) - obstacle.radius
            else:
                a, b = obstacle.endpoints()  # type: ignore[attr-defined]
                ab = b - a
                s = float(np.clip(np.dot(p - a, ab) / max(float(np.dot(ab, ab)), 1e-300), 0.0, 1.0))
                d = float(np.linalg.norm(a + s * ab - p)) - obstacle.radius  # type: ignore[attr-defined]
            best = min(best, d)
        return best

    def follow(self, stream: Sequence[HumanFrame], clock: Scene | None = None) -> StreamPlayer:
        """A :class:`StreamPlayer` that feeds ``stream`` to this tracker (``clock``: read the time from a scene)."""
        return StreamPlayer(self, stream, clock)


class StreamPlayer:
    """Feeds a stream to a tracker as time advances: frame k is applied once the time reaches its stamp.

    Frames are taken in arrival (list) order, so an out-of-order or repeated stamp reaches the tracker right after
    its predecessor (and is rejected there); a frame with a non-finite stamp is passed on at once. Between frames
    the obstacles hold the last frame (sample and hold, as a 30 Hz camera does). Use the player as
    ``simulate(..., before_step=player)``: ``player(t, dt)`` advances to ``t`` (s), or to ``clock.time`` when a
    ``clock`` scene is given (``simulate`` sets the scene's time to the simulated time every step).
    """

    def __init__(self, tracker: HumanTracker, stream: Sequence[HumanFrame], clock: Scene | None = None) -> None:
        self.tracker = tracker
        self.stream = list(stream)
        self.clock = clock
        self.index = 0

    def advance_to(self, t: float) -> int:
        """Feed every pending frame stamped at or before ``t`` (s); returns how many were fed."""
        fed = 0
        while self.index < len(self.stream):
            frame = self.stream[self.index]
            if np.isfinite(frame.t) and frame.t > t:
                break
            self.tracker.update(frame)
            self.index += 1
            fed += 1
        return fed

    def __call__(self, t: float, dt: float) -> None:
        self.advance_to(self.clock.time if self.clock is not None else t)
