"""The packed arrays of the fused step (``_fused_kernels.fused_wqp``) for one robot, stack and constraint set,
shared by ``tq.Controller`` and ``tq.solve``'s problem object.

``FusedRows`` lays out the kernel's three packed arrays (ints, parameters, work) once. The parameters are pushed,
not pulled: every task and constraint carries a parameter version that each accepted write bumps (``Checked``
attributes, ``gain``, ``set_target``; the stored arrays are read-only, so no in-place write can go past it), and
:meth:`FusedRows.refresh` copies an object's parameters only when its version moved since the last copy. A
frame task's ``set_target`` (the one write of a control loop's every step) writes the target straight into the
kernel's parameters and keeps them current (``tasks.frame.TargetSink``). The robot's limits follow
``robot.version``. The kernel then writes every task's rows and the joint bounds from pinocchio's joint
kinematics (``oMi`` rows and ``data.J``) and, for "wqp", solves the QP: the same arithmetic as the tasks'
``write_rows`` and the constraints' ``write_rows`` (the kernel calls the same row and bound kernels).

What it fuses: tasks FrameTask / PositionTask / OrientationTask, PostureTask and JointTask (their own row methods,
not a subclass's), constraints JointLimits and VelocityLimits and one CollisionConstraint (its dampers written
from the State's pair table in the same kernel, ``run_state``; "hqp" takes them as hard rows), a robot with nq = nv
(``unfusable_reason``). A CollisionConstraint with ``reaction_time`` > 0 (speed margins) or ``lookahead`` is
not fused: its steps are deferred to the general path. Hull (mesh) links are refined up to d_i (``State._refine``, once,
before the kernel), as ``CollisionConstraint.damper`` does.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, cast

import numpy as np
import pinocchio as pin

from .._checks import LazyList
from ..constraints.base import Constraint, StepContext
from ..constraints.collision import CollisionConstraint
from ..constraints.joint_limits import JointLimits
from ..constraints.velocity_limits import VelocityLimits
from ..tasks.base import Task
from ..tasks.frame import FrameTask, TargetSink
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
    collisions = 0
    for c in constraints:
        if isinstance(c, CollisionConstraint):
            collisions += 1
            if collisions > 1:
                return "more than one CollisionConstraint"
            changed = [m for m in ("rows", "damper", "write_rows", "_row_names") if getattr(type(c), m) is not
                       getattr(CollisionConstraint, m)]
        elif isinstance(c, JointLimits):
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
        if not isinstance(c, CollisionConstraint):  # rows only: the bounds stay
            c.write_rows(source, context, lo, hi)  # type: ignore[arg-type]  # the limits read .q and .robot only
        steps.append((kind, lo.copy(), hi.copy()))
    return steps


class FusedRows:
    """The fused kernel's packed arrays for ``tasks`` (level order) and ``constraints`` of ``robot``.

    After :meth:`run` or :meth:`run_state`, the views ``Jr``, ``vel``, ``w``, ``err`` (rows of task i:
    ``task_starts[i]:task_starts[i+1]``), ``lb``, ``ub``, ``x`` and ``q_next`` hold the step's rows, bounds, q̇
    (``solve``) and q + q̇ dt; with a CollisionConstraint (``collision``), :meth:`collision_rows` the damper rows
    within d_i and :meth:`multipliers` the dual method's multipliers.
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
        self._ints, self._floats, self._work = packed
        self.blocks = views  # every named block (block_shapes), for inspection and the stage benchmark
        v = views
        self.task_starts = starts
        self._kind, self._index, self._axis = v["task_kind"], v["task_index"], v["row_axis"]
        v["task_r0"][:] = starts[:-1]
        v["task_r1"][:] = starts[1:]
        self._frame_joint, self._frame_local, self._frame_support = (v["frame_joint"], v["frame_local"],
                                                                      v["frame_support"])
        self._frame_names: list[str | None] = [None] * F
        self._joint_names: list[tuple[str, ...] | None] = [None] * T
        # per task, what holds the version its parameters were copied at (a frame task's TargetSink, which its
        # set_target keeps current); per constraint, that version
        self._seen: list[Any] = []
        k = 0
        for i, t in enumerate(self.tasks):
            r0, r1 = starts[i], starts[i + 1]
            if isinstance(t, FrameTask):
                self._kind[i], self._index[i] = fk.KIND_FRAME, k
                self._axis[r0:r1] = t._rows
                v["frame_needs_rotation"][k] = bool((t._rows >= 3).any())
                sink = TargetSink(v["frame_target"][k], t)
                t.attach_sink(sink)
                self._seen.append(sink)
                k += 1
            else:
                self._kind[i] = fk.KIND_SELECTION
                if isinstance(t, PostureTask):
                    self._axis[r0:r1] = np.arange(nv)
                self._seen.append(_Seen())
        self._joint_tasks = [(i, t) for i, t in enumerate(self.tasks) if isinstance(t, JointTask)]
        self._pairs = list(zip(self.tasks, self._seen, range(T), strict=True))
        self._con_seen = [_Seen() for _ in range(C)]
        self._watched = [(t, seen) for t, seen in zip(self.tasks, self._seen, strict=True)] + list(
            zip(self.constraints, self._con_seen, strict=True))
        self._robot_seen = -1
        self._weight, self._cap, self._gain = v["task_weight"], v["task_cap"], v["row_gain"]
        self._target, self._ff = v["row_target"], v["row_ff"]
        v["con_kind"][:] = [fk.CON_JOINT_LIMITS if isinstance(c, JointLimits) else fk.CON_COLLISION
                            if isinstance(c, CollisionConstraint) else fk.CON_VELOCITY_LIMITS
                            for c in self.constraints]
        #: The CollisionConstraint whose dampers the kernel writes (None: bounds only).
        self.collision = next((c for c in self.constraints if isinstance(c, CollisionConstraint)), None)
        self._collision_params, self._collision_out = v["collision"], v["collision_out"]
        self._links: Sequence[str] = []
        self._obstacles: Sequence[str] = []
        self._allocate_collision_rows(0)
        self._con_scalar, self._con_vector = v["con_scalar"], v["con_vector"]
        self._q_min, self._q_max = v["q_min"], v["q_max"]
        self.Jr, self.vel, self.w, self.err = v["Jr"], v["vel"], v["w"], v["err"]
        self.lb, self.ub, self.x, self.q_next = v["lb"], v["ub"], v["x"], v["q_next"]
        self.arguments = (self._ints, self._floats, self._work)

    def span(self, task: Task) -> slice:
        """The rows of ``task``."""
        i = self.tasks.index(task)
        return slice(int(self.task_starts[i]), int(self.task_starts[i + 1]))

    def non_finite_tasks(self) -> list[str]:
        """Names of the tasks whose rows hold NaN or inf after :meth:`run`."""
        return [t.name for t in self.tasks if not math.isfinite(float(self.vel[self.span(t)].sum()
                                                                      + self.Jr[self.span(t)].sum()))]

    def run(self, q: np.ndarray, oMi: np.ndarray, Jw: np.ndarray, dt: float, lam2: float, solve: bool) -> int:
        """The fused kernel on q and the joint kinematics (``oMi`` rows, ``data.J``): a ``_fused_kernels`` code.
        Without collision rows only (see :meth:`run_state`)."""
        return fk.fused_wqp(q, oMi, Jw, self._ints, self._floats, self._work, dt, lam2, solve)

    def run_state(self, state: Any, oMi: np.ndarray, dt: float, lam2: float, solve: bool) -> int:
        """The fused kernel on an updated State (its joint kinematics, ``oMi`` its placement rows) and, with a
        CollisionConstraint, its pair table: the dampers within d_i (hull rows refined up to d_i first, as
        ``CollisionConstraint.damper`` does), the QP with them. A ``_fused_kernels`` code; call
        :meth:`refresh` first."""
        if self.collision is None:
            return fk.fused_wqp(state.q, oMi, state.data.J, self._ints, self._floats, self._work, dt, lam2, solve)
        state._refine(float(self._collision_params[1]))
        table = state._table
        if table.shape[0] != self._G.shape[0]:
            self._allocate_collision_rows(table.shape[0])
        self._links, self._obstacles = state._pair_links, state._pair_obstacles
        code = fk.fused_wqp_collision(state.q, oMi, state.data.J, self._ints, self._floats, self._work, dt, lam2,
                                      solve, table, state._table_joints, state._support, self._G, self._lower,
                                      self._upper, self._pair_rows, self._margins, self._multipliers)
        if code != fk.BREACHED and self.collision.last_unprotected:
            self.collision.last_unprotected = []  # as its damper() says: no point inside d_s is unprotected
        return code

    def _allocate_collision_rows(self, pairs: int) -> None:
        """Buffers of the collision rows for ``pairs`` candidate pairs (the State's pair count)."""
        nv = self.robot.nv
        self._G = np.zeros((pairs, nv))
        self._lower = np.zeros(pairs)
        self._upper = np.full(pairs, np.inf)  # the dampers are bounded below only: read, never written
        self._pair_rows = np.zeros(pairs, dtype=np.int64)
        self._margins = np.zeros(pairs)
        self._multipliers = np.zeros(2 * nv + 2 * pairs)
        self._links, self._obstacles = [], []

    def collision_rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, Sequence[str]]:
        """Copies of the last :meth:`run_state`'s active collision rows ``lower ≤ G q̇ ≤ upper`` (m/s) and their
        names ("collision:<link>-<obstacle>", made on first read)."""
        if self.collision is None:
            return np.zeros((0, self.robot.nv)), np.zeros(0), np.zeros(0), []
        k = int(self._collision_out[0])
        rows = self._pair_rows[:k].copy()
        links, obstacles, collision = self._links, self._obstacles, self.collision
        names = LazyList(lambda: collision._row_names(rows, links, obstacles, 0), k)
        return self._G[:k].copy(), self._lower[:k].copy(), self._upper[:k], names  # upper: +inf, never written

    def collision_views(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Views (no copies) of the last :meth:`run_state`'s active collision rows (G, lower, upper), for a solver
        called on them before the next step."""
        k = int(self._collision_out[0])
        return self._G[:k], self._lower[:k], self._upper[:k]

    def multipliers(self) -> np.ndarray:
        """The dual multipliers of the last :meth:`run_state` (``_dual_qp`` numbering: the nv lower bounds, the nv
        upper bounds, then the K collision rows' lower sides; all 0 unless the dual method answered)."""
        nv, k = self.robot.nv, int(self._collision_out[0])
        return self._multipliers[:2 * nv + k].copy()

    def store_errors(self) -> None:
        """Each task's ``last_error`` from the step's rows (as its ``write_rows`` sets it)."""
        starts, err = self.task_starts, self.err
        for i, task in enumerate(self.tasks):
            task.last_error = err[starts[i]:starts[i + 1]].copy()

    # -- parameters ----------------------------------------------------------------------------------------------
    def refresh(self, q: np.ndarray, model: Any, data: Any) -> str | None:
        """Bring the kernel's parameters up to date: copy those of each task and constraint whose parameter
        version moved since they were copied (and the robot's limits when ``robot.version`` moved); nothing
        else is read. A reason string when a parameter is not in its canonical form (the step then goes to the
        general path). An unset frame target becomes the frame's pose at q (``model``, ``data``), as FrameTask
        does."""
        for watched, seen in self._watched:  # the step's whole cost when nothing changed: version compares
            if watched._version != seen.version:
                return self._update(q, model, data)
        if self.robot.version != self._robot_seen:
            return self._update(q, model, data)
        for i, task in self._joint_tasks:  # a list of joint names can change in place: compared every step
            if tuple(task.joints) != self._joint_names[i]:
                return self._update(q, model, data)
        return None

    def _update(self, q: np.ndarray, model: Any, data: Any) -> str | None:
        """Copy what changed: the tasks and constraints whose version moved (all constraints when the robot's
        limits did), the robot's position limits."""
        for task, seen, i in self._pairs:
            if task._version != seen.version or (isinstance(task, JointTask)
                                                 and tuple(task.joints) != self._joint_names[i]):
                why = self._copy_task(i, task, seen, q, model, data)
                if why is not None:
                    return why
        robot = self.robot
        robot_moved = robot.version != self._robot_seen
        if robot_moved:
            self._q_min[:] = robot.q_min
            self._q_max[:] = robot.q_max
            self._robot_seen = robot.version
        for c, con in enumerate(self.constraints):
            if robot_moved or con._version != self._con_seen[c].version:
                why = self._copy_constraint(c, con)
                if why is not None:
                    return why
        return None

    def _copy_task(self, i: int, task: Task, seen: Any, q: np.ndarray, model: Any, data: Any) -> str | None:
        """Copy task i's parameters into the kernel's arrays and record the version they were read at."""
        r0, r1 = int(self.task_starts[i]), int(self.task_starts[i + 1])
        m = r1 - r0
        if isinstance(task, FrameTask):
            k = int(self._index[i])
            if task.frame != self._frame_names[k]:
                self._resolve_frame(k, task)
            if task.target_position is None or task.target_rotation is None:
                self._hold_pose(task, q, model, data)  # bumps the version: read it after
            version = task._version
            p, R, v = task.target_position, task.target_rotation, task.target_velocity
            if not (type(p) is np.ndarray and p.shape == (3,) and type(R) is np.ndarray and R.shape == (3, 3)
                    and type(v) is np.ndarray and v.shape == (6,)):
                return f"task {task.name!r}: a target not in array form"
            block = seen.block.reshape(18)
            block[:3], block[3:12], block[12:] = p, R.ravel(), v
        elif isinstance(task, PostureTask):
            version = task._version
            target, ff = task.target, task.target_velocity
            if not (type(target) is np.ndarray and target.shape == (m,)):
                return f"task {task.name!r}: a target of shape {np.shape(target)} for nv = {m}"
            if ff is not None and not (type(ff) is np.ndarray and ff.shape == (m,)):
                return f"task {task.name!r}: a feed-forward velocity not of {m} values"
            self._target[r0:r1] = target
            self._ff[r0:r1] = 0.0 if ff is None else ff
        else:
            joint_task = cast(JointTask, task)
            version = task._version
            names = tuple(joint_task.joints)
            if names != self._joint_names[i]:
                if len(names) != m:
                    return f"task {task.name!r}: {len(names)} joints for a layout of {m}"
                self._axis[r0:r1] = [self.robot.joint_index(j) for j in names]
                self._joint_names[i] = names
            target = joint_task.targets
            if not (type(target) is np.ndarray and target.shape == (m,)):
                return f"task {task.name!r}: targets not of {m} values"
            self._target[r0:r1] = target
            self._ff[r0:r1] = 0.0
        self._weight[i] = task.weight
        self._cap[i] = math.inf if task.max_feedback is None else task.max_feedback
        self._gain[r0:r1] = task.gain_rows(m)
        seen.version = version
        return None

    def _copy_constraint(self, c: int, con: Constraint) -> str | None:
        """Copy constraint c's scale or gain and its limit vector into the kernel's arrays."""
        nv, robot = self.robot.nv, self.robot
        version = con._version
        source: np.ndarray
        if isinstance(con, CollisionConstraint):
            if con.reaction_time > 0.0:
                return "CollisionConstraint.reaction_time > 0: its speed margins are not fused"
            if con.lookahead:
                return "CollisionConstraint.lookahead: its look-ahead rows are not fused"
            self._collision_params[:] = con.d_s, con.d_i, con.xi
            self._con_seen[c].version = version
            return None
        if isinstance(con, JointLimits):
            self._con_scalar[c] = con.gain
            source = con._accelerations(robot, nv)
        else:
            speeds = cast(VelocityLimits, con)
            self._con_scalar[c] = speeds.scale
            source = robot.v_max if speeds.v_max is None else speeds.v_max
            if not (type(source) is np.ndarray and source.shape == (nv,)):
                return f"VelocityLimits: v_max of shape {np.shape(source)} for nv = {nv}"
        self._con_vector[c] = source
        self._con_seen[c].version = version
        return None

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

    def _hold_pose(self, task: FrameTask, q: np.ndarray, model: Any, data: Any) -> None:
        """An unset target becomes the frame's current pose (as FrameTask does)."""
        pin.framesForwardKinematics(model, data, q)
        pose = data.oMf[self.robot.frame_id(task.frame)]
        if task.target_position is None:
            task.target_position = np.array(pose.translation)
        if task.target_rotation is None:
            task.target_rotation = np.array(pose.rotation)


class _Seen:
    """The parameter version a task's or constraint's parameters were last copied at (-1: never)."""

    __slots__ = ("version",)

    def __init__(self) -> None:
        self.version = -1
