"""``tq.Controller``: a control loop's "wqp" step fused into two compiled calls ("hqp": the same rows, then the
hierarchy solver).

``Controller(robot, stack, constraints, dt).step(q)`` returns the joint velocity q̇ (rad/s) that
``tq.solve(State(robot, q), stack, "wqp", constraints, dt=dt)`` returns, computed as pinocchio's joint kinematics
(``computeJointJacobians``, one call) and one numba kernel (``solvers._fused_kernels.fused_wqp``) that derives the
frame placements and world-aligned Jacobians, writes every task's rows and the joint bounds, and solves the QP:
the unconstrained minimiser (Cholesky), else an exact active-set method on the box bounds.

With ``method="hqp"`` the kernel writes the rows and bounds only, and the hierarchy solver of ``tq.solve``
(``HierarchySolver``: compiled closed-form levels, daqp where a level's bounds bind) takes them: one kinematics
call, one fused kernel, then the hierarchy's own calls.

What it fuses: tasks FrameTask / PositionTask / OrientationTask, PostureTask and JointTask (their own row
methods, not a subclass's), constraints JointLimits and VelocityLimits, a robot with nq = nv. A
stack it cannot fuse is solved by ``tq.solve`` every step, with ``info["fused"] = "fell back: <why>"`` on the first
step. A step the kernel cannot decide (contradictory bounds, which ``tq.solve`` relaxes; λ = 0 with rank-deficient
rows; a task parameter not in its canonical array form; the active-set method not concluding) is handed to
``tq.solve`` for that step, ``info["fused"] = "deferred: <why>"``, so statuses and errors are those of
``tq.solve``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import pinocchio as pin

from ._checks import positive
from .constraints.base import Constraint, StepContext
from .constraints.joint_limits import JointLimits
from .constraints.velocity_limits import VelocityLimits
from .exceptions import InvalidInputError, UnknownNameError
from .robot import Robot
from .scene import Scene
from .solve import DEFAULT_DAMPING, Solution, solve
from .solvers import _fused_kernels as fk
from .solvers import _kernels as kern
from .solvers.backends import OPTIMAL, WorkspaceCache, get_backend
from .solvers.hqp import HierarchySolver
from .solvers.problem import _RANK_TOL, bound_kind, bound_names, normalize_stack
from .solvers.qp import LinearConstraints
from .state import State, _placement_rows
from .tasks.base import Task
from .tasks.frame import FrameTask
from .tasks.joint import JointTask
from .tasks.posture import PostureTask

_EMPTY = np.zeros(0)
_FRAME_METHODS = ("compute_error", "compute_jacobian", "feedforward", "write_rows", "row_count", "targets")
_SELECTION_METHODS = ("compute_error", "compute_jacobian", "feedforward", "write_rows", "row_count")


class Controller:
    """A fused "wqp" control step for one robot, stack and constraint set (see the module docstring).

    Args:
        robot: the robot.
        stack: tasks as for ``tq.solve`` (for "wqp" every task is one weighted level).
        constraints: JointLimits and VelocityLimits are fused; others make the controller fall back.
        dt: control period (s), used by the constraints.
        damping: λ of λ²‖q̇‖² (default ``tq.solve``'s for "wqp").
        backend: QP backend of the fallback ``tq.solve`` calls.
        scene: obstacles, used by the fallback State only.
        method: "wqp" (one fused kernel) or "hqp" (the fused rows, then the hierarchy's compiled levels).
    """

    def __init__(self, robot: Robot, stack: Sequence[Any], constraints: Sequence[Constraint] = (),
                 dt: float = 0.01, damping: float | None = None, backend: str | None = None,
                 scene: Scene | None = None, method: str = "wqp") -> None:
        if method not in ("wqp", "hqp"):
            raise UnknownNameError("method", method, ["wqp", "hqp"])
        self.method = method
        if not isinstance(robot, Robot):
            raise InvalidInputError(f"Controller: expected a taskqp Robot, received {type(robot).__name__}")
        self.robot = robot
        self.stack = stack
        self.levels = normalize_stack(stack)
        self.constraints = list(constraints)
        for c in self.constraints:
            if not isinstance(c, Constraint):
                raise InvalidInputError(f"constraints: expected taskqp constraints, received {type(c).__name__}")
        self.dt = positive(dt, "dt")
        self.damping = DEFAULT_DAMPING if damping is None else positive(damping, "damping", allow_zero=True)
        self.backend, self.scene = backend, scene
        self._lam2 = self.damping * self.damping
        self.tasks: list[Task] = [task for level in self.levels for task in level]
        self._state: State | None = None
        self._last: tuple[np.ndarray, str, dict[str, Any], float] | None = None
        self.fell_back = self._unfusable_reason()
        self._note_pending = self.fell_back is not None
        if self.fell_back is None:
            self._build()

    # -- public ------------------------------------------------------------------------------------------------
    @property
    def fused(self) -> bool:
        """True when the stack and constraints run in the fused kernel (else every step calls ``tq.solve``)."""
        return self.fell_back is None

    def step(self, q: np.ndarray) -> np.ndarray:
        """Joint velocity q̇ (rad/s) at configuration q (rad): the answer of ``tq.solve(..., "wqp")``."""
        start = time.perf_counter()
        robot = self.robot
        if not (type(q) is np.ndarray and q.dtype == np.float64 and q.shape == (robot.nq,)):
            q = robot.check_q(q)
        if self.fell_back is not None:
            return self._solve_slow(q, start, f"fell back: {self.fell_back}" if self._note_pending else None)
        self._last_q = q
        why = self._refresh(q)
        if why is not None:
            return self._solve_slow(q, start, f"deferred: {why}")
        pin.computeJointJacobians(self._model, self._data, q)
        oMi = self._oMi if self._oMi is not None else np.array(
            [np.concatenate([m.rotation.ravel(order="F"), m.translation]) for m in self._data.oMi])
        code = fk.fused_wqp(q, oMi, self._Jw, self._ints, self._floats, self._work, self.dt, self._lam2,
                            self._hierarchy is None)
        if code == fk.ROWS_READY:  # "hqp": the hierarchy's compiled levels on the fused rows (daqp where needed)
            lb, ub = self._lb, self._ub
            run = self._hierarchy.run(self._Jr, self._vel, self._w, self._level_starts, self._lam2, _RANK_TOL, lb,
                                      ub, kern.box_state(lb, ub) == kern.BOX_OK, self._no_rows, _EMPTY, _EMPTY,
                                      self._no_rows, _EMPTY, _EMPTY, self._no_istarts)
            if run.status == OPTIMAL:
                x = run.x
                self._last = (x, "ok", {"fused": "hqp", "paths": run.info["paths"]}, time.perf_counter() - start)
                return x
            return self._solve_slow(q, start, f"deferred: the hierarchy ended {run.status!r} (tq.solve diagnoses it)")
        if code == kern.SOLVED or code == fk.SOLVED_ACTIVE_SET:
            x = self._x.copy()
            path = "closed_form" if code == kern.SOLVED else "active_set"
            self._last = (x, "ok", {"fused": path}, time.perf_counter() - start)
            return x
        if code == fk.BAD_Q:
            robot.check_q(q)  # raises, naming the problem
            raise InvalidInputError(f"Controller.step: q must be finite, received {q}")  # pragma: no cover
        if code == kern.NOT_FINITE:
            bad = [t.name for t in self.tasks if not math.isfinite(float(self._vel[self._span(t)].sum()
                                                                      + self._Jr[self._span(t)].sum()))]
            raise InvalidInputError(f"Controller.step: NaN or inf in the rows of the tasks {bad} (check their "
                                    f"targets, gains and feed-forward velocities)")
        why = {kern.NOT_PD: "the normal matrix is singular (damping 0 with rank-deficient rows)",
               fk.EMPTY_BOX: "the joint bounds do not intersect (tq.solve relaxes them)",
               fk.UNDECIDED: "the box active-set method did not conclude (tq.solve's QP solver takes it)"}[code]
        return self._solve_slow(q, start, f"deferred: {why}")

    def advance(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q integrated over dt with q̇, q̇) for q̇ = ``step(q)``."""
        qdot = self.step(q)
        return self.robot.integrate(q, qdot, self.dt), qdot

    def solution(self) -> Solution:
        """The last step as a ``Solution`` (status, residuals per task, binding bounds, ``info["fused"]``)."""
        if self._last is None:
            raise InvalidInputError("Controller.solution: call step(q) first")
        last = self._last
        if isinstance(last, Solution):
            return last
        x, status, info, elapsed = last
        norms = np.empty(len(self.tasks))
        kern.residual_norms(self._Jr, self._vel, self._task_starts, x, norms)
        residuals = {t.name: float(n) for t, n in zip(self.tasks, norms, strict=True)}
        lb, ub = self._lb.copy(), self._ub.copy()
        q = np.array(self._last_q)

        def active() -> list[str]:
            if not (np.isfinite(lb).any() or np.isfinite(ub).any()):
                return []
            # the kind of each binding bound, as tq.solve names it: each constraint's bounds at q, in order
            state, context = State(self.robot, q), StepContext(self.dt, None)
            lo, hi = np.full(q.shape[0], -np.inf), np.full(q.shape[0], np.inf)
            steps = []
            for c in self.constraints:
                c.write_rows(state, context, lo, hi)
                steps.append((bound_kind(c), lo.copy(), hi.copy()))
            names = bound_names(steps, lb, ub, x, self.robot.joint_names)
            return LinearConstraints(np.zeros((0, x.shape[0])), np.zeros(0), np.zeros(0), lb, ub,
                                     bound_names=names).active(x)

        return Solution(x, status, residuals, active, self.method, False, elapsed, info)

    # -- fallback ------------------------------------------------------------------------------------------
    def _solve_slow(self, q: np.ndarray, start: float, note: str | None) -> np.ndarray:
        if self._state is None:
            self._state = State(self.robot, q, self.scene)
        else:
            self._state.update(q)
        sol = solve(self._state, self.stack, self.method, self.constraints, self.damping, self.backend, self.dt)
        if note is not None:
            sol.info["fused"] = note
            self._note_pending = False
        sol.solve_time = time.perf_counter() - start
        self._last = sol
        return sol.qdot

    def _unfusable_reason(self) -> str | None:
        if self.robot.nq != self.robot.nv:
            return f"the robot has nq = {self.robot.nq} != nv = {self.robot.nv}"
        for task in self.tasks:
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
        for c in self.constraints:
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

    # -- fused layout and per-step parameters -----------------------------------------------------------
    def _build(self) -> None:
        robot = self.robot
        nv, model = robot.nv, robot.model
        self._model, self._data = model, model.createData()
        pin.computeJointJacobians(model, self._data, robot.q_home)
        self._oMi = _placement_rows(self._data.oMi, model.njoints)
        self._Jw = self._data.J  # a view of pinocchio's buffer, updated in place by computeJointJacobians
        sizes = [len(t._rows) if isinstance(t, FrameTask) else (nv if isinstance(t, PostureTask) else len(t.joints))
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
        v = views
        self._task_starts = starts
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
        self._gain, self._ff, self._target = v["row_gain"], v["row_ff"], v["row_target"]
        self._fpos, self._frot, self._fff = v["frame_position"], v["frame_rotation"], v["frame_ff"]
        v["con_kind"][:] = [fk.CON_JOINT_LIMITS if isinstance(c, JointLimits) else fk.CON_VELOCITY_LIMITS
                            for c in self.constraints]
        self._con_kind, self._con_scalar, self._con_vector = v["con_kind"], v["con_scalar"], v["con_vector"]
        v["q_min"][:] = robot.q_min
        v["q_max"][:] = robot.q_max
        self._Jr, self._vel, self._lb, self._ub, self._x = v["Jr"], v["vel"], v["lb"], v["ub"], v["x"]
        self._w = v["w"]
        self._hierarchy: HierarchySolver | None = None
        if self.method == "hqp":  # level k: rows level_starts[k]:level_starts[k+1] (tasks are in level order)
            self._level_starts = starts[np.concatenate([[0], np.cumsum([len(level) for level in self.levels])])]
            self._hierarchy = HierarchySolver(nv, len(self.levels), WorkspaceCache(get_backend(self.backend)))
            self._no_rows = np.zeros((0, nv))
            self._no_istarts = np.zeros(len(self.levels) + 1, dtype=np.int64)
        self._plan()

    def _span(self, task: Task) -> slice:
        i = self.tasks.index(task)
        return slice(int(self._task_starts[i]), int(self._task_starts[i + 1]))

    def _resolve_frame(self, k: int, task: FrameTask) -> None:
        model, nv = self._model, self.robot.nv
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
        starts, nv = self._task_starts, self.robot.nv
        self._frame_plan, self._selection_plan, self._common_plan = [], [], []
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
        first, last = self._fpos, self._ff  # adjacent blocks (FLOAT_BLOCKS order): one view over them
        o0 = first.__array_interface__["data"][0] - self._floats.__array_interface__["data"][0]
        o1 = last.__array_interface__["data"][0] - self._floats.__array_interface__["data"][0] + last.nbytes
        self._step_block = self._floats[o0 // 8:o1 // 8]
        self._con_source: list[np.ndarray | None] = [None] * len(self.constraints)
        self._con_plan = [(c, con, isinstance(con, JointLimits), self._con_vector[c])
                          for c, con in enumerate(self.constraints)]
        self._nv = nv

    def _refresh(self, q: np.ndarray) -> str | None:
        """Copy the tasks' and constraints' current parameters into the kernel's arrays (read every step, so no
        change can go stale); a reason string when one is not in its canonical form (the step goes to tq.solve).
        The targets and feed-forward velocities go in one copy (``np.concatenate`` into adjacent blocks)."""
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
                self._hold_pose(task, q)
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
                    axis_view[:] = [self.robot.joint_index(j) for j in names]
                    self._joint_names[i] = names
                target = task.targets
                if not (type(target) is np.ndarray and target.shape == (m,)):
                    return f"task {task.name!r}: targets not of {m} values"
                targets.append(target)
                feedforwards.append(zeros)
        np.concatenate(positions + rotations + velocities + targets + feedforwards, out=self._step_block)
        robot, scalar, kept = self.robot, self._con_scalar, self._con_source
        for c, con, is_joint_limits, vector in self._con_plan:
            if is_joint_limits:
                scalar[c] = con.gain
                source = con._accelerations(robot, self._nv)
            else:
                scalar[c] = con.scale
                source = robot.v_max if con.v_max is None else con.v_max
                if not (type(source) is np.ndarray and source.shape == (self._nv,)):
                    return f"VelocityLimits: v_max of shape {np.shape(source)} for nv = {self._nv}"
            if source is not kept[c] or source.flags.writeable:  # a read-only array seen before holds its values
                vector[:] = source
                kept[c] = source
        return None

    def _hold_pose(self, task: FrameTask, q: np.ndarray) -> None:
        """An unset target becomes the frame's current pose (as FrameTask does)."""
        pin.framesForwardKinematics(self._model, self._data, q)
        pose = self._data.oMf[self.robot.frame_id(task.frame)]
        if task.target_position is None:
            task.target_position = np.array(pose.translation)
        if task.target_rotation is None:
            task.target_rotation = np.array(pose.rotation)
