"""``tq.solve``'s problem object runs built-in stacks (frame, posture and joint tasks under joint and velocity
limits) in the fused kernel (``solvers.fused.FusedRows``); the same problem with the fused kernel switched off
takes the general path (each task's ``write_rows``, each constraint's bounds, the weighted or hierarchical
solver). Both must give the same answer: q̇ (unique here: λ = 1e-3 makes every QP strictly convex), status,
binding rows, residuals and each task's ``last_error``."""

from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin
import pytest

import taskqp as tq
from taskqp.solvers.problem import Problem


@functools.cache
def lwr() -> tq.Robot:
    return tq.load_robot("lwr")


def _solve_both(state: tq.State, stack: list, constraints: list, method: str) -> tuple[tuple, tuple]:
    fused = Problem(state.robot, stack, constraints, method, None)
    general = Problem(state.robot, stack, constraints, method, None)
    assert fused.fused is not None
    general.fused = None
    out_fused = fused.solve(state, 1e-3, 0.001, None)
    errors = [t.last_error.copy() for level in stack for t in (level if isinstance(level, list) else [level])]
    out_general = general.solve(state, 1e-3, 0.001, None)
    return (out_fused, errors), (out_general, None)


@pytest.mark.parametrize("method", ["wqp", "hqp"])
def test_fused_problem_equals_the_general_path(method: str) -> None:
    robot = lwr()
    rng = np.random.default_rng(3)
    for trial in range(25):
        # near a limit every few trials, so that position bounds bind
        q = robot.q_home + rng.uniform(-0.6, 0.6, robot.nv)
        if trial % 3 == 0:
            j = trial % robot.nv
            q[j] = robot.q_max[j] - 1e-4
        state = tq.State(robot, q)
        pose = state.frame_pose("ee")
        ee = tq.FrameTask("ee", gain=20.0)
        ee.set_target(pin.SE3(pin.exp3(rng.uniform(-0.4, 0.4, 3)) @ pose.rotation,
                              pose.translation + rng.uniform(-0.2, 0.2, 3)), rng.uniform(-0.3, 0.3, 6))
        posture = tq.PostureTask(robot.q_home, gain=2.0, weight=1e-2)
        joint = tq.JointTask([robot.joint_names[2]], [0.3], gain=5.0, weight=0.1)
        stack = [[ee, posture, joint]] if method == "wqp" else [ee, [joint, posture]]
        constraints = [tq.JointLimits(0.5), tq.VelocityLimits(scale=0.5)]
        (fused, errors), (general, _) = _solve_both(state, stack, constraints, method)
        x_f, status_f, residuals_f, active_f, halted_f, _ = fused
        x_g, status_g, residuals_g, active_g, halted_g, _ = general
        assert status_f == status_g == "ok"
        assert np.abs(x_f - x_g).max() <= 1e-9 * max(1.0, np.abs(x_g).max())
        assert sorted(active_f()) == sorted(active_g())
        for name, value in residuals_g().items():
            assert residuals_f()[name] == pytest.approx(value, rel=1e-7, abs=1e-10)
        tasks = [ee, posture, joint] if method == "wqp" else [ee, joint, posture]
        for task, before in zip(tasks, errors, strict=True):
            assert np.allclose(before, task.last_error, atol=1e-12), task.name
        assert halted_f == halted_g


def test_fused_problem_binding_bounds_are_named_by_kind() -> None:
    robot = lwr()
    q = robot.q_home.copy()
    q[3] = robot.q_max[3] - 1e-5
    state = tq.State(robot, q)
    ee = tq.FrameTask("ee", gain=50.0)
    pose = state.frame_pose("ee")
    ee.set_target(pin.SE3(pose.rotation, pose.translation + np.array([0.3, -0.3, 0.2])))
    sol = tq.solve(state, [ee], "wqp", [tq.JointLimits(0.5), tq.VelocityLimits(scale=0.1)], dt=0.001)
    assert sol.status == "ok"
    assert sol.active, "a far target under tight velocity limits must bind some bound"
    assert all(name.split(":")[0] in ("position limit", "velocity limit") for name in sol.active)
    assert any(name.startswith("velocity limit:") for name in sol.active)


def test_unfusable_stacks_keep_the_general_path() -> None:
    robot = lwr()
    state = tq.State(robot, robot.q_home, tq.Scene([tq.Sphere(0.05, [0.5, 0.0, 0.5], "s")]))

    class Shifted(tq.FrameTask):
        def feedforward(self, state: tq.State) -> np.ndarray:
            return super().feedforward(state) + 0.1

    two = [tq.CollisionConstraint(0.05, 0.3), tq.CollisionConstraint(0.02, 0.2)]
    for method, stack, constraints in (("wqp", [Shifted("ee")], []), ("wqp", [tq.FrameTask("ee")], two),
                                       ("wqp", [tq.FrameTask("ee")], [tq.AccelerationLimits()])):
        assert Problem(robot, stack, constraints, method, None).fused is None
        assert tq.solve(state, stack, method, constraints, dt=0.001).status in ("ok", "relaxed", "unprotected")
