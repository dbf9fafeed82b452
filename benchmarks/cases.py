"""Timed cases: one control step each (state update from the new q, target update, solve, integration).

Every case keeps its own configuration, solver objects and position along the trajectory, so that the
harness can interleave them (a few steps of each case in turn) and each still runs a continuous control loop.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

import taskqp as tq

from . import scenario as scen

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass
class Case:
    """A named timed step. ``floor`` is the key of the native-floor case this one is compared with."""

    case: str            # "a" (pose + posture + limits), "b" (+ collision), "c" (hqp), "d" (floor), "f" (foundation)
    library: str
    method: str
    backend: str
    obstacles: int
    step: Callable[[], None]
    floor: str | None = None
    note: str = ""
    qdot: Callable[[], np.ndarray] | None = None  # last joint velocity, for sanity checks
    failures: Callable[[], int] | None = None      # steps the library could not solve (peers: NoSolutionFound)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def key(self) -> str:
        return f"{self.case}|{self.library}|{self.method}|{self.backend}|{self.obstacles}"


def _limits() -> list[tq.constraints.Constraint]:
    return [tq.JointLimits(scen.LIMIT_GAIN, a_max=np.inf), tq.VelocityLimits()]  # no braking: as mink, pink, placo


# -- taskqp --------------------------------------------------------------------------------------------------
class TaskqpLoop:
    """taskqp control loop: ``state.update(q)``, ``set_target``, ``tq.solve``, ``robot.integrate``."""

    def __init__(self, sc: scen.Scenario, method: str, n_spheres: int = 0, constraints: list | None = None,
                 backend: str | None = None, stack: str = "pose+posture", feedforward: bool = True,
                 robust: bool = True) -> None:
        self.sc = sc
        self.robust = robust  # False: the closed forms' exact inverses (the cost of the robust ones, issue 16)
        self.robot = sc.robot
        self.q = sc.q_home.copy()
        self.state = tq.State(self.robot, self.q, sc.scene(n_spheres))
        self.method, self.backend = method, backend
        self.constraints = constraints if constraints is not None else []
        self.feedforward = feedforward
        self.k = 0
        self.ee = tq.FrameTask(sc.tool, gain=scen.GAIN_EE)
        self.posture = tq.PostureTask(sc.q_home, gain=scen.GAIN_POSTURE, weight=scen.WEIGHT_POSTURE)
        self.position = self.orientation = None
        if stack == "pose+posture":
            self.stack: list = [[self.ee, self.posture]]
        elif stack == "ex":  # [[ee, posture], avoid]: avoidance in the null space of the main level
            self.stack = [[self.ee, self.posture], tq.AvoidanceTask(d_m=0.2, d_i=0.4, v_o=0.3)]
        elif stack == "ex-pose":  # [ee, avoid]
            self.stack = [self.ee, tq.AvoidanceTask(d_m=0.2, d_i=0.4, v_o=0.3)]
        elif stack == "hqp2":
            self.stack = [self.ee, self.posture]
        elif stack == "hqp3":
            self.position = tq.PositionTask(sc.tool, gain=scen.GAIN_EE)
            self.orientation = tq.OrientationTask(sc.tool, gain=scen.GAIN_EE)
            self.orientation.set_target(sc.home.rotation)
            self.stack = [self.position, self.orientation, self.posture]
        elif stack == "hqp3-avoid":  # hard-ish avoidance above the pose above the posture
            self.stack = [tq.AvoidanceTask(d_m=0.2, d_i=0.4, v_o=0.3, inequality=True), self.ee, self.posture]
        else:
            raise ValueError(f"unknown stack {stack!r}")
        self.sol: tq.Solution | None = None

    def step(self) -> None:
        """One control step."""
        k = self.k % self.sc.samples
        self.k += 1
        self.state.update(self.q)
        twist = self.sc.twists[k] if self.feedforward else None
        if self.position is not None:
            self.position.set_target(self.sc.positions[k], twist[:3] if twist is not None else None)
        else:
            self.ee.set_target(self.sc.poses[k], twist)
        sol = tq.solve(self.state, self.stack, self.method, constraints=self.constraints, damping=scen.DAMPING,
                       backend=self.backend, dt=scen.DT, robust=self.robust)
        self.sol = sol
        self.q = self.robot.integrate(self.q, sol.qdot, scen.DT)

    def last_qdot(self) -> np.ndarray:
        return np.zeros(self.robot.nv) if self.sol is None else self.sol.qdot


class FusedLoop(TaskqpLoop):
    """The same loop through ``tq.Controller``: ``set_target``, ``controller.step(q, integrate=True)`` (kinematics,
    rows, solve and integration fused). A stack the controller cannot fuse runs ``tq.solve`` inside it (``fused``
    False)."""

    def __init__(self, sc: scen.Scenario, method: str, n_spheres: int = 0, constraints: list | None = None,
                 stack: str = "pose+posture") -> None:
        super().__init__(sc, method, n_spheres, constraints, None, stack)
        self.controller = tq.Controller(self.robot, self.stack, self.constraints, dt=scen.DT, damping=scen.DAMPING,
                                        scene=self.state.scene, method=method)
        self.qdot = np.zeros(self.robot.nv)

    def step(self) -> None:
        """One control step."""
        k = self.k % self.sc.samples
        self.k += 1
        twist = self.sc.twists[k] if self.feedforward else None
        if self.position is not None:
            self.position.set_target(self.sc.positions[k], twist[:3] if twist is not None else None)
        else:
            self.ee.set_target(self.sc.poses[k], twist)
        self.qdot, self.q = self.controller.step(self.q, integrate=True)

    def last_qdot(self) -> np.ndarray:
        return self.qdot


class StateLoop:
    """``State.update(q)`` + ``critical_points(influence)`` along recorded configurations."""

    def __init__(self, robot: tq.Robot, scene: tq.Scene, qs: np.ndarray, influence: float = 0.4,
                 self_collision: bool = False) -> None:
        self.state = tq.State(robot, qs[0], scene, self_collision=self_collision)
        self.qs = list(qs)
        self.influence = influence
        self.k = 0
        self.count = 0

    def step(self) -> None:
        """One update and the critical points."""
        q = self.qs[self.k % len(self.qs)]
        self.k += 1
        self.state.update(q)
        self.count = len(self.state.critical_points(self.influence))


# -- pink ----------------------------------------------------------------------------------------------------
class PinkLoop:
    """pink: ``configuration.update(q)``, ``set_target``, ``solve_ik``, ``configuration.integrate``."""

    def __init__(self, sc: scen.Scenario, backend: str, n_spheres: int = 0) -> None:
        import pink
        from pink.barriers import SelfCollisionBarrier
        from pink.limits import ConfigurationLimit, VelocityLimit

        self._pink = pink
        self.sc = sc
        self.backend = backend
        self.model = pin.buildModelFromUrdf(str(scen.urdf_path()))
        self.q = sc.q_home.copy()
        self.barriers: list = []
        if n_spheres:
            geom = scen.pin_collision_model(self.model, sc.spheres[:n_spheres])
            self.conf = pink.Configuration(self.model, self.model.createData(), self.q, collision_model=geom)
            pairs = len(geom.collisionPairs)
            gain = scen.XI / (scen.D_I - scen.D_S)
            self.barriers = [SelfCollisionBarrier(pairs, gain=gain, safe_displacement_gain=0.0, d_min=scen.D_S)]
        else:
            self.conf = pink.Configuration(self.model, self.model.createData(), self.q)
        self.limits = [ConfigurationLimit(self.model, scen.LIMIT_GAIN), VelocityLimit(self.model)]
        self.ee = pink.tasks.FrameTask("ee", position_cost=1.0, orientation_cost=1.0, gain=scen.GAIN_EE * scen.DT)
        self.posture = pink.tasks.PostureTask(cost=float(np.sqrt(scen.WEIGHT_POSTURE)),
                                              gain=scen.GAIN_POSTURE * scen.DT)
        self.posture.set_target(sc.q_home)
        self.tasks = [self.ee, self.posture]
        self.k = 0
        self.v = np.zeros(self.model.nv)
        self.failures = 0  # steps where solve_ik raised NoSolutionFound (the loop then holds still)
        self._no_solution = pink.exceptions.NoSolutionFound

    def velocity(self, q: np.ndarray, target: pin.SE3) -> np.ndarray:
        """pink's velocity at ``q`` for ``target`` (no time stepping)."""
        self.conf.update(q)
        self.ee.set_target(target)
        return self._pink.solve_ik(self.conf, self.tasks, scen.DT, solver=self.backend, damping=scen.DAMPING ** 2,
                                   limits=self.limits, barriers=self.barriers or None, safety_break=False)

    def step(self) -> None:
        """One control step."""
        k = self.k % self.sc.samples
        self.k += 1
        self.conf.update(self.q)
        self.ee.set_target(self.sc.poses[k])
        try:
            v = self._pink.solve_ik(self.conf, self.tasks, scen.DT, solver=self.backend, damping=scen.DAMPING ** 2,
                                    limits=self.limits, barriers=self.barriers or None, safety_break=False)
        except self._no_solution:
            self.failures += 1
            v = np.zeros(self.model.nv)
        self.v = v
        self.q = self.conf.integrate(v, scen.DT)


# -- mink ----------------------------------------------------------------------------------------------------
class MinkLoop:
    """mink (MuJoCo): ``configuration.update(q)``, ``set_target``, ``solve_ik``, ``configuration.integrate``."""

    def __init__(self, sc: scen.Scenario, backend: str, n_spheres: int = 0) -> None:
        import mink

        self._mink = mink
        self.sc = sc
        self.backend = backend
        self.model = scen.mujoco_model(sc.spheres[:n_spheres], sc.urdf)
        self.conf = mink.Configuration(self.model)
        self.q = sc.q_home.copy()
        self.conf.update(self.q)
        joints = [self.model.joint(j).name for j in range(self.model.njnt)]
        self.limits: list = [mink.ConfigurationLimit(self.model, gain=scen.LIMIT_GAIN),
                             mink.VelocityLimit(self.model, dict(zip(joints, sc.robot.v_max, strict=True)))]
        if n_spheres:
            robot_geoms = [self.model.geom(g).name for g in range(self.model.ngeom)
                           if self.model.geom(g).name.startswith("robot_")]
            spheres = [f"sphere_{k}" for k in range(n_spheres)]
            self.collision = mink.CollisionAvoidanceLimit(
                self.model, [(robot_geoms, spheres)], gain=scen.XI * scen.DT ** 2 / (scen.D_I - scen.D_S),
                minimum_distance_from_collisions=scen.D_S, collision_detection_distance=scen.D_I)
            self.limits.append(self.collision)
        self.ee = mink.FrameTask(sc.tool, "body", position_cost=1.0, orientation_cost=1.0, gain=scen.GAIN_EE * scen.DT)
        self.posture = mink.PostureTask(self.model, cost=float(np.sqrt(scen.WEIGHT_POSTURE)),
                                        gain=scen.GAIN_POSTURE * scen.DT)
        self.posture.set_target(sc.q_home)
        self.tasks = [self.ee, self.posture]
        self.targets = [mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(p.rotation), p.translation)
                        for p in sc.poses]
        self.k = 0
        self.v = np.zeros(self.model.nv)
        self.failures = 0  # steps where solve_ik raised NoSolutionFound (the loop then holds still)
        self._no_solution = mink.exceptions.NoSolutionFound

    def target(self, pose: pin.SE3) -> Any:
        """A pinocchio pose as a mink SE3."""
        return self._mink.SE3.from_rotation_and_translation(self._mink.SO3.from_matrix(pose.rotation),
                                                            pose.translation)

    def velocity(self, q: np.ndarray, target: pin.SE3) -> np.ndarray:
        """mink's velocity at ``q`` for ``target`` (no time stepping)."""
        self.conf.update(q)
        self.ee.set_target(self.target(target))
        return self._mink.solve_ik(self.conf, self.tasks, scen.DT, solver=self.backend, damping=scen.DAMPING ** 2,
                                   limits=self.limits)

    def step(self) -> None:
        """One control step."""
        k = self.k % self.sc.samples
        self.k += 1
        self.conf.update(self.q)
        self.ee.set_target(self.targets[k])
        try:
            v = self._mink.solve_ik(self.conf, self.tasks, scen.DT, solver=self.backend, damping=scen.DAMPING ** 2,
                                    limits=self.limits)
        except self._no_solution:
            self.failures += 1
            v = np.zeros(self.model.nv)
        self.v = v
        self.q = self.conf.integrate(v, scen.DT)


# -- the native floor ----------------------------------------------------------------------------------------
class FloorLoop:
    """Only native calls: ``computeJointJacobians`` + frame placement + frame Jacobian, optionally
    ``updateGeometryPlacements`` + ``computeDistances`` on the same (link, sphere) pairs, and ``qp_calls``
    ``daqp.solve`` on the same QP (H, f, A, bounds built in numpy beforehand, from taskqp's problem at home)."""

    def __init__(self, robot: tq.Robot, urdf: str, frame: str, qs: np.ndarray, spheres: np.ndarray,
                 qp: tuple[np.ndarray, ...] | None, qp_calls: int = 1, distances: bool = True,
                 frame_jacobian: bool = True) -> None:
        import daqp

        self._daqp_solve = daqp.solve
        self.model = pin.buildModelFromUrdf(urdf)
        self.data = self.model.createData()
        self.fid = self.model.getFrameId(frame)
        self.qs = list(qs)
        self.k = 0
        self.geom = None
        if distances and len(spheres):
            self.geom = scen.pin_collision_model(self.model, spheres, urdf)
            self.gdata = pin.GeometryData(self.geom)
        self.qp = qp
        self.qp_calls = qp_calls if qp is not None else 0
        self.frame_jacobian = frame_jacobian
        self.x = None

    def step(self) -> None:
        """The native calls of one step."""
        q = self.qs[self.k % len(self.qs)]
        self.k += 1
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacement(model, data, self.fid)
        if self.frame_jacobian:
            pin.getFrameJacobian(model, data, self.fid, _LWA)
        if self.geom is not None:
            pin.updateGeometryPlacements(model, data, self.geom, self.gdata)
            pin.computeDistances(self.geom, self.gdata)
        if self.qp_calls:
            H, f, A, bu, bl, sense = self.qp  # type: ignore[misc]
            solve = self._daqp_solve
            for _ in range(self.qp_calls):
                self.x = solve(H, f, A, bu, bl, sense)


def floor_qp(sc: scen.Scenario, n_spheres: int) -> tuple[np.ndarray, ...]:
    """taskqp's "wqp" QP at home for the first target (pose + posture + limits, plus the collision rows against
    ``n_spheres`` spheres padded to every candidate pair) as daqp arrays (H, f, A, bupper, blower, sense)."""
    robot, q = sc.robot, sc.q_home
    state = tq.State(robot, q, sc.scene(n_spheres))
    ee = tq.FrameTask("ee", gain=scen.GAIN_EE)
    ee.set_target(sc.poses[0], sc.twists[0])
    t = ee.evaluate(state)
    nv = robot.nv
    H = t.jacobian.T @ t.jacobian + (scen.WEIGHT_POSTURE + scen.DAMPING ** 2) * np.eye(nv)
    f = -(t.jacobian.T @ t.velocity)
    scale = scen.LIMIT_GAIN / scen.DT
    lb = np.maximum(np.minimum(scale * (robot.q_min - q), 0.0), -robot.v_max)
    ub = np.minimum(np.maximum(scale * (robot.q_max - q), 0.0), robot.v_max)
    rows = state.pair_count() if n_spheres else 0
    A = np.zeros((rows, nv))
    lower = np.full(rows, -np.inf)
    if n_spheres:
        cs = state.critical_set(scen.D_I)
        A[:len(cs)] = cs.jacobian_1d
        lower[:len(cs)] = -scen.XI * (cs.distance - scen.D_S) / (scen.D_I - scen.D_S)
    bu = np.concatenate([ub, np.full(rows, np.inf)])
    bl = np.concatenate([lb, lower])
    return (np.ascontiguousarray(H), f, A, bu, bl, np.zeros(nv + rows, dtype=np.intc))
