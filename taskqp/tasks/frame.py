"""FrameTask: the pose of a robot frame (position and orientation) follows a target pose (eq. 4, 12, 13)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from .._checks import ROTATION_TOLERANCE, Checked, as_matrix, as_vector, changed, frozen, rotation
from ..exceptions import InvalidInputError
from ._frame_kernel import frame_error
from ._row_kernels import frame_rows
from ._target_kernels import STORED, finite_copy, store_point, store_pose
from .base import AXES, Task, parse_axes

if TYPE_CHECKING:
    from ..state import State

_WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_ZERO_TWIST = np.zeros(6)
_ZERO_TWIST.flags.writeable = False
_NO_SINK = np.empty((6, 3))  # where store_pose's second copy goes when no fused step takes it
_NO_VELOCITY = np.zeros(6)  # never written (writable: the kernels are compiled for writable arrays)
_ALL_AXES = np.arange(6, dtype=np.int64)


class TargetSink:
    """Where ``FrameTask.set_target`` also writes the target it stores: ``block`` (6 x 3 floats: p_d (m), the
    rows of R_d, v_d (m/s) and ω_d (rad/s)) of a fused step's parameters (``solvers.fused.FusedRows``), which holds
    ``owner``'s parameters while ``version`` equals ``owner``'s parameter version."""

    __slots__ = ("block", "owner", "version")

    def __init__(self, block: np.ndarray, owner: FrameTask) -> None:
        self.block, self.owner, self.version = block, owner, -1


class _InRecord:
    """Stored for a target part that lives in the task's record (see _TargetPart); one instance, which copies and
    pickles keep (they refer to it by name)."""

    def __reduce__(self) -> str:
        return "_IN_RECORD"


_IN_RECORD = _InRecord()


class _TargetPart(Checked[Any]):
    """A FrameTask target attribute (position, rotation or velocity), validated on write like ``Checked``. The
    control loop's ``set_target`` writes all three into one private 6 x 3 record, in place while nothing has read
    it since (no allocation, no copy); a read hands out read-only views of the record, after which the next
    ``set_target`` writes a new one (views handed out never change)."""

    __slots__ = ()

    def __get__(self, instance: Any, owner: type) -> Any:
        if instance is None:
            return self
        value = instance.__dict__[self.name]
        if value is _IN_RECORD:
            instance._share_record()
            value = instance.__dict__[self.name]
        return value

    def __set__(self, instance: Any, value: Any) -> None:
        if instance.__dict__.get("_record_free") is instance:
            instance._share_record()  # the other two parts keep their values
        super().__set__(instance, value)


def _frame_name(task: FrameTask, value: object) -> str:
    if not isinstance(value, str):
        raise InvalidInputError(f"{task.name}.frame: expected a frame name (str), received {value!r}")
    return value


class FrameTask(Task):
    """Track a target pose of ``frame``: e = [p_d − p; log3(R_d R^T)] in world axes, J the frame Jacobian.

    ``axes`` selects rows among ``x y z rx ry rz`` (e.g. ``"xy"`` for a planar arm). ``gain`` K (1/s) is a
    scalar or one value per selected row; ``max_feedback`` caps ‖K e‖ (m/s|rad/s). Until a target is set the
    task holds the pose it first sees.
    """

    _allowed: tuple[str, ...] = AXES
    unit = "m|rad"

    def __init__(self, frame: str, gain: float | np.ndarray = 10.0, weight: float = 1.0,
                 axes: str | list[str] | None = None, name: str | None = None,
                 max_feedback: float | None = None) -> None:
        super().__init__(name or f"{type(self).__name__.replace('Task', '').lower()}:{frame}", gain, weight,
                         max_feedback)
        self.frame = frame
        self._rows = np.array([AXES.index(a) for a in self._allowed])[parse_axes(axes, self._allowed, self.name)]
        self._rows = np.ascontiguousarray(self._rows, dtype=np.int64)
        self._rows.flags.writeable = False
        self._all_rows = len(self._rows) == 6 and bool(np.all(self._rows == np.arange(6)))
        self._rotation_rows = bool((self._rows >= 3).any())
        self.target_position = None
        self.target_rotation = None
        self.target_velocity = np.zeros(6)  # [v (m/s); ω (rad/s)], world axes

    #: The tracked frame's name (resolved against the robot at every step: an unknown name raises there).
    frame = Checked(_frame_name)
    #: Target position p_d (m, world frame, read-only; None: the pose first seen).
    target_position = _TargetPart(lambda task, value: None if value is None else frozen(as_vector(
        value, 3, f"{task.name} target position")))
    #: Target rotation R_d (3 x 3 rotation matrix, world frame, read-only; None: the pose first seen).
    target_rotation = _TargetPart(lambda task, value: None if value is None else frozen(rotation(
        value, f"{task.name} target rotation")))
    #: Feed-forward velocity of the target [v (m/s); ω (rad/s)], world axes (6,), read-only; also accepts
    #: one value per selected axis or per axis of the task's kind.
    target_velocity = _TargetPart(lambda task, value: frozen(task._velocity_vector(value)))

    @property
    def dimension(self) -> int:
        return len(self._rows)

    def _stored(self, record: np.ndarray, free: bool, sink: TargetSink | None, version: int) -> None:
        """After a compiled store into ``record``: the task reads its target from it, one version later, and so
        does the fused step's parameter block ``sink`` when the store went into it too."""
        attributes = self.__dict__
        if not free:
            attributes["_record"], attributes["_record_free"] = record, self
            attributes["target_position"] = attributes["target_rotation"] = _IN_RECORD
            attributes["target_velocity"] = _IN_RECORD
        attributes["_version"] = version + 1
        if sink is not None:
            sink.version = version + 1

    def set_target(self, target: pin.SE3 | np.ndarray, velocity: np.ndarray | None = None) -> None:
        """Target pose (pinocchio.SE3 or 4 x 4), position (3,) in m, or rotation (3 x 3).

        ``velocity`` is the target's feed-forward velocity: [v (m/s); ω (rad/s)] or one value per axis.
        The rotation must be one (orthonormal, det = +1, to ``ROTATION_TOLERANCE``): InvalidInputError otherwise,
        and the target stays as it was.
        """
        attributes = self.__dict__
        if isinstance(target, pin.SE3) and (velocity is None or (type(velocity) is np.ndarray
                                                              and velocity.shape == (6,)
                                                              and velocity.dtype == np.float64)):
            # the control-loop path: pose and velocity checked and copied in one compiled call into the task's
            # record (in place while no view of it was handed out) and into the fused step's parameters when
            # they are current
            sink: TargetSink | None = attributes.get("_sink")
            version = attributes["_version"]
            push = sink is not None and sink.owner is self and sink.version == version
            free = attributes.get("_record_free") is self
            record = attributes["_record"] if free else np.empty((6, 3))
            code = store_pose(target.homogeneous, _ZERO_TWIST if velocity is None else velocity,
                              ROTATION_TOLERANCE, record, sink.block if push and sink is not None else _NO_SINK)
            if code == STORED:
                self._stored(record, free, sink if push else None, version)
                return
        if (type(target) is np.ndarray and target.shape == (3,) and target.dtype == np.float64
                and attributes.get("target_rotation") is not None
                and (velocity is None or (type(velocity) is np.ndarray and velocity.dtype == np.float64
                                          and (velocity.shape == (6,) or velocity.shape == self._rows.shape)))):
            # the control-loop path of a position target: into the record, in place while it is free
            sink = attributes.get("_sink")
            version = attributes["_version"]
            push = sink is not None and sink.owner is self and sink.version == version
            free = attributes.get("_record_free") is self
            if free:
                record = attributes["_record"]
            else:  # a new record holding the current rotation
                rotation_now = self.target_rotation
                record = np.empty((6, 3))
                record[1:4] = rotation_now
            if velocity is None:
                velocity, axes = _NO_VELOCITY, _ALL_AXES
            else:
                axes = _ALL_AXES if velocity.shape == (6,) else self._rows
            if store_point(target, velocity, axes, record, sink.block if push and sink is not None else _NO_SINK):
                self._stored(record, free, sink if push else None, version)
                return
        if attributes.get("_record_free") is self:
            self._share_record()
        velocity_vector = self._velocity_vector(velocity)  # raises on bad velocities
        if (type(target) is np.ndarray and target.shape == (3,) and target.dtype == np.float64):
            position = np.empty(3)
            if not finite_copy(target, position):
                position = as_vector(target, 3, f"{self.name} target position")  # raises
            position.setflags(write=False)
            attributes["target_position"] = position
            changed(self)
        elif isinstance(target, pin.SE3):  # checked here once, stored directly
            R = rotation(target.rotation, f"{self.name} target rotation")
            position = np.array(target.translation)
            if not math.isfinite(position.sum()):
                position = as_vector(position, 3, f"{self.name} target position")  # raises
            position.setflags(write=False)
            attributes["target_position"], attributes["target_rotation"] = position, frozen(R)
            changed(self)
        else:
            try:
                arr = np.asarray(target, dtype=float)
            except (TypeError, ValueError):
                arr = np.asarray(target, dtype=object)
            if arr.shape == (3, 3):
                self.target_rotation = arr
            elif arr.shape == (4, 4):
                M = as_matrix(arr, (4, 4), f"{self.name} target")
                R = rotation(M[:3, :3], f"{self.name} target rotation")
                self.target_position = M[:3, 3]
                self.target_rotation = R
            else:
                self.target_position = as_vector(arr, 3, f"{self.name} target position (or a 3 x 3 rotation, "
                                                         "a 4 x 4 pose or a pinocchio.SE3)")
        self.target_velocity = velocity_vector

    def set_target_from(self, state: State) -> None:
        """Take the frame's current pose as the target (zero feed-forward)."""
        self.set_target(state.frame_pose(self.frame))

    def _velocity_vector(self, velocity: np.ndarray | None) -> np.ndarray:
        if velocity is None:
            return np.zeros(6)
        if type(velocity) is np.ndarray and velocity.dtype == np.float64:  # the control-loop paths
            if velocity.shape == (6,):
                out = np.empty(6)
                if finite_copy(velocity, out):
                    return out
            elif velocity.shape == self._rows.shape:
                selected = np.empty(velocity.shape[0])
                if finite_copy(velocity, selected):
                    out = np.zeros(6)
                    out[self._rows] = selected
                    return out
        out = np.zeros(6)
        v = np.asarray(velocity, dtype=float)
        if v.shape == (len(self._rows),):
            out[self._rows] = as_vector(v, len(self._rows), f"{self.name} velocity")
        elif v.shape == (len(self._allowed),):
            out[[AXES.index(a) for a in self._allowed]] = as_vector(v, len(self._allowed), f"{self.name} velocity")
        else:
            out = as_vector(v, 6, f"{self.name} velocity (one value per selected axis, per axis of "
                                  f"{self._allowed}, or [v; ω])")
        return out

    def __copy__(self) -> FrameTask:
        """A shallow copy whose target never moves with this task's (the record is handed out first)."""
        if self.__dict__.get("_record_free") is self:
            self._share_record()
        clone = object.__new__(type(self))
        clone.__dict__.update(self.__dict__)
        return clone

    def _share_record(self) -> None:
        """Hand out the record's parts as read-only views (the next set_target writes a new record)."""
        attributes = self.__dict__
        record = attributes["_record"]
        record.setflags(write=False)
        attributes["target_position"], attributes["target_rotation"] = record[0], record[1:4]
        attributes["target_velocity"] = record.ravel()[12:]
        attributes["_record_free"] = None

    def attach_sink(self, sink: TargetSink) -> None:
        """Make ``set_target`` also write its target into ``sink`` (the fused step that holds this task; the last
        one attached gets the writes, the others read the target when the parameter version moves)."""
        self.__dict__["_sink"] = sink

    def _frame_id(self, state: State) -> int:
        """Index of ``frame`` in the state's robot, looked up every time (UnknownNameError when absent)."""
        return state.robot.frame_id(self.frame)

    def _ensure_target(self, state: State) -> pin.SE3:
        pose = state.data.oMf[self._frame_id(state)]
        if self.target_position is None:
            self.target_position = np.array(pose.translation)
        if self.target_rotation is None:
            self.target_rotation = np.array(pose.rotation)
        return pose

    def targets(self, state: State) -> tuple[np.ndarray, np.ndarray]:
        """(target position (3,) m, target rotation (3 x 3)) as float arrays; the current pose where unset."""
        if self.target_position is None or self.target_rotation is None:
            self._ensure_target(state)
        p, R = self.target_position, self.target_rotation  # checked when written
        assert p is not None and R is not None  # set from the current pose above
        return p, R

    def compute_error(self, state: State) -> np.ndarray:
        """eq. (12), eq. (13): [p_d − p (m); log3(R_d R^T) (rad)], world axes, selected rows (one compiled call)."""
        p, R = self.targets(state)
        error = np.empty(6)
        frame_error(state.frame_placements()[self._frame_id(state)], p, R, True, error)
        return error if self._all_rows else error[self._rows]

    def compute_jacobian(self, state: State) -> np.ndarray:
        """Rows of the world-aligned frame Jacobian (6 x nv)."""
        J = pin.getFrameJacobian(state.model, state.data, self._frame_id(state), _WORLD_ALIGNED)
        if J.ndim == 1:  # pinocchio returns a one-joint robot's Jacobian as a 6-vector
            J = J.reshape(6, 1)
        return J if self._all_rows else J[self._rows]

    def row_count(self, state: State) -> int:
        """One row per selected axis."""
        return len(self._rows)

    def write_rows(self, state: State, J_out: np.ndarray, v_out: np.ndarray, w_out: np.ndarray) -> None:
        """The rows in one compiled call (``_row_kernels.frame_rows``); a subclass that redefines the error,
        the Jacobian or the feed-forward gets the base class's rows from its own methods instead."""
        cls = type(self)
        if (cls.compute_error is not FrameTask.compute_error or cls.compute_jacobian is not FrameTask.compute_jacobian
                or cls.feedforward is not FrameTask.feedforward):
            Task.write_rows(self, state, J_out, v_out, w_out)
            return
        fid = self._frame_id(state)
        target, rotation = self.targets(state)
        J6 = pin.getFrameJacobian(state.model, state.data, fid, _WORLD_ALIGNED)
        if J6.ndim == 1:  # a one-joint robot
            J6 = J6.reshape(6, 1)
        m = self._rows.shape[0]
        error = np.empty(m)
        cap = math.inf if self.max_feedback is None else float(self.max_feedback)
        ff = self.target_velocity  # checked and stored as 6 floats when written
        frame_rows(J6, self._rows, state.frame_placements()[fid], target, rotation, self._rotation_rows, ff,
                   self.gain_rows(m), cap, float(self.weight), J_out, v_out, w_out, error)
        self.last_error = error

    def feedforward(self, state: State) -> np.ndarray:
        return self.target_velocity if self._all_rows else self.target_velocity[self._rows]

    def row_names(self, m: int) -> list[str]:
        return [f"{self.name}.{AXES[r]}" for r in self._rows]

    def position_error(self, state: State) -> float:
        """Norm of the selected position error, m."""
        e = self.compute_error(state)
        return float(np.linalg.norm(e[self._rows < 3]))
