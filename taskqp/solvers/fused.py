"""The packed arrays of the fused step (``_fused_kernels.fused_wqp``) for one robot, stack and constraint set,
shared by ``tq.Controller`` and ``tq.solve``'s problem object.

``FusedRows`` lays out the kernel's three packed arrays (ints, parameters, work) once, and before every step
copies the tasks' and constraints' current parameters into them (``refresh``: read every step, so no parameter
change can go stale). The kernel then writes every task's rows and the joint bounds from pinocchio's joint
kinematics (``oMi`` rows and ``data.J``) and, for "wqp", solves the QP: the same arithmetic as the tasks'
``write_rows`` and the constraints' ``write_rows`` (the kernel calls the same row and bound kernels).

What it fuses: tasks FrameTask / PositionTask / OrientationTask, PostureTask and JointTask (their own row methods,
not a subclass's), constraints JointLimits and VelocityLimits, a robot with nq = nv (``unfusable_reason``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, cast

import numpy as np
import pinocchio as pin

from ..constraints.base import Constraint, StepContext
from ..constraints.joint_limits import JointLimits
from ..constraints.velocity_limits import VelocityLimits
from ..tasks.base import Task
from ..tasks.frame import FrameTask
from ..tasks.joint import JointTask
from ..tasks.posture import PostureTask
from . import _fused_kernels as fk

_FRAME_METHODS = ("compute_error", "compute_jacobian", "feedforward", "write_rows", "row_count", "targets")
_SELECTION_METHODS = ("compute_error", "compute_jacobian", "feedforward", "write_rows", "row_count")


def unfusable_reason(robot: Any, tasks: Sequence[Task], constraints: Sequence[Constraint]) -> str | None:
    """Why this robot, task list and constraint set cannot run in the fused kernel (None: they can)."""
    if robot.nq != robot.nv:
        return f"the robot has nq = {robot.nq} != nv = {robot.nv}"
    if robot.nv < 2:  # pinocchio hands back a one-joint robot's Jacobians as 6-vectors
        return "the robot has a single joint"
    base: type[Task]
    methods: tuple[str, ...]
    for task in tasks:
        if isinstance(task, FrameTask):
            base, methods = FrameTask, _FRAME_METHODS
        elif isinstance(task, PostureTask):
            base, methods = PostureTask, _SELECTION_METHODS
        elif isinstance(task, JointTask):
            base, methods = JointTask, _SELECTION_METHODS
        else:
            return f"task {task.name!r} ({type(task).__name__}) has no fused kernel"
        changed = [m for m in methods if getattr(type(task), m) is not getattr(base, m)]
        if changed:
            return f"task {task.name!r} redefines {changed}"
    for c in constraints:
        if isinstance(c, JointLimits):
            changed = [m for m in ("write_rows", "_accelerations") if getattr(type(c), m) is not
                       getattr(JointLimits, m)]
        elif isinstance(c, VelocityLimits):
            changed = [m for m in ("write_rows", "_limit") if getattr(type(c), m) is not getattr(VelocityLimits, m)]
        else:
            return f"constraint {type(c).__name__} has no fused kernel"
        if changed:
            return f"constraint {type(c).__name__} redefines {changed}"
    return None


class _BoundsInput:
    """What JointLimits and VelocityLimits read of a State (``q`` and ``robot``): their bounds at a kept q."""

    __slots__ = ("q", "robot")

    def __init__(self, robot: Any, q: np.ndarray) -> None:
        self.robot, self.q = robot, q


def bound_steps(robot: Any, constraints: Sequence[Constraint], q: np.ndarray, dt: float, kinds: Sequence[str]
                ) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(kind, lb, ub) after each fusable constraint at q, in order: what ``problem.bound_names`` reads to name
    the binding bounds of a fused step (computed when ``Solution.active`` is read)."""
    source, context = _BoundsInput(robot, q), StepContext(dt, None)
    lo, hi = np.full(q.shape[0], -np.inf), np.full(q.shape[0], np.inf)
    steps = []
    for c, kind in zip(constraints, kinds, strict=True):
        c.write_rows(source, context, lo, hi)  # type: ignore[arg-type]  # the limits read .q and .robot only
        steps.append((kind, lo.copy(), hi.copy()))
    return steps


class FusedRows:
    """The fused kernel's packed arrays for ``tasks`` (level order) and ``constraints`` of ``robot``.

    After :meth:`run`, the views ``Jr``, ``vel``, ``w``, ``err`` (rows of task i: ``task_starts[i]:
    task_starts[i+1]``), ``lb``, ``ub`` and ``x`` hold the step's rows, bounds and (``solve``) q̇.
    """

    def __init__(self, robot: Any, tasks: Sequence[Task], constraints: Sequence[Constraint]) -> None:
        self.robot = robot
        self.tasks = list(tasks)
        self.constraints = list(constraints)
        nv = robot.nv
        sizes = [len(t._rows) if isinstance(t, FrameTask) else (nv if isinstance(t, PostureTask)
                                                                  else len(cast(JointTask, t).joints))
                 for t in self.tasks]
        starts = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        M, T = int(starts[-1]), len(self.tasks)
        frames = [t for t in self.tasks if isinstance(t, FrameTask)]
        F, C = len(frames), len(self.constraints)
        shapes = fk.block_shapes(T, M, F, C, nv)
        header = np.zeros(fk.HEADER, dtype=np.int64)
        header[:4] = T, M, F, C
        views: dict[str, np.ndarray] = {}
        packed = []
        slot = 4
        for names, dtype in ((fk.INT_BLOCKS, np.int64), (fk.FLOAT_BLOCKS, float), (fk.WORK_BLOCKS, float)):
            offset = fk.HEADER if dtype is np.int64 else 0
            for name in names:
                header[slot] = offset
                offset += int(np.prod(shapes[name]))
                slot += 1
            array = np.zeros(offset, dtype=dtype)
            for i, name in enumerate(names):
                o = int(header[slot - len(names) + i])
                views[name] = array[o:o + int(np.prod(shapes[name]))].reshape(shapes[name])
            packed.append(array)
        packed[0][:fk.HEADER] = header
        self._block_offsets = {name: int(header[4 + len(fk.INT_BLOCKS) + i]) for i, name in enumerate(fk.FLOAT_BLOCKS)}
        self._ints, self._floats, self._work = packed
        v = views
        self.task_starts = starts
        self._kind, self._index, self._axis = v["task_kind"], v["task_index"], v["row_axis"]
        v["task_r0"][:] = starts[:-1]
        v["task_r1"][:] = starts[1:]
        self._frame_joint, self._frame_local, self._frame_support = (v["frame_joint"], v["frame_local"],
                                                                      v["frame_support"])
        self._frame_names: list[str | None] = [None] * F
        self._joint_names: list[tuple[str, ...] | None] = [None] * T
        self._gain_source: list[np.ndarray | None] = [None] * T
        k = 0
        for i, t in enumerate(self.tasks):
            r0, r1 = starts[i], starts[i + 1]
            if isinstance(t, FrameTask):
                self._kind[i], self._index[i] = fk.KIND_FRAME, k
                self._axis[r0:r1] = t._rows
                v["frame_needs_rotation"][k] = bool((t._rows >= 3).any())
                k += 1
            else:
                self._kind[i] = fk.KIND_SELECTION
                if isinstance(t, PostureTask):
                    self._axis[r0:r1] = np.arange(nv)
        self._weight, self._cap = v["task_weight"], v["task_cap"]
        self._gain = v["row_gain"]
        self._ff = v["row_ff"]
        v["con_kind"][:] = [fk.CON_JOINT_LIMITS if isinstance(c, JointLimits) else fk.CON_VELOCITY_LIMITS
                            for c in self.constraints]
        self._con_scalar, self._con_vector = v["con_scalar"], v["con_vector"]
        v["q_min"][:] = robot.q_min
        v["q_max"][:] = robot.q_max
        self._limits_version = robot.version
        self._q_min, self._q_max = v["q_min"], v["q_max"]
        self.Jr, self.vel, self.w, self.err = v["Jr"], v["vel"], v["w"], v["err"]
        self.lb, self.ub, self.x = v["lb"], v["ub"], v["x"]
        self._plan()

    def span(self, task: Task) -> slice:
        """The rows of ``task``."""
        i = self.tasks.index(task)
        return slice(int(self.task_starts[i]), int(self.task_starts[i + 1]))

    def non_finite_tasks(self) -> list[str]:
        """Names of the tasks whose rows hold NaN or inf after :meth:`run`."""
        return [t.name for t in self.tasks if not math.isfinite(float(self.vel[self.span(t)].sum()
                                                                      + self.Jr[self.span(t)].sum()))]

    def run(self, q: np.ndarray, oMi: np.ndarray, Jw: np.ndarray, dt: float, lam2: float, solve: bool) -> int:
        """The fused kernel on q and the joint kinematics (``oMi`` rows, ``data.J``): a ``_fused_kernels`` code."""
        return fk.fused_wqp(q, oMi, Jw, self._ints, self._floats, self._work, dt, lam2, solve)

    def store_errors(self) -> None:
        """Each task's ``last_error`` from the step's rows (as its ``write_rows`` sets it)."""
        starts, err = self.task_starts, self.err
        for i, task in enumerate(self.tasks):
            task.last_error = err[starts[i]:starts[i + 1]].copy()

    # -- per-step parameters -------------------------------------------------------------------------------------
    def _resolve_frame(self, k: int, task: FrameTask) -> None:
        model, nv = self.robot.model, self.robot.nv
        frame = model.frames[self.robot.frame_id(task.frame)]  # UnknownNameError lists the frames
        joint = frame.parentJoint
        self._frame_joint[k] = joint
        self._frame_local[k, :9] = frame.placement.rotation.ravel(order="F")
        self._frame_local[k, 9:] = frame.placement.translation
        support = np.zeros(nv, dtype=np.bool_)
        for j in model.supports[joint]:
            if j > 0:
                support[model.idx_vs[j]:model.idx_vs[j] + model.nvs[j]] = True
        self._frame_support[k] = support
        self._frame_names[k] = task.frame

    def _plan(self) -> None:
        """Per task, the views of the packed arrays its parameters go to (Python ints and views: cheap per step)."""
        starts, nv = self.task_starts, self.robot.nv
        self._frame_plan: list[tuple[int, FrameTask]] = []
        self._selection_plan: list[tuple[int, Any, int, np.ndarray]] = []
        self._common_plan: list[tuple[int, Task, int, np.ndarray]] = []
        self._scalars: list[tuple[Any, Any]] = [(None, None)] * len(self.tasks)
        for i, task in enumerate(self.tasks):
            r0, r1 = int(starts[i]), int(starts[i + 1])
            self._common_plan.append((i, task, r1 - r0, self._gain[r0:r1]))
            zeros = np.zeros(r1 - r0)
            zeros.flags.writeable = False
            if isinstance(task, FrameTask):
                self._frame_plan.append((int(self._index[i]), task))
                self._selection_plan.append((0, task, r1 - r0, zeros))
            elif isinstance(task, PostureTask):
                self._selection_plan.append((1, task, r1 - r0, zeros))
            else:
                self._selection_plan.append((2 + i, (task, r0, r1), r1 - r0, zeros))
        # frame_position … row_ff are adjacent blocks (FLOAT_BLOCKS order): one view over them
        o0, o1 = self._block_offsets["frame_position"], self._block_offsets["row_ff"] + self._ff.shape[0]
        self._step_block = self._floats[o0:o1]
        self._con_source: list[np.ndarray | None] = [None] * len(self.constraints)
        self._con_plan = [(c, con, isinstance(con, JointLimits), self._con_vector[c])
                          for c, con in enumerate(self.constraints)]
        self._nv = nv

    def refresh(self, q: np.ndarray, model: Any, data: Any) -> str | None:
        """Copy the tasks' and constraints' current parameters into the kernel's arrays (read every step, so no
        change can go stale); a reason string when one is not in its canonical form (the step then goes to the
        general path). The targets and feed-forward velocities go in one copy (``np.concatenate`` into adjacent
        blocks). An unset frame target becomes the frame's pose at q (``model``, ``data``), as FrameTask does."""
        robot = self.robot
        if robot.version != self._limits_version:
            self._q_min[:] = robot.q_min
            self._q_max[:] = robot.q_max
            self._limits_version = robot.version
        weight, cap, sources, scalars = self._weight, self._cap, self._gain_source, self._scalars
        for i, task, m, gain_view in self._common_plan:
            w, c = task.weight, task.max_feedback
            if w != scalars[i][0] or c != scalars[i][1]:  # floats: comparing values is exact
                weight[i] = w
                cap[i] = math.inf if c is None else c
                scalars[i] = (w, c)
            gain = task.gain_rows(m)  # read-only and cached by the task: the same object means the same values
            if gain is not sources[i]:
                gain_view[:] = gain
                sources[i] = gain
        positions, rotations, velocities = [], [], []
        for k, task in self._frame_plan:
            if task.frame != self._frame_names[k]:
                self._resolve_frame(k, task)
            p, R, v = task.target_position, task.target_rotation, task.target_velocity
            if p is None or R is None:
                self._hold_pose(task, q, model, data)
                p, R = task.target_position, task.target_rotation
            if not (type(p) is np.ndarray and p.shape == (3,) and type(R) is np.ndarray and R.shape == (3, 3)
                    and type(v) is np.ndarray and v.shape == (6,)):
                return f"task {task.name!r}: a target not in array form"
            positions.append(p)
            rotations.append(R.ravel())
            velocities.append(v)
        targets, feedforwards = [], []
        for kind, task, m, zeros in self._selection_plan:
            if kind == 0:  # a frame task's rows: no joint target
                targets.append(zeros)
                feedforwards.append(zeros)
            elif kind == 1:
                target, ff = task.target, task.target_velocity
                if not (type(target) is np.ndarray and target.shape == (m,)):
                    return f"task {task.name!r}: a target of shape {np.shape(target)} for nv = {m}"
                targets.append(target)
                if ff is None:
                    feedforwards.append(zeros)
                elif type(ff) is np.ndarray and ff.shape == (m,):
                    feedforwards.append(ff)
                else:
                    return f"task {task.name!r}: a feed-forward velocity not of {m} values"
            else:
                i, axis_view = kind - 2, self._axis[task[1]:task[2]]
                task = task[0]
                names = tuple(task.joints)
                if names != self._joint_names[i]:
                    if len(names) != m:
                        return f"task {task.name!r}: {len(names)} joints for a layout of {m}"
                    axis_view[:] = [robot.joint_index(j) for j in names]
                    self._joint_names[i] = names
                target = task.targets
                if not (type(target) is np.ndarray and target.shape == (m,)):
                    return f"task {task.name!r}: targets not of {m} values"
                targets.append(target)
                feedforwards.append(zeros)
        np.concatenate(positions + rotations + velocities + targets + feedforwards, out=self._step_block)
        scalar, kept = self._con_scalar, self._con_source
        for c, con, is_joint_limits, vector in self._con_plan:
            source: np.ndarray
            if is_joint_limits:
                limits = cast(JointLimits, con)
                scalar[c] = limits.gain
                source = limits._accelerations(robot, self._nv)
            else:
                speeds = cast(VelocityLimits, con)
                scalar[c] = speeds.scale
                source = robot.v_max if speeds.v_max is None else speeds.v_max
                if not (type(source) is np.ndarray and source.shape == (self._nv,)):
                    return f"VelocityLimits: v_max of shape {np.shape(source)} for nv = {self._nv}"
            if source is not kept[c] or source.flags.writeable:  # a read-only array seen before holds its values
                vector[:] = source
                kept[c] = source
        return None

    def _hold_pose(self, task: FrameTask, q: np.ndarray, model: Any, data: Any) -> None:
        """An unset target becomes the frame's current pose (as FrameTask does)."""
        pin.framesForwardKinematics(model, data, q)
        pose = data.oMf[self.robot.frame_id(task.frame)]
        if task.target_position is None:
            task.target_position = np.array(pose.translation)
        if task.target_rotation is None:
            task.target_rotation = np.array(pose.rotation)
