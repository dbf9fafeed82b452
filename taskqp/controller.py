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

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import pinocchio as pin

from . import _jit
from ._checks import positive
from .constraints.base import Constraint
from .exceptions import InvalidInputError, UnknownNameError
from .robot import Robot
from .scene import Scene
from .solve import DEFAULT_DAMPING, Solution, _elapsed, solve
from .solvers import _fused_kernels as fk
from .solvers import _kernels as kern
from .solvers.backends import OPTIMAL, WorkspaceCache, get_backend
from .solvers.fused import FusedRows, bound_steps, unfusable_reason
from .solvers.hqp import HierarchySolver
from .solvers.problem import _RANK_TOL, bound_kind, bound_names, normalize_stack
from .solvers.qp import LinearConstraints
from .state import State, _copy_placement_rows, _placement_rows
from .tasks.base import Task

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
        self._last: tuple[np.ndarray, str, dict[str, Any], float] | Solution | None = None
        self.fell_back = unfusable_reason(robot, self.tasks, self.constraints)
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
        start, compiled = time.perf_counter(), _jit.compile_seconds()
        robot = self.robot
        if not (type(q) is np.ndarray and q.dtype == np.float64 and q.shape == (robot.nq,)):
            q = robot.check_q(q)
        if self.fell_back is not None:
            return self._solve_slow(q, start, compiled, f"fell back: {self.fell_back}" if self._note_pending else None)
        self._last_q = q
        rows = self._rows
        why = rows.refresh(q, self._model, self._data)
        if why is not None:
            return self._solve_slow(q, start, compiled, f"deferred: {why}")
        pin.computeJointJacobians(self._model, self._data, q)
        oMi = self._oMi if self._oMi is not None else _copy_placement_rows(self._data.oMi)
        code = rows.run(q, oMi, self._Jw, self.dt, self._lam2, self._hierarchy is None)
        if code == fk.ROWS_READY and self._hierarchy is not None:  # "hqp": the hierarchy's compiled levels on the
            lb, ub = rows.lb, rows.ub                                 # fused rows (daqp where needed)
            run = self._hierarchy.run(rows.Jr, rows.vel, rows.w, self._level_starts, self._lam2, _RANK_TOL, lb,
                                      ub, kern.box_state(lb, ub) == kern.BOX_OK, self._no_rows, _EMPTY, _EMPTY,
                                      self._no_rows, _EMPTY, _EMPTY, self._no_istarts)
            if run.status == OPTIMAL:
                x = run.x
                info: dict[str, Any] = {"fused": "hqp", "paths": run.info["paths"]}
                self._last = (x, "ok", info, _elapsed(start, compiled, info))
                return x
            return self._solve_slow(q, start, compiled,
                                    f"deferred: the hierarchy ended {run.status!r} (tq.solve diagnoses it)")
        if code == kern.SOLVED or code == fk.SOLVED_ACTIVE_SET:
            x = rows.x.copy()
            path = "closed_form" if code == kern.SOLVED else "active_set"
            info = {"fused": path}
            self._last = (x, "ok", info, _elapsed(start, compiled, info))
            return x
        if code == fk.BAD_Q:
            robot.check_q(q)  # raises, naming the problem
            raise InvalidInputError(f"Controller.step: q must be finite, received {q}")  # pragma: no cover
        if code == kern.NOT_FINITE:
            raise InvalidInputError(f"Controller.step: NaN or inf in the rows of the tasks {rows.non_finite_tasks()} "
                                    f"(check their targets, gains and feed-forward velocities)")
        why = {kern.NOT_PD: "the normal matrix is singular (damping 0 with rank-deficient rows)",
               fk.EMPTY_BOX: "the joint bounds do not intersect (tq.solve relaxes them)",
               fk.UNDECIDED: "the box active-set method did not conclude (tq.solve's QP solver takes it)"}[code]
        return self._solve_slow(q, start, compiled, f"deferred: {why}")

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
        rows = self._rows
        norms = np.empty(len(self.tasks))
        kern.residual_norms(rows.Jr, rows.vel, rows.task_starts, x, norms)
        residuals = {t.name: float(n) for t, n in zip(self.tasks, norms, strict=True)}
        lb, ub = rows.lb.copy(), rows.ub.copy()
        q = np.array(self._last_q)

        def active() -> list[str]:
            if not (np.isfinite(lb).any() or np.isfinite(ub).any()):
                return []
            # the kind of each binding bound, as tq.solve names it: each constraint's bounds at q, in order
            steps = bound_steps(self.robot, self.constraints, q, self.dt, self._kinds)
            names = bound_names(steps, lb, ub, x, self.robot.joint_names)
            return LinearConstraints(np.zeros((0, x.shape[0])), np.zeros(0), np.zeros(0), lb, ub,
                                     bound_names=names).active(x)

        return Solution(x, status, residuals, active, self.method, False, elapsed, info)

    # -- fallback ------------------------------------------------------------------------------------------
    def _solve_slow(self, q: np.ndarray, start: float, compiled: float, note: str | None) -> np.ndarray:
        if self._state is None:
            self._state = State(self.robot, q, self.scene)
        else:
            self._state.update(q)
        sol = solve(self._state, self.stack, self.method, self.constraints, self.damping, self.backend, self.dt)
        if note is not None:
            sol.info["fused"] = note
            self._note_pending = False
        sol.solve_time = _elapsed(start, compiled, sol.info)  # without the kernels compiled in this step
        self._last = sol
        return sol.qdot

    def _build(self) -> None:
        robot = self.robot
        nv, model = robot.nv, robot.model
        self._model, self._data = model, model.createData()
        pin.computeJointJacobians(model, self._data, robot.q_home)
        self._oMi = _placement_rows(self._data.oMi, model.njoints)
        self._Jw = self._data.J  # a view of pinocchio's buffer, updated in place by computeJointJacobians
        rows = self._rows = FusedRows(robot, self.tasks, self.constraints)
        self._kinds = [bound_kind(c) for c in self.constraints]
        self._hierarchy: HierarchySolver | None = None
        if self.method == "hqp":  # level k: rows level_starts[k]:level_starts[k+1] (tasks are in level order)
            counts = np.concatenate([[0], np.cumsum([len(level) for level in self.levels])])
            self._level_starts = rows.task_starts[counts]
            self._hierarchy = HierarchySolver(nv, len(self.levels), WorkspaceCache(get_backend(self.backend)))
            self._no_rows = np.zeros((0, nv))
            self._no_istarts = np.zeros(len(self.levels) + 1, dtype=np.int64)
