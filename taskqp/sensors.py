"""A tracked human as obstacles: frames of 3-D points from a depth camera, files, tracker, synthetic arm.

In the paper's experiments (sections 4.5 and 5.3) a Kinect tracks the human's limbs; the tracked points,
calibrated to the robot base (:mod:`taskqp.calibration`), are the obstacles the robot avoids. Here:

- :class:`HumanFrame`: one camera frame, a time stamp ``t`` (s) and points ``(P, 3)`` (m, camera frame):
  skeleton joints (``kind="skeleton"``, a fixed joint order such as shoulder, elbow, wrist, hand) or a
  sparse depth cloud (``kind="cloud"``). A point the camera lost is a row of NaN.
- :class:`HumanStream`: a list of frames in arrival order, with :meth:`HumanStream.save` /
  :meth:`HumanStream.load` for CSV and NPZ files (formats below).
- :class:`HumanTracker`: turns each frame into obstacles of a :class:`~taskqp.scene.Scene` in the robot base
  frame (capsules between skeleton joints, or one :class:`~taskqp.scene.PointCloud`), updated in place (the
  same obstacle objects move), with velocities by finite differences over the stamps.
- :class:`StreamPlayer`: feeds a stream to a tracker as simulated time advances (``simulate(before_step=...)``).
- :func:`synthetic_human_arm`: a human arm (shoulder, elbow, wrist, hand) reaching along a path, as skeleton
  frames or a sparse cloud sampled on the arm, in a camera frame, with optional noise.

File formats (units: t in s, x y z in m, camera frame)
------------------------------------------------------
CSV (``.csv``): comment lines start with ``#``; then the header ``frame,t,kind,point_index,x,y,z`` and one row
per point: ``frame`` the index of the frame in the stream (0, 1, ...; it keeps duplicate and out-of-order stamps
apart), ``t`` its stamp, ``kind`` ``skeleton`` or ``cloud``, ``point_index`` the row of the point in its frame
(0 .. P−1), ``x, y, z`` the coordinates; a lost point is written ``nan``. Rows of one frame are contiguous.
Numbers are written with 17 significant digits, so a file read back gives the same floats.

NPZ (``.npz``, ``numpy.savez_compressed``, read without pickle): ``format`` = ``"taskqp-human-stream-1"``,
``t`` (F,) s, ``kind`` (F,) strings, ``offsets`` (F + 1,) int with frame k's points at
``points[offsets[k]:offsets[k + 1]]``, ``points`` (N, 3) m.

Robustness of the tracker
-------------------------
Every problem of the data is reported with a :class:`HumanStreamWarning` subclass and never produces a NaN
position or velocity: a stamp that is not finite, repeats or goes back in time → the frame is skipped
(:class:`StampOrderWarning`), the obstacles stay where they are; a lost point → its last position is held
(velocity 0) or, in a cloud, the point is dropped when there is no last position (:class:`InvalidPointWarning`);
a frame without any valid point → skipped; a gap in the stamps longer than ``gap_factor`` nominal periods
(dropped frames) → :class:`DroppedFrameWarning`, the velocity is the mean velocity over the gap, and it is reset
to 0 when the gap exceeds ``max_gap`` s (too old to extrapolate from).
"""

from __future__ import annotations

import csv
import io
import warnings
from collections import deque
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, SupportsIndex

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ._checks import as_vector, positive
from .calibration import as_rotation_translation
from .exceptions import InvalidInputError, ShapeError
from .scene import Capsule, Obstacle, PointCloud, Scene, rotation_z_to

__all__ = [
    "ARM_EDGES",
    "ARM_JOINTS",
    "KINDS",
    "DroppedFrameWarning",
    "HumanFrame",
    "HumanStream",
    "HumanStreamWarning",
    "HumanTracker",
    "InvalidPointWarning",
    "StampOrderWarning",
    "StreamPlayer",
    "arm_skeleton",
    "look_at",
    "synthetic_human_arm",
]

KINDS = ("skeleton", "cloud")
#: Joint order of the synthetic arm's skeleton frames.
ARM_JOINTS = ("shoulder", "elbow", "wrist", "hand")
#: Skeleton edges of the arm: upper arm, forearm, hand (indices into ``ARM_JOINTS``).
ARM_EDGES: tuple[tuple[int, int], ...] = ((0, 1), (1, 2), (2, 3))
NPZ_FORMAT = "taskqp-human-stream-1"
_CSV_HEADER = ["frame", "t", "kind", "point_index", "x", "y", "z"]


class HumanStreamWarning(UserWarning):
    """Base class of the warnings about sensor data (the data was repaired or skipped, not trusted)."""


class StampOrderWarning(HumanStreamWarning):
    """A frame's stamp is not finite, repeats, or goes back in time: the frame is skipped."""


class DroppedFrameWarning(HumanStreamWarning):
    """The stamps show a gap (frames dropped): the velocity is the mean over the gap, or 0 past ``max_gap``."""


class InvalidPointWarning(HumanStreamWarning):
    """A point is NaN/inf (lost by the camera) or a frame has too few points: held, dropped or skipped."""


# --------------------------------------------------------------------------- frames and streams
class HumanFrame:
    """One camera frame: stamp ``t`` (s), ``points`` (P, 3) m in the camera frame (NaN rows = lost points),
    ``kind`` ``"skeleton"`` (joints in a fixed order) or ``"cloud"`` (depth points)."""

    __slots__ = ("kind", "points", "t")

    def __init__(self, t: float, points: ArrayLike, kind: str = "skeleton") -> None:
        try:
            self.t = float(t)
        except (TypeError, ValueError):
            raise InvalidInputError(f"HumanFrame.t: expected a time stamp in s, received {t!r}") from None
        try:
            pts = np.array(points, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(f"HumanFrame.points: cannot be read as numbers ({exc})") from None
        if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] == 0:
            raise ShapeError("HumanFrame.points (at least one 3-D point, m)", "(P >= 1, 3)", pts.shape)
        if kind not in KINDS:
            raise InvalidInputError(f"HumanFrame.kind: expected one of {', '.join(KINDS)}, received {kind!r}")
        pts.flags.writeable = False
        self.points = pts
        self.kind = kind

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, HumanFrame):
            return NotImplemented
        same_t = self.t == other.t or (np.isnan(self.t) and np.isnan(other.t))
        return (same_t and self.kind == other.kind and self.points.shape == other.points.shape
                and bool(np.array_equal(self.points, other.points, equal_nan=True)))

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"HumanFrame(t={self.t:.4f} s, {self.points.shape[0]} {self.kind} points)"


class HumanStream(list):
    """Frames in arrival order (a ``list`` of :class:`HumanFrame`), saved to and loaded from CSV or NPZ."""

    def __init__(self, frames: Iterable[HumanFrame] = ()) -> None:
        frames = list(frames)
        for k, frame in enumerate(frames):
            if not isinstance(frame, HumanFrame):
                raise InvalidInputError(f"HumanStream: item {k} is a {type(frame).__name__}, not a HumanFrame")
        super().__init__(frames)

    def __getitem__(self, index: SupportsIndex | slice) -> Any:
        """A frame, or a HumanStream for a slice."""
        item = super().__getitem__(index)
        return HumanStream(item) if isinstance(index, slice) else item

    def __add__(self, other: Iterable[HumanFrame]) -> HumanStream:  # type: ignore[override]
        return HumanStream([*self, *other])

    @property
    def times(self) -> np.ndarray:
        """Stamps of the frames (F,), s, in arrival order."""
        return np.array([f.t for f in self], dtype=float)

    @property
    def period(self) -> float:
        """Nominal frame period, s: the median of the positive stamp increments (nan for < 2 frames)."""
        dt = np.diff(self.times)
        dt = dt[np.isfinite(dt) & (dt > 0)]
        return float(np.median(dt)) if dt.size else float("nan")

    # -- files ----------------------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write the stream as CSV (``.csv``) or NPZ (``.npz``), see the module docstring; returns the path."""
        path = Path(path)
        suffix = _suffix(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        if suffix == ".npz":
            counts = [f.points.shape[0] for f in self]
            offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
            points = np.concatenate([f.points for f in self]) if self else np.zeros((0, 3))
            kinds = np.array([f.kind for f in self], dtype="<U8")
            with path.open("wb") as fh:
                np.savez_compressed(fh, format=np.array(NPZ_FORMAT), t=self.times, kind=kinds, offsets=offsets,
                                    points=points)
            return path
        with path.open("w", newline="") as fh:
            fh.write("# taskqp human stream: one row per point; t in s, x y z in m (camera frame); nan = lost point\n")
            writer = csv.writer(fh)
            writer.writerow(_CSV_HEADER)
            for k, frame in enumerate(self):
                for i, p in enumerate(frame.points):
                    writer.writerow([k, _num(frame.t), frame.kind, i, _num(p[0]), _num(p[1]), _num(p[2])])
        return path

    @classmethod
    def load(cls, path: str | Path) -> HumanStream:
        """Read a stream written by :meth:`save` (or by any tool that follows the formats of the module)."""
        path = Path(path)
        suffix = _suffix(path)
        if not path.is_file():
            raise InvalidInputError(f"HumanStream.load: no file {path}")
        if suffix == ".npz":
            return cls._load_npz(path)
        return cls._load_csv(path)

    @classmethod
    def _load_npz(cls, path: Path) -> HumanStream:
        try:
            with np.load(path, allow_pickle=False) as data:
                missing = [k for k in ("t", "kind", "offsets", "points") if k not in data]
                if missing:
                    raise InvalidInputError(f"HumanStream.load: {path} lacks the array(s) {', '.join(missing)} "
                                            f"(format {NPZ_FORMAT})")
                if "format" in data and str(data["format"]) != NPZ_FORMAT:
                    raise InvalidInputError(f"HumanStream.load: {path} has format {data['format']}, expected "
                                            f"{NPZ_FORMAT}")
                t, kinds = data["t"], data["kind"]
                offsets, points = data["offsets"].astype(int), data["points"]
        except (OSError, ValueError) as exc:
            raise InvalidInputError(f"HumanStream.load: cannot read {path} as NPZ ({exc})") from None
        if offsets.shape != (len(t) + 1,) or len(kinds) != len(t) or points.ndim != 2 or points.shape[1] != 3 \
                or (len(t) and (offsets[0] != 0 or offsets[-1] != len(points) or np.any(np.diff(offsets) < 1))):
            raise InvalidInputError(f"HumanStream.load: {path}: inconsistent arrays (t {t.shape}, kind "
                                    f"{kinds.shape}, offsets {offsets.shape}, points {points.shape})")
        return cls(HumanFrame(float(t[k]), points[offsets[k]:offsets[k + 1]], str(kinds[k])) for k in range(len(t)))

    @classmethod
    def _load_csv(cls, path: Path) -> HumanStream:
        text = path.read_text()
        lines = [line for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")]
        if not lines:
            return cls()
        reader = csv.reader(io.StringIO("\n".join(lines)))
        header = [h.strip() for h in next(reader)]
        if header != _CSV_HEADER:
            raise InvalidInputError(f"HumanStream.load: {path}: expected the header {','.join(_CSV_HEADER)}, "
                                    f"received {','.join(header)}")
        frames: list[HumanFrame] = []
        current: int | None = None
        rows: list[list[float]] = []
        stamp, kind = 0.0, "skeleton"
        for line_no, row in enumerate(reader, start=2):
            try:
                k, t, knd, i = int(row[0]), float(row[1]), row[2].strip(), int(row[3])
                xyz = [float(v) for v in row[4:7]]
            except (ValueError, IndexError):
                raise InvalidInputError(f"HumanStream.load: {path}, data line {line_no}: cannot read {row}") from None
            if len(xyz) != 3:
                raise InvalidInputError(f"HumanStream.load: {path}, data line {line_no}: expected x, y, z")
            if k != current:
                if current is not None:
                    frames.append(HumanFrame(stamp, rows, kind))
                if current is not None and k != current + 1:
                    raise InvalidInputError(f"HumanStream.load: {path}, data line {line_no}: frame {k} follows "
                                            f"frame {current} (frames must be numbered 0, 1, ... in order)")
                current, rows, stamp, kind = k, [], t, knd
            if i != len(rows):
                raise InvalidInputError(f"HumanStream.load: {path}, data line {line_no}: point_index {i}, expected "
                                        f"{len(rows)} (points of a frame are numbered 0, 1, ... in order)")
            rows.append(xyz)
        if current is not None:
            frames.append(HumanFrame(stamp, rows, kind))
        return cls(frames)


def _suffix(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".npz"):
        raise InvalidInputError(f"human stream file {path}: expected a .csv or .npz file")
    return suffix


def _num(x: float) -> str:
    return "nan" if np.isnan(x) else repr(float(x)) if np.isfinite(x) else ("inf" if x > 0 else "-inf")


# --------------------------------------------------------------------------- tracker
class HumanTracker:
    """Frames → obstacles in the robot base frame, updated in place in ``scene``.

    ``camera_to_base``: the camera pose in the base frame (``pin.SE3``, 4 x 4 or ``(R, t)``), e.g. from
    :func:`~taskqp.calibration.fit_rigid_transform`; a camera point p becomes R p + t. ``mode``:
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
            cloud: PointCloud = self.obstacles[0]  # type: ignore[assignment]
            cloud.points = points
            cloud.velocity = velocities
            return
        if not self.obstacles:
            for i, j in self.edges:
                capsule = Capsule.between(points[i], points[j], self.radius, name=f"{self.name}_{i}_{j}")
                self._lengths.append(capsule.length)
                self.obstacles.append(self.scene.add(capsule))
        for capsule, (i, j) in zip(self.obstacles, self.edges, strict=True):
            a, b = points[i], points[j]
            axis = b - a
            if np.linalg.norm(axis) > 1e-9:
                capsule.rotation = rotation_z_to(axis)
            capsule.position = 0.5 * (a + b)
            capsule.velocity = 0.5 * (velocities[i] + velocities[j])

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


# --------------------------------------------------------------------------- synthetic human arm
def look_at(eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)) -> pin.SE3:
    """Pose (camera → base) of a camera at ``eye`` (m) looking at ``target`` (m): optical axis +z, image x to the
    right and y down (the usual depth-camera convention)."""
    eye = as_vector(eye, 3, "look_at eye")
    z = as_vector(target, 3, "look_at target") - eye
    if np.linalg.norm(z) < 1e-9:
        raise InvalidInputError("look_at: eye and target coincide")
    z /= np.linalg.norm(z)
    x = np.cross(z, as_vector(up, 3, "look_at up"))
    if np.linalg.norm(x) < 1e-9:
        raise InvalidInputError("look_at: the viewing direction is parallel to 'up'")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return pin.SE3(np.column_stack([x, y, z]), eye)


def _min_jerk(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def _unit(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 1e-12 else fallback


def _perpendicular_unit(axis: np.ndarray, hint: np.ndarray) -> np.ndarray:
    """Unit vector perpendicular to ``axis`` closest to ``hint`` (deterministic when they are parallel)."""
    a = _unit(axis, np.array([0.0, 0.0, 1.0]))
    for h in (hint, np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0])):
        p = h - np.dot(h, a) * a
        if np.linalg.norm(p) > 1e-6:
            return p / np.linalg.norm(p)
    return np.array([0.0, 1.0, 0.0])  # pragma: no cover


def arm_skeleton(shoulder: np.ndarray, wrist: np.ndarray, lengths: Sequence[float], elbow_pole: np.ndarray
                 ) -> np.ndarray:
    """Shoulder, elbow, wrist, hand (4, 3) m of a two-link arm whose wrist is put at ``wrist`` (clamped to the
    reachable shell), the elbow bent towards ``elbow_pole``, the hand ``lengths[2]`` beyond the wrist along
    the forearm."""
    upper, fore, hand = (float(v) for v in lengths)
    d = wrist - shoulder
    dist = float(np.linalg.norm(d))
    u = _unit(d, np.array([1.0, 0.0, 0.0]))
    dist = float(np.clip(dist, abs(upper - fore) + 1e-6, upper + fore - 1e-6))
    w = shoulder + dist * u
    cos_a = (upper ** 2 + dist ** 2 - fore ** 2) / (2.0 * upper * dist)
    cos_a = float(np.clip(cos_a, -1.0, 1.0))
    pole = _perpendicular_unit(u, elbow_pole)
    elbow = shoulder + upper * (cos_a * u + np.sqrt(1.0 - cos_a ** 2) * pole)
    tip = w + hand * _unit(w - elbow, u)
    return np.vstack([shoulder, elbow, w, tip])


def synthetic_human_arm(keyframes: Sequence[tuple[float, ArrayLike]], shoulder: ArrayLike,
                        camera_to_base: pin.SE3 | np.ndarray | tuple[np.ndarray, np.ndarray] | None = None,
                        rate: float = 30.0, kind: str = "skeleton", noise: float = 0.0,
                        lengths: Sequence[float] = (0.30, 0.27, 0.08), elbow_pole: ArrayLike = (0.0, 0.0, -1.0),
                        n_cloud: int = 48, cloud_surface: float = 0.04, duration: float | None = None,
                        seed: int = 0) -> HumanStream:
    """A human arm reaching along a path, as camera frames stamped at ``rate`` Hz from t = 0.

    ``keyframes``: ``[(t_k (s), wrist position (3,) m, base frame), ...]`` with increasing t_k; between two
    keyframes the wrist moves on a straight line with a minimum-jerk profile (at rest at every keyframe; two
    equal positions hold still). ``shoulder`` (m, base frame) is fixed; ``lengths`` = upper arm, forearm, hand
    (m); the elbow bends towards ``elbow_pole``. ``kind="skeleton"``: 4 points per frame (shoulder, elbow,
    wrist, hand, see ``ARM_JOINTS``); ``kind="cloud"``: ``n_cloud`` points on the arm's surface at
    ``cloud_surface`` m from the bones, at fixed places on the arm (point i is the same skin point in every
    frame). Points are expressed in the camera frame of ``camera_to_base`` (camera → base; identity by default)
    plus Gaussian ``noise`` (m, standard deviation per coordinate). ``duration`` (s) defaults to the last
    keyframe's time.
    """
    if kind not in KINDS:
        raise InvalidInputError(f"synthetic_human_arm: kind must be one of {', '.join(KINDS)}, received {kind!r}")
    if len(keyframes) < 1:
        raise InvalidInputError("synthetic_human_arm: give at least one keyframe (t, wrist position)")
    times = np.array([float(k[0]) for k in keyframes])
    wrists = np.array([as_vector(k[1], 3, f"synthetic_human_arm keyframe {i} position")
                       for i, k in enumerate(keyframes)])
    if not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
        raise InvalidInputError(f"synthetic_human_arm: keyframe times must be finite and increasing, received {times}")
    S = as_vector(shoulder, 3, "synthetic_human_arm shoulder")
    pole = as_vector(elbow_pole, 3, "synthetic_human_arm elbow_pole")
    lengths = as_vector(lengths, 3, "synthetic_human_arm lengths (upper arm, forearm, hand)")
    if np.any(lengths <= 0):
        raise InvalidInputError(f"synthetic_human_arm: lengths must be > 0 m, received {lengths}")
    rate = positive(rate, "synthetic_human_arm rate")
    noise = positive(noise, "synthetic_human_arm noise", allow_zero=True)
    R, t_cam = (np.eye(3), np.zeros(3)) if camera_to_base is None else as_rotation_translation(camera_to_base)
    end = times[-1] if duration is None else positive(duration, "synthetic_human_arm duration")
    rng = np.random.default_rng(seed)
    if kind == "cloud":
        if int(n_cloud) < 1:
            raise InvalidInputError(f"synthetic_human_arm: n_cloud must be >= 1, received {n_cloud}")
        share = np.maximum(1, np.round(int(n_cloud) * lengths / lengths.sum()).astype(int))
        share[np.argmax(share)] += int(n_cloud) - share.sum()
        bone = np.repeat(np.arange(3), share)
        along = rng.uniform(0.0, 1.0, bone.size)
        around = rng.uniform(0.0, 2.0 * np.pi, bone.size)
    frames = []
    for k in range(int(np.floor(end * rate + 1e-9)) + 1):
        t = k / rate
        wrist = _wrist_at(t, times, wrists)
        joints = arm_skeleton(S, wrist, lengths, pole)
        if kind == "skeleton":
            pts = joints
        else:
            pts = np.empty((bone.size, 3))
            for b in range(3):
                sel = bone == b
                a, c = joints[b], joints[b + 1]
                e1 = _perpendicular_unit(c - a, pole)
                e2 = np.cross(_unit(c - a, np.array([0.0, 0.0, 1.0])), e1)
                pts[sel] = (a + along[sel, None] * (c - a)
                            + cloud_surface * (np.cos(around[sel, None]) * e1 + np.sin(around[sel, None]) * e2))
        cam = (pts - t_cam) @ R  # R^T (p − t), row-wise
        if noise > 0:
            cam = cam + rng.normal(0.0, noise, cam.shape)
        frames.append(HumanFrame(t, cam, kind))
    return HumanStream(frames)


def _wrist_at(t: float, times: np.ndarray, wrists: np.ndarray) -> np.ndarray:
    if t <= times[0]:
        return wrists[0].copy()
    if t >= times[-1]:
        return wrists[-1].copy()
    k = int(np.searchsorted(times, t, side="right")) - 1
    s = _min_jerk((t - times[k]) / (times[k + 1] - times[k]))
    return wrists[k] + s * (wrists[k + 1] - wrists[k])

