"""A robot with one joint (pinocchio hands its joint Jacobians back as a 6-vector): State, critical points and
collision rows work, with distances equal to the closed-form ones and Jacobians equal to finite differences."""

from __future__ import annotations

import numpy as np
import pytest

import taskqp as tq

URDF = """<robot name="one"><link name="base"/>
<link name="arm"><collision><origin xyz="0.25 0 0" rpy="0 1.5707963267948966 0"/>
<geometry><cylinder radius="0.04" length="0.5"/></geometry></collision></link>
<joint name="j1" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
<limit lower="-2" upper="2" velocity="1" effort="1"/></joint>
<link name="tool"><collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link>
<joint name="tool_joint" type="fixed"><parent link="arm"/><child link="tool"/><origin xyz="0.6 0 0"/></joint>
</robot>"""


def _rotation(q: float) -> np.ndarray:
    c, s = np.cos(q), np.sin(q)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _expected(q: float, centre: np.ndarray, radius: float) -> dict[str, float]:
    """Closed-form distances (m) of the sphere to the arm's capsule (axis 0..0.5 m along x) and the tool box."""
    local = _rotation(q).T @ centre
    on_axis = np.array([np.clip(local[0], 0.0, 0.5), 0.0, 0.0])
    in_box = np.clip(local - [0.6, 0.0, 0.0], -0.05, 0.05) + [0.6, 0.0, 0.0]
    return {"arm": np.linalg.norm(local - on_axis) - 0.04 - radius, "tool": np.linalg.norm(local - in_box) - radius}


@pytest.fixture(scope="module")
def robot(tmp_path_factory) -> tq.Robot:
    path = tmp_path_factory.mktemp("one") / "one.urdf"
    path.write_text(URDF)
    return tq.Robot.from_urdf(path, end_effectors=["tool"])


def test_one_joint_state_distances_and_jacobians(robot):
    assert robot.nq == robot.nv == 1
    ball = tq.Sphere(0.05, [0.3, 0.35, 0.02], name="ball")
    state = tq.State(robot, np.array([0.4]), tq.Scene([ball]))
    assert state.frame_jacobian("tool").shape == (6, 1)
    for q in (-0.3, 0.4, 1.1):
        state.update(np.array([q]))
        points = {cp.link: cp for cp in state.critical_points(1.0)}
        assert set(points) == {"arm", "tool"}
        for link, distance in _expected(q, ball.position, ball.radius).items():
            cp = points[link]
            assert cp.distance == pytest.approx(distance, abs=1e-9)
            assert cp.jacobian.shape == (3, 1) and cp.jacobian_1d.shape == (1, 1)
            # the robot point fixed to its link, moved by a small joint step
            h = 1e-6
            moved = _rotation(q + h) @ _rotation(q).T @ cp.point_robot
            assert np.allclose(cp.jacobian[:, 0], (moved - cp.point_robot) / h, atol=1e-6)


def test_one_joint_collision_rows(robot):
    """The damper keeps one finite row per pair within d_i (one column: the one joint)."""
    state = tq.State(robot, np.array([0.4]), tq.Scene([tq.Sphere(0.05, [0.3, 0.35, 0.02], name="ball")]))
    G, lower, _, names = tq.CollisionConstraint(d_s=0.05, d_i=0.5).damper(state)
    assert G.shape == (2, 1) and np.all(np.isfinite(lower)) and np.all(np.isfinite(G))
    assert sorted(names) == ["collision:arm-ball", "collision:tool-ball"]


def test_speed_margin_rows_of_a_hull_link_are_exact(robot):
    """With ``reaction_time`` the damper's influence grows per pair (d_i + m); a hull link (the tool box) beyond
    d_i but within d_i + m enters with its exact distance, not its containing capsule's (smaller) one.
    Ball approaching along −y at 1 m/s, T_r = 0.2 s, no previous q̇: m = 0.2 m, the box face 0.3 m away."""
    ball = tq.Sphere(0.05, [0.6, 0.4, 0.0], velocity=[0.0, -1.0, 0.0], name="ball")
    state = tq.State(robot, np.array([0.0]), tq.Scene([ball]))
    d_s, d_i, xi = 0.05, 0.2, 0.5
    _, lower, _, names = tq.CollisionConstraint(d_s=d_s, d_i=d_i, xi=xi, reaction_time=0.2).damper(state)
    row = list(names).index("collision:tool-ball")
    exact, margin, approach = 0.3, 0.2, 1.0
    assert lower[row] == pytest.approx(-xi * (exact - d_s - margin) / (d_i - d_s) + approach, abs=1e-9)


@pytest.mark.parametrize("method", ["wqp", "hqp", "dls"])
def test_one_joint_robot_solves_a_tool_task(robot: tq.Robot, method: str) -> None:
    """The tool's y position follows its target (the one joint turns the tool about z): every method solves the
    1-column problem, and the closed loop converges."""
    state = tq.State(robot, np.array([0.0]))
    task = tq.PositionTask("tool", gain=5.0, axes="y")
    task.set_target(np.array([0.6, 0.3, 0.0]))
    constraints = [tq.JointLimits(), tq.VelocityLimits()] if method != "dls" else []
    q = np.array([0.0])
    for _ in range(400):
        state.update(q)
        sol = tq.solve(state, [task], method, constraints, dt=0.01)
        assert sol.status == "ok" and sol.qdot.shape == (1,)
        q = robot.integrate(q, sol.qdot, 0.01)
    assert state.frame_position("tool")[1] == pytest.approx(0.3, abs=1e-3)
