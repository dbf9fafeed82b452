"""``tq.Controller``: a control loop's "wqp" step fused into two compiled calls.

``Controller(robot, stack, constraints, dt).step(q)`` returns the joint velocity q̇ (rad/s) that
``tq.solve(State(robot, q), stack, "wqp", constraints, dt=dt)`` returns, computed as pinocchio's joint kinematics
(``computeJointJacobians``, one call) and one numba kernel (``solvers._fused_kernels.fused_wqp``) that derives the
frame placements and world-aligned Jacobians, writes every task's rows and the joint bounds, and solves the QP:
the unconstrained minimiser (Cholesky), else an exact active-set method on the box bounds.

What it fuses: tasks FrameTask / PositionTask / OrientationTask, PostureTask and JointTask (their own row
methods, not a subclass's), constraints JointLimits and VelocityLimits, method "wqp", a robot with nq = nv. A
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
from .constraints.base import Constraint
from .constraints.joint_limits import JointLimits
from .constraints.velocity_limits import VelocityLimits
from .exceptions import InvalidInputError
from .robot import Robot
from .scene import Scene
from .solve import DEFAULT_DAMPING, Solution, solve
from .solvers import _fused_kernels as fk
from .solvers import _kernels as kern
from .solvers.problem import normalize_stack
from .solvers.qp import LinearConstraints
from .state import State, _placement_rows
from .tasks.base import Task
from .tasks.frame import FrameTask
from .tasks.joint import JointTask
from .tasks.posture import PostureTask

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
    """

    method = "wqp"

    def __init__(self, robot: Robot, stack: Sequence[Any], constraints: Sequence[Constraint] = (),
                 dt: float = 0.01, damping: float | None = None, backend: str | None = None,
                 scene: Scene | None = None) -> None:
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
        why = self._refresh(q)
        if why is not None:
            return self._solve_slow(q, start, f"deferred: {why}")
        pin.computeJointJacobians(self._model, self._data, q)
        oMi = self._oMi if self._oMi is not None else np.array(
            [np.concatenate([m.rotation.ravel(order="F"), m.translation]) for m in self._data.oMi])
        code = fk.fused_wqp(q, oMi, self._Jw, *self._static, *self._params, self.dt, self.damping ** 2, *self._bufs)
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
        names = self.robot.joint_names

        def active() -> list[str]:
            if not (np.isfinite(lb).any() or np.isfinite(ub).any()):
                return []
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
        F = max(len(frames), 1)
        self._task_starts = starts
        self._kind = np.array([fk.KIND_FRAME if isinstance(t, FrameTask) else fk.KIND_SELECTION
                               for t in self.tasks], dtype=np.int64)
        self._index = np.zeros(T, dtype=np.int64)
        self._frame_slot = {}
        for k, t in enumerate(frames):
            self._index[self.tasks.index(t)] = k
            self._frame_slot[id(t)] = k
        self._axis = np.zeros(M, dtype=np.int64)
        self._frame_names: list[str | None] = [None] * F
        self._frame_joint = np.zeros(F, dtype=np.int64)
        self._frame_local = np.zeros((F, 12))
        self._frame_support = np.zeros((F, nv), dtype=np.bool_)
        self._frame_needs_rotation = np.zeros(F, dtype=np.bool_)
        self._joint_names: list[tuple[str, ...] | None] = [None] * T
        for i, t in enumerate(self.tasks):
            r0, r1 = starts[i], starts[i + 1]
            if isinstance(t, FrameTask):
                self._axis[r0:r1] = t._rows
                self._frame_needs_rotation[self._index[i]] = bool((t._rows >= 3).any())
            elif isinstance(t, PostureTask):
                self._axis[r0:r1] = np.arange(nv)
        self._weight, self._cap = np.zeros(T), np.zeros(T)
        self._gain, self._ff, self._target = np.zeros(M), np.zeros(M), np.zeros(M)
        self._fpos, self._frot, self._fff = np.zeros((F, 3)), np.zeros((F, 3, 3)), np.zeros((F, 6))
        C = len(self.constraints)
        self._con_kind = np.array([fk.CON_JOINT_LIMITS if isinstance(c, JointLimits) else fk.CON_VELOCITY_LIMITS
                                   for c in self.constraints], dtype=np.int64)
        self._con_scalar, self._con_vector = np.zeros(C), np.zeros((C, nv))
        self._q_min = np.ascontiguousarray(robot.q_min, dtype=float)
        self._q_max = np.ascontiguousarray(robot.q_max, dtype=float)
        self._Jr, self._vel, self._w, self._err = np.zeros((M, nv)), np.zeros(M), np.zeros(M), np.zeros(M)
        self._lb, self._ub = np.zeros(nv), np.zeros(nv)
        self._H, self._f, self._x = np.zeros((nv, nv)), np.zeros(nv), np.zeros(nv)
        self._side = np.zeros(nv, dtype=np.int64)
        self._placements = np.zeros((F, 12))
        self._static = (self._kind, self._index, starts[:-1].copy(), starts[1:].copy(), self._weight, self._cap,
                        self._axis, self._gain, self._ff, self._target, self._frame_joint, self._frame_local,
                        self._frame_support)
        self._params = (self._fpos, self._frot, self._fff, self._frame_needs_rotation, self._con_kind,
                        self._con_scalar, self._con_vector, self._q_min, self._q_max)
        self._bufs = (self._Jr, self._vel, self._w, self._err, self._lb, self._ub, self._H, self._f, self._x,
                      self._side, self._placements)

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

    def _refresh(self, q: np.ndarray) -> str | None:
        """Copy the tasks' and constraints' current parameters into the kernel's arrays (read every step, so no
        change can go stale); a reason string when one is not in its canonical form (the step goes to tq.solve)."""
        starts = self._task_starts
        for i, task in enumerate(self.tasks):
            r0, r1 = starts[i], starts[i + 1]
            m = r1 - r0
            self._weight[i] = task.weight
            self._cap[i] = math.inf if task.max_feedback is None else task.max_feedback
            self._gain[r0:r1] = task.gain_rows(m)
            if self._kind[i] == fk.KIND_FRAME:
                k = self._index[i]
                if task.frame != self._frame_names[k]:
                    self._resolve_frame(k, task)
                p, R, v = task.target_position, task.target_rotation, task.target_velocity
                if p is None or R is None:
                    self._hold_pose(k, task, q)
                    p, R = task.target_position, task.target_rotation
                if not (type(p) is np.ndarray and p.shape == (3,) and type(R) is np.ndarray and R.shape == (3, 3)
                        and type(v) is np.ndarray and v.shape == (6,)):
                    return f"task {task.name!r}: a target not in array form"
                self._fpos[k] = p
                self._frot[k] = R
                self._fff[k] = v
            elif isinstance(task, PostureTask):
                target, ff = task.target, task.target_velocity
                if not (type(target) is np.ndarray and target.shape == (m,)):
                    return f"task {task.name!r}: a target of shape {np.shape(target)} for nv = {m}"
                self._target[r0:r1] = target
                if ff is None:
                    self._ff[r0:r1] = 0.0
                elif type(ff) is np.ndarray and ff.shape == (m,):
                    self._ff[r0:r1] = ff
                else:
                    return f"task {task.name!r}: a feed-forward velocity not of {m} values"
            else:
                names = tuple(task.joints)
                if names != self._joint_names[i]:
                    if len(names) != m:
                        return f"task {task.name!r}: {len(names)} joints for a layout of {m}"
                    self._axis[r0:r1] = [self.robot.joint_index(j) for j in names]
                    self._joint_names[i] = names
                targets = task.targets
                if not (type(targets) is np.ndarray and targets.shape == (m,)):
                    return f"task {task.name!r}: targets not of {m} values"
                self._target[r0:r1] = targets
                self._ff[r0:r1] = 0.0
        robot = self.robot
        for c, con in enumerate(self.constraints):
            if self._con_kind[c] == fk.CON_JOINT_LIMITS:
                self._con_scalar[c] = con.gain
                self._con_vector[c] = con._accelerations(robot, robot.nv)
            else:
                self._con_scalar[c] = con.scale
                v_max = robot.v_max if con.v_max is None else con.v_max
                if not (type(v_max) is np.ndarray and v_max.shape == (robot.nv,)):
                    return f"VelocityLimits: v_max of shape {np.shape(v_max)} for nv = {robot.nv}"
                self._con_vector[c] = v_max
        return None

    def _hold_pose(self, k: int, task: FrameTask, q: np.ndarray) -> None:
        """An unset target becomes the frame's current pose (as FrameTask does)."""
        pin.framesForwardKinematics(self._model, self._data, q)
        pose = self._data.oMf[self.robot.frame_id(task.frame)]
        if task.target_position is None:
            task.target_position = np.array(pose.translation)
        if task.target_rotation is None:
            task.target_rotation = np.array(pose.rotation)
