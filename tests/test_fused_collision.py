"""The fused "wqp" step with a CollisionConstraint (dampers from the pair table, the dual active-set QP of
``solvers._dual_qp``) against the general path (each constraint's rows, daqp), on random states where several
collision rows bind; and the steps it leaves to the general path (a pair inside d_s, infeasible rows, speed
margins). The QPs are strictly convex (λ > 0), so the minimiser is unique and is compared, with the KKT
conditions of the fused answer."""

from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin
import pytest

import taskqp as tq
from taskqp.solvers import _dual_qp as dq
from taskqp.solvers.backends import INFEASIBLE, OPTIMAL, get_backend
from taskqp.solvers.problem import Problem

DT = 0.01


@functools.cache
def lwr() -> tq.Robot:
    return tq.load_robot("lwr")


def _normals(G: np.ndarray, n: int) -> np.ndarray:
    """The constraint normals n_j in the dual solver's numbering: lower bounds, upper bounds, row sides."""
    return np.vstack([np.eye(n), -np.eye(n), G, -G])


def test_dual_qp_meets_the_kkt_conditions_and_equals_daqp():
    """Random strictly convex QPs with rows (one- and two-sided) and bounds: the dual active-set answer satisfies
    stationarity, feasibility, complementarity and λ ≥ 0, and is daqp's minimiser; infeasible ones are found so."""
    rng = np.random.default_rng(11)
    daqp = get_backend("daqp")
    solved = infeasible = 0
    for _ in range(120):
        n, m = 7, int(rng.integers(1, 25))
        A = rng.normal(size=(n + 2, n))
        H = A.T @ A + 1e-3 * np.eye(n)
        f = 3.0 * rng.normal(size=n)
        G = rng.normal(size=(m, n))
        lower = rng.normal(size=m) - 1.0
        upper = np.full(m, np.inf)
        upper[::3] = lower[::3] + 2.0
        lb, ub = -rng.uniform(0.1, 1.0, n), rng.uniform(0.1, 1.0, n)
        x = -np.linalg.solve(H, f)
        lam = np.empty(2 * n + 2 * m)
        code = dq.dual_qp(H, x, G, lower, upper, lb, ub, True, lam, 200)
        ref = daqp.solve_once(H, f, G, upper, lower, lb, ub, check=False)
        if code == dq.DUAL_SOLVED:
            solved += 1
            assert ref.status == OPTIMAL
            N = _normals(G, n)
            b = np.concatenate([lb, -ub, lower, -upper])
            slack = N @ x - b
            assert np.abs(H @ x + f - N.T @ lam).max() <= 1e-10 * (1.0 + np.abs(f).max())  # stationarity
            assert lam.min() >= 0.0 and slack.min() >= -1e-10  # dual and primal feasibility
            assert np.abs(lam * np.where(np.isfinite(slack), slack, 0.0)).max() <= 1e-10  # complementarity
            assert np.abs(x - ref.x).max() <= 1e-9 * (1.0 + np.abs(x).max())
        else:
            infeasible += code == dq.DUAL_INFEASIBLE
            assert code in (dq.DUAL_INFEASIBLE, dq.DUAL_UNDECIDED) and ref.status == INFEASIBLE
    assert solved > 60 and infeasible > 20


def _scene_near_the_arm(state: tq.State, rng: np.random.Generator, count: int) -> tq.Scene:
    """Up to ``count`` spheres 5 cm in radius whose distance to the arm is 0.07–0.25 m (inside d_i, outside d_s),
    picked among candidates 0.1–0.35 m from random joint origins."""
    candidates = []
    for i in range(6 * count):
        joint = int(rng.integers(2, state.model.njoints))
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        centre = state.data.oMi[joint].translation + rng.uniform(0.1, 0.35) * direction
        candidates.append(tq.Sphere(0.05, centre, name=f"s{i}"))
    probe = tq.State(state.robot, state.q, tq.Scene(candidates))
    nearest = {s.name: np.inf for s in candidates}
    critical = probe.critical_set(np.inf)
    for name, d in zip(critical.obstacles, critical.distance, strict=True):
        nearest[name] = min(nearest[name], float(d))
    kept = [s for s in candidates if 0.07 <= nearest[s.name] <= 0.25][:count]
    return tq.Scene([tq.Sphere(0.05, s.position, name=s.name) for s in kept])


def _case(rng: np.random.Generator, count: int = 8) -> tuple[tq.State, list, list]:
    robot = lwr()
    q = robot.q_home + rng.uniform(-0.6, 0.6, robot.nv)
    state = tq.State(robot, q)
    state.scene = _scene_near_the_arm(state, rng, count)
    pose = state.frame_pose("ee")
    ee = tq.FrameTask("ee", gain=20.0)
    ee.set_target(pin.SE3(pose.rotation, pose.translation + rng.uniform(-0.3, 0.3, 3)), rng.uniform(-0.5, 0.5, 6))
    posture = tq.PostureTask(robot.q_home, gain=2.0, weight=1e-2)
    constraints = [tq.JointLimits(0.5), tq.VelocityLimits(scale=0.5), tq.CollisionConstraint(0.05, 0.3, 0.2)]
    return state, [[ee, posture]], constraints


def _fused_and_general(robot, stack, constraints, method, state):
    """The fused Problem, and one step of the same stack by it and by the general path (fused part switched off)."""
    fused = Problem(robot, stack, constraints, method, None)
    general = Problem(robot, stack, constraints, method, None)
    assert fused.fused is not None
    general.fused = None
    return fused, fused.solve(state, 1e-3, DT, None), general.solve(state, 1e-3, DT, None)


def test_fused_collision_step_equals_the_general_path_and_meets_kkt():
    """Random states with 8 spheres near the arm: the fused Problem gives the general path's q̇ (1e-12), status,
    binding rows and residuals; its multipliers satisfy the KKT conditions of the QP it solved; several collision
    rows bind at many states."""
    rng = np.random.default_rng(5)
    robot = lwr()
    nv = robot.nv
    binding, dual_steps, compared = [], 0, 0
    for _ in range(40):
        state, stack, constraints = _case(rng)
        fused, (x_f, status_f, residuals_f, active_f, _, info_f), (x_g, status_g, residuals_g, active_g, _, info_g) \
            = _fused_and_general(robot, stack, constraints, "wqp", state)
        assert status_f == status_g
        assert np.abs(x_f - x_g).max() <= 1e-12 * max(1.0, np.abs(x_g).max())
        if status_g != "ok":  # a pair inside d_s: the fused kernel left it to the general path
            assert "breached" in info_g and info_f.get("path") == info_g.get("path")
            continue
        compared += 1
        assert sorted(active_f()) == sorted(active_g())
        for name, value in residuals_g().items():
            assert residuals_f()[name] == pytest.approx(value, rel=1e-9, abs=1e-12)
        binding.append(sum(name.startswith("collision:") for name in active_f()))
        if info_f["path"] == "dual_active_set":
            dual_steps += 1
            rows = fused.fused
            assert rows is not None
            G, lower, _, _ = rows.collision_rows()
            lam = np.concatenate([rows.multipliers(), np.zeros(len(lower))])
            row_lam = lam[2 * nv:2 * nv + len(lower)]
            H, f = rows.blocks["H"], rows.blocks["f"]
            stationarity = H @ x_f + f - _normals(G, nv).T @ lam
            assert np.abs(stationarity).max() <= 1e-10 * (1.0 + np.abs(f).max())
            finite = np.isfinite(lower)
            assert (G[finite] @ x_f - lower[finite]).min() >= -1e-10 and lam.min() >= 0.0
            assert np.abs(row_lam[finite] * (G[finite] @ x_f - lower[finite])).max() <= 1e-10
    assert compared >= 30 and dual_steps >= 25
    assert sum(b >= 2 for b in binding) >= 20 and max(binding) >= 5, binding


def test_controller_with_collision_rows_equals_solve_along_a_loop():
    """A closed loop of the Controller among spheres near the arm: every step's q̇ and binding rows are those of
    tq.solve's general path at the same q; the steps are fused (info["fused"])."""
    rng = np.random.default_rng(8)
    state, stack, constraints = _case(rng, count=10)
    robot = lwr()
    controller = tq.Controller(robot, stack, constraints, dt=DT, damping=1e-3, scene=state.scene)
    assert controller.fused
    general = Problem(robot, stack, constraints, "wqp", None)
    general.fused = None
    q = state.q.copy()
    paths = set()
    for _ in range(30):
        qdot = controller.step(q)
        sol = controller.solution()
        state.update(q)
        x_g, status_g, _, active_g, _, _ = general.solve(state, 1e-3, DT, None)
        assert sol.status == status_g
        assert np.abs(qdot - x_g).max() <= 1e-12 * max(1.0, np.abs(x_g).max())
        if status_g == "ok":
            paths.add(sol.info["fused"])
            assert sorted(sol.active) == sorted(active_g())
        q = robot.integrate(q, qdot, DT)
    assert "dual_active_set" in paths


def test_steps_the_fused_kernel_leaves_to_the_general_path():
    """A pair inside d_s ("relaxed", info["breached"]), rows the velocity limits cannot meet (an obstacle
    approaching faster than the arm may move: "relaxed"), and speed margins (reaction_time > 0) are deferred
    to tq.solve by the Controller, with its statuses and diagnostics."""
    robot = lwr()
    q = robot.q_home.copy()
    state = tq.State(robot, q)
    ee = tq.FrameTask("ee", gain=10.0)
    ee.set_target(state.frame_pose("ee"))
    stack = [[ee, tq.PostureTask(robot.q_home, weight=1e-2)]]
    hand = state.frame_position("ee")
    inside = tq.Scene([tq.Sphere(0.05, hand + [0.0, 0.0, 0.06], name="inside")])
    approaching = tq.Scene([tq.Sphere(0.05, hand + [0.2, 0.0, 0.0], velocity=[-2.0, 0.0, 0.0], name="fast")])
    for scene, constraints, reason, status in (
            (inside, [tq.VelocityLimits(), tq.CollisionConstraint()], "inside the safety distance", "relaxed"),
            (approaching, [tq.VelocityLimits(scale=0.05), tq.CollisionConstraint()], "cannot all hold", "relaxed"),
            (approaching, [tq.VelocityLimits(), tq.CollisionConstraint(reaction_time=0.1)], "reaction_time", None)):
        controller = tq.Controller(robot, stack, constraints, dt=DT, scene=scene)
        assert controller.fused
        qdot = controller.step(q)
        sol = controller.solution()
        assert reason in sol.info["fused"] and sol.info["fused"].startswith("deferred: ")
        expected = tq.solve(tq.State(robot, q, scene), stack, "wqp", constraints, dt=DT, reuse=False)
        assert sol.status == expected.status and np.abs(qdot - expected.qdot).max() <= 1e-12
        if status is not None:
            assert sol.status == status
        if scene is inside:
            assert sol.info["breached"]


def test_collision_parameters_and_scene_changes_reach_the_fused_step():
    """d_i, ξ and d_s changed after a step, and a sphere added to the scene, give a fresh path's answer."""
    rng = np.random.default_rng(21)
    state, stack, constraints = _case(rng, count=6)
    robot = lwr()
    collision = constraints[-1]
    problem = Problem(robot, stack, constraints, "wqp", None)
    problem.solve(state, 1e-3, DT, None)
    collision.d_i, collision.xi, collision.d_s = 0.4, 0.1, 0.03
    scene = state.scene
    scene.add(tq.Sphere(0.05, state.frame_position("ee") + [0.0, 0.25, 0.0], name="extra"))
    state.update(state.q)
    x_f, status_f, *_ = problem.solve(state, 1e-3, DT, None)
    assert status_f == "ok"
    general = Problem(robot, stack, constraints, "wqp", None)
    general.fused = None
    x_g, status_g, *_ = general.solve(state, 1e-3, DT, None)
    assert status_f == status_g and np.abs(x_f - x_g).max() <= 1e-12 * max(1.0, np.abs(x_g).max())
    assert problem.fused is not None and problem.fused.collision_rows()[0].shape[0] == sum(
        1 for d in state.critical_set(0.4).distance if d < 0.4)


def test_hull_links_are_refined_before_the_fused_step():
    """The Panda's mesh links (exact hull distances refined up to d_i, as the damper does) give the general
    path's q̇ and binding rows through the fused kernel."""
    from taskqp.scenarios.real import load_example_robot

    robot = load_example_robot("panda")
    rng = np.random.default_rng(3)
    tool = robot.end_effectors[0]
    for _ in range(4):
        state = tq.State(robot, robot.q_home + rng.uniform(-0.4, 0.4, robot.nv))
        state.scene = _scene_near_the_arm(state, rng, 8)
        ee = tq.FrameTask(tool, gain=20.0)
        pose = state.frame_pose(tool)
        ee.set_target(pin.SE3(pose.rotation, pose.translation + rng.uniform(-0.3, 0.3, 3)))
        stack = [[ee, tq.PostureTask(robot.q_home, gain=2.0, weight=1e-2)]]
        constraints = [tq.JointLimits(0.5), tq.VelocityLimits(scale=0.5), tq.CollisionConstraint(0.05, 0.3, 0.2)]
        fused = Problem(robot, stack, constraints, "wqp", None)
        general = Problem(robot, stack, constraints, "wqp", None)
        general.fused = None
        x_f, status_f, _, active_f, _, info_f = fused.solve(state, 1e-3, DT, None)
        x_g, status_g, _, active_g, _, _ = general.solve(tq.State(robot, state.q, state.scene), 1e-3, DT, None)
        assert status_f == status_g == "ok" and info_f["path"] == "dual_active_set"
        assert np.abs(x_f - x_g).max() <= 1e-12 * max(1.0, np.abs(x_g).max())
        assert sorted(active_f()) == sorted(active_g())


def test_fused_hqp_with_collision_rows_equals_the_general_path():
    """"hqp" [ee] > [posture] with the collision rows as hard rows of every level: the fused rows handed to the
    hierarchy solver give the general path's q̇, level residuals and binding rows (Problem and Controller)."""
    rng = np.random.default_rng(9)
    robot = lwr()
    binding = 0
    for _ in range(12):
        state, stack, constraints = _case(rng)
        stack = [task for level in stack for task in level]  # two levels
        _, (x_f, status_f, _, active_f, _, info_f), (x_g, status_g, _, active_g, _, info_g) = \
            _fused_and_general(robot, stack, constraints, "hqp", state)
        assert status_f == status_g == "ok"
        assert np.abs(x_f - x_g).max() <= 1e-10 * max(1.0, np.abs(x_g).max())
        assert np.allclose(info_f["level_residuals"], info_g["level_residuals"], rtol=1e-9, atol=1e-12)
        assert sorted(active_f()) == sorted(active_g())
        binding += any(name.startswith("collision:") for name in active_f())
        controller = tq.Controller(robot, stack, constraints, dt=DT, damping=1e-3, scene=state.scene, method="hqp")
        assert np.abs(controller.step(state.q) - x_g).max() <= 1e-10 * max(1.0, np.abs(x_g).max())
        assert controller.solution().info["fused"] == "hqp"
        assert sorted(controller.solution().active) == sorted(active_g())
    assert binding >= 6
