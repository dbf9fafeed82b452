"""``tq.Controller``: a control loop's "wqp" step fused into two compiled calls ("hqp": the same rows, then the
hierarchy solver).

``Controller(robot, stack, constraints, dt).step(q)`` returns the joint velocity q̇ (rad/s) that
``tq.solve(State(robot, q), stack, "wqp", constraints, dt=dt)`` returns, computed as pinocchio's joint kinematics
(``computeJointJacobians``, one call) and one numba kernel (``solvers._fused_kernels.fused_wqp``) that derives the
frame placements and world-aligned Jacobians, writes every task's rows and the joint bounds, and solves the QP:
the unconstrained minimiser (Cholesky), else an exact active-set method on the box bounds. With a
CollisionConstraint the step is ``State.update`` (kinematics and the pair table) and the same kernel, which also
writes the velocity dampers from the pair table and, when a row or bound binds, solves the QP by a dual
active-set method (``solvers._dual_qp``).

The tasks' and constraints' parameters are pushed, not pulled: each write bumps the object's parameter version
and a frame task's ``set_target`` writes its target into the kernel's parameters directly, so a step reads only
version counters (``solvers.fused.FusedRows.refresh``). ``step(q, integrate=True)`` also returns q ⊕ q̇ dt,
computed in the same kernel for revolute and prismatic joints.

With ``method="hqp"`` the kernel writes the rows and bounds only, and the hierarchy solver of ``tq.solve``
(``HierarchySolver``: compiled closed-form levels, daqp where a level's bounds bind) takes them: one kinematics
call, one fused kernel, then the hierarchy's own calls.

What it fuses: tasks FrameTask / PositionTask / OrientationTask, PostureTask and JointTask (their own row
methods, not a subclass's), constraints JointLimits, VelocityLimits and one CollisionConstraint without
``reaction_time`` or ``lookahead`` ("hqp": its rows are hard rows of the hierarchy), a robot with nq = nv. A
stack it cannot fuse is solved by ``tq.solve`` every step, with ``info["fused"] = "fell back: <why>"`` on the first
step. A step the kernel cannot decide (contradictory bounds or collision rows, which ``tq.solve`` relaxes; a
collision pair inside d_s, which it reports; λ = 0 with rank-deficient rows; a task parameter not in its
canonical array form; an active-set method not concluding) is handed to
``tq.solve`` for that step, ``info["fused"] = "deferred: <why>"``, so statuses and errors are those of
``tq.solve``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any, Literal, overload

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
from .solvers.fused import FusedRows, unfusable_reason
from .solvers.hqp import HierarchySolver
from .solvers.problem import _RANK_TOL, FUSED_PATHS, bound_kind, fused_active, normalize_stack
from .state import State, _copy_placement_rows, _placement_rows
from .tasks.base import Task

_EMPTY = np.zeros(0)
_FLOAT = np.dtype(np.float64)
#: pinocchio joints whose configuration space is a vector space (q ⊕ v = q + v).
_VECTOR_SPACE_JOINTS = frozenset(("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned",
                                  "JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned"))


class Controller:
    """A fused "wqp" control step for one robot, stack and constraint set (see the module docstring).

    Args:
        robot: the robot.
        stack: tasks as for ``tq.solve`` (for "wqp" every task is one weighted level).
        constraints: JointLimits, VelocityLimits and a CollisionConstraint are fused; others make the
            controller fall back.
        dt: control period (s), used by the constraints.
        damping: λ of λ²‖q̇‖² (default ``tq.solve``'s for "wqp").
        backend: QP backend of the fallback ``tq.solve`` calls.
        scene: obstacles (of the CollisionConstraint's rows; the State of the fallback steps).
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
        # the last step: its Solution (tq.solve answered), or (q̇, kernel code or info, start and end times (s),
        # compile seconds before and after) from which solution() builds one
        self._last: tuple[np.ndarray, Any, float, float, float, float] | Solution | None = None
        self._shape = (robot.nq,)
        self.fell_back = unfusable_reason(robot, self.tasks, self.constraints)
        self._note_pending = self.fell_back is not None
        if self.fell_back is None:
            self._build()

    # -- public ------------------------------------------------------------------------------------------------
    @property
    def fused(self) -> bool:
        """True when the stack and constraints run in the fused kernel (else every step calls ``tq.solve``)."""
        return self.fell_back is None

    @overload
    def step(self, q: np.ndarray, integrate: Literal[False] = False) -> np.ndarray: ...

    @overload
    def step(self, q: np.ndarray, integrate: Literal[True]) -> tuple[np.ndarray, np.ndarray]: ...

    def step(self, q: np.ndarray, integrate: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Joint velocity q̇ (rad/s) at configuration q (rad): the answer of ``tq.solve(..., "wqp")``.

        ``integrate=True`` returns (q̇, q ⊕ q̇ dt): the next configuration, computed in the fused kernel as
        q + q̇ dt where every joint is revolute or prismatic (else, and on the steps ``tq.solve`` answers,
        ``robot.integrate``)."""
        start, compiled = time.perf_counter(), _jit.compile_seconds()
        if not (type(q) is np.ndarray and q.dtype is _FLOAT and q.shape == self._shape):
            q = self.robot.check_q(q)
        if self.fell_back is not None:
            qdot = self._solve_slow(q, start, compiled, f"fell back: {self.fell_back}" if self._note_pending
                                    else None)
            return (qdot, self.robot.integrate(q, qdot, self.dt)) if integrate else qdot
        self._last_q = q
        rows = self._rows
        why = rows.refresh(q, self._model, self._data)
        if why is not None:
            qdot = self._solve_slow(q, start, compiled, f"deferred: {why}")
            return (qdot, self.robot.integrate(q, qdot, self.dt)) if integrate else qdot
        state = self._collision_state
        if state is not None:  # kinematics and the pair table, then the kernel with the collision rows
            state.update(q)
            placements = state._placements
            code = rows.run_state(state, placements if placements is not None else
                                  _copy_placement_rows(state.data.oMi), self.dt, self._lam2, self._solve_in_kernel)
        else:
            pin.computeJointJacobians(self._model, self._data, q)
            oMi = self._oMi if self._oMi is not None else _copy_placement_rows(self._data.oMi)
            code = fk.fused_wqp(q, oMi, self._Jw, self._ints, self._floats, self._work, self.dt, self._lam2,
                                self._solve_in_kernel)
        if code == kern.SOLVED or code == fk.SOLVED_ACTIVE_SET or code == fk.SOLVED_DUAL:
            x = self._x.copy()
            self._last = (x, code, start, time.perf_counter(), compiled, _jit.compile_seconds())
            if integrate:
                return x, (self._q_next.copy() if self._vector_space else self.robot.integrate(q, x, self.dt))
            return x
        qdot = self._finish(q, code, start, compiled)
        return (qdot, self.robot.integrate(q, qdot, self.dt)) if integrate else qdot

    def _finish(self, q: np.ndarray, code: int, start: float, compiled: float) -> np.ndarray:
        """The steps the kernel does not answer alone: "hqp" (the hierarchy on the fused rows), an error, or a
        step deferred to ``tq.solve``."""
        rows = self._rows
        if code == fk.ROWS_READY and self._hierarchy is not None:  # "hqp": the hierarchy's compiled levels on the
            lb, ub = rows.lb, rows.ub                                 # fused rows (daqp where needed)
            G, lower, upper = rows.collision_views()  # the collision rows: hard rows of every level
            run = self._hierarchy.run(rows.Jr, rows.vel, rows.w, self._level_starts, self._lam2, _RANK_TOL, lb,
                                      ub, kern.box_state(lb, ub) == kern.BOX_OK, G, lower, upper,
                                      self._no_rows, _EMPTY, _EMPTY, self._no_istarts)
            if run.status == OPTIMAL:
                x = run.x.copy()  # the caller's: the next step does not change it
                outcome = {"fused": "hqp", "paths": run.info["paths"]}
                if "bound_excess" in run.info:
                    outcome["bound_excess"] = run.info["bound_excess"]
                self._last = (x, outcome, start, time.perf_counter(), compiled, _jit.compile_seconds())
                return x
            return self._solve_slow(q, start, compiled,
                                    f"deferred: the hierarchy ended {run.status!r} (tq.solve diagnoses it)")
        if code == fk.BAD_Q:
            self.robot.check_q(q)  # raises, naming the problem
            raise InvalidInputError(f"Controller.step: q must be finite, received {q}")  # pragma: no cover
        if code == kern.NOT_FINITE:
            raise InvalidInputError(f"Controller.step: NaN or inf in the rows of the tasks {rows.non_finite_tasks()} "
                                    f"(check their targets, gains and feed-forward velocities)")
        why = {kern.NOT_PD: "the normal matrix is singular (damping 0 with rank-deficient rows)",
               fk.EMPTY_BOX: "the joint bounds do not intersect (tq.solve relaxes them)",
               fk.BREACHED: "a collision pair is inside the safety distance d_s (tq.solve reports it)",
               fk.INFEASIBLE: "the collision rows and the joint bounds cannot all hold (tq.solve relaxes them)",
               fk.UNDECIDED: "the active-set method did not conclude (tq.solve's QP solver takes it)"}[code]
        return self._solve_slow(q, start, compiled, f"deferred: {why}")

    def solution(self) -> Solution:
        """The last step as a ``Solution`` (status, residuals per task, binding bounds, ``info["fused"]``)."""
        if self._last is None:
            raise InvalidInputError("Controller.solution: call step(q) first")
        last = self._last
        if isinstance(last, Solution):
            return last
        x, outcome, start, end, compiled_before, compiled_after = last
        info: dict[str, Any] = (dict(outcome) if isinstance(outcome, dict) else {"fused": FUSED_PATHS[outcome]})
        spent = compiled_after - compiled_before
        if spent > 0.0:  # kernels compiled in this step: not solve time (as tq.solve reports it)
            info["compile_seconds"] = spent
        elapsed = max(end - start - spent, 0.0)
        status = "ok"
        rows = self._rows
        norms = np.empty(len(self.tasks))
        kern.residual_norms(rows.Jr, rows.vel, rows.task_starts, x, norms)
        residuals = {t.name: float(n) for t, n in zip(self.tasks, norms, strict=True)}
        # the kernel's rows and bounds of this step (its buffers hold them until the next step), copied now
        active = fused_active(rows, self._last_q, x, self.dt, self._kinds)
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
        # with a CollisionConstraint: a State for the pair table, updated every step (and used by the fallback)
        self._collision_state: State | None = None
        if rows.collision is not None:
            self._state = self._collision_state = State(robot, robot.q_home, self.scene)
        self._ints, self._floats, self._work = rows.arguments
        self._x, self._q_next = rows.x, rows.q_next
        self._solve_in_kernel = self.method == "wqp"
        # q ⊕ q̇ dt = q + q̇ dt for every joint (revolute, prismatic: nq = nv = 1), computed in the kernel
        self._vector_space = all(model.joints[j].shortname() in _VECTOR_SPACE_JOINTS for j in range(1, model.njoints))
        self._kinds = [bound_kind(c) for c in self.constraints]
        self._hierarchy: HierarchySolver | None = None
        if self.method == "hqp":  # level k: rows level_starts[k]:level_starts[k+1] (tasks are in level order)
            counts = np.concatenate([[0], np.cumsum([len(level) for level in self.levels])])
            self._level_starts = rows.task_starts[counts]
            self._hierarchy = HierarchySolver(nv, len(self.levels), WorkspaceCache(get_backend(self.backend)))
            self._no_rows = np.zeros((0, nv))
            self._no_istarts = np.zeros(len(self.levels) + 1, dtype=np.int64)
