"""Human sensor data: frames of 3-D points from a depth camera, streams of them, and their CSV/NPZ files.

In the paper's experiments (sections 4.5 and 5.3) a Kinect tracks the human's limbs; the tracked points,
calibrated to the robot base (:mod:`taskqp.perception.calibration`), are the obstacles the robot avoids. Here:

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
from collections.abc import Iterable
from pathlib import Path
from typing import Any, SupportsIndex

import numpy as np
from numpy.typing import ArrayLike

from ..exceptions import InvalidInputError, ShapeError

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
