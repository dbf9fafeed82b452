"""Real arms from example-robot-data (Franka Panda, UR5, UFactory xArm7), with their collision meshes.

Each arm is loaded once per module. Checked: the loader's conventions (name, tool frame, locked fingers, SRDF
pairs, a non-singular home), the exact hull distances against coal on the original meshes (distance, closest
points), the critical-point Jacobians against finite differences, and short closed loops with ``hqp`` + joint
and velocity limits + ``CollisionConstraint`` among static spheres (no d_s breach, no limit excess).
"""

from __future__ import annotations

import warnings

import coal
import numpy as np
import pinocchio as pin
import pytest

import taskqp as tq
from taskqp.scenarios.real import example_robot_data_dir, load_example_robot

D_S, D_I = 0.05, 0.3


@pytest.fixture(scope="module")
def arms() -> dict[str, tq.Robot]:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no pinocchio UserWarning (package_dirs passed by keyword)
        return {name: load_example_robot(name) for name in ("panda", "ur5", "xarm7")}


def test_loader_conventions(arms):
    panda = arms["panda"]
    assert panda.name == "panda" and arms["ur5"].name == "ur5"
    assert panda.nq == 7 and "panda_finger_joint1" not in panda.joint_names  # fingers locked
    assert panda.end_effectors == ["panda_hand_tcp"]
    meshes = [s for s in panda.links if "finger" not in s.name]
    assert len(meshes) == 9 and all(s.hull is not None and s.hull.exact for s in meshes)  # convex meshes: exact
    fingers = [s for s in panda.links if "finger" in s.name]
    assert len(fingers) == 2 and not any(s.hull.exact for s in fingers)  # 4 boxes each, merged into one hull
    assert frozenset(("panda_link5", "panda_link7")) in panda.ignored_pairs  # read from the SRDF
    for robot in arms.values():  # the default home is not singular for the tool
        J = pin.computeFrameJacobian(robot.model, robot.model.createData(), robot.q_home,
                                     robot.frame_id(robot.end_effectors[0]), pin.LOCAL_WORLD_ALIGNED)
        assert np.linalg.svd(J, compute_uv=False)[min(6, robot.nv) - 1] > 1e-3


def _coal_link_distance(robot: tq.Robot, state: tq.State, link: str, sphere: tq.Sphere) -> tuple[float, np.ndarray]:
    """coal's distance from the original collision geometry (BVH meshes, boxes) of ``link`` to ``sphere``."""
    best, point = np.inf, np.zeros(3)
    seen = set()
    for shape in robot.links:
        if shape.name != link or shape.geometry_index in seen:
            continue
        seen.add(shape.geometry_index)
        obj = robot.collision_model.geometryObjects[shape.geometry_index]
        result = coal.DistanceResult()
        d = coal.distance(obj.geometry, coal.Transform3s(state.data.oMi[shape.joint] * obj.placement),
                          coal.Sphere(sphere.radius), coal.Transform3s(np.eye(3), sphere.position),
                          coal.DistanceRequest(), result)
        if d < best:
            best, point = d, np.array(result.getNearestPoint1())
    return best, point


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_hull_distances_equal_coal_on_the_meshes(arms, name):
    """Outside contact, each link's distance and closest robot point equal coal's on the original mesh (the
    Panda's meshes are convex; the UR5's are not, and their hulls are checked never to be farther)."""
    robot = arms[name]
    rng = np.random.default_rng(3)
    spheres = [tq.Sphere(0.05, [rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(0.0, 0.9)],
                         name=f"s{k}") for k in range(6)]
    state = tq.State(robot, robot.q_home, tq.Scene(spheres))
    checked = checked_exact = 0
    for _ in range(4):
        state.update(robot.random_configuration(rng))
        per_link: dict[tuple[str, str], tq.CriticalPoint] = {}
        for cp in state.critical_points(0.6):
            key = (cp.link, cp.obstacle)
            if key not in per_link or cp.distance < per_link[key].distance:
                per_link[key] = cp
        for (link, obstacle), cp in per_link.items():
            expected, _ = _coal_link_distance(robot, state, link, state.scene[obstacle])
            if expected < 1e-3:
                continue
            exact = all(s.hull is not None and s.hull.exact for s in robot.links if s.name == link)
            if exact:
                assert cp.distance == pytest.approx(expected, abs=1e-6)
                # the closest point is ill-conditioned on finely faceted meshes: check it lies on the mesh (the
                # hull's triangles may differ from the mesh's by tens of µm where its faces are not quite flat),
                # at the distance found from the obstacle
                on_mesh, _ = _coal_link_distance(robot, state, link, tq.Sphere(1e-9, cp.point_robot))
                assert abs(on_mesh) < 1e-4
                sphere = state.scene[obstacle]
                assert np.linalg.norm(cp.point_robot - sphere.position) - sphere.radius == pytest.approx(cp.distance,
                                                                                                     abs=1e-9)
                towards = (cp.point_robot - sphere.position) / np.linalg.norm(cp.point_robot - sphere.position)
                assert np.allclose(cp.normal, towards, atol=1e-9)  # from the obstacle to the robot point
            assert cp.distance <= expected + 1e-9  # never farther than the mesh
            checked_exact += exact
            assert np.linalg.norm(cp.point_robot - cp.point_obstacle) == pytest.approx(max(cp.distance, 0), abs=1e-9)
            assert np.linalg.norm(cp.normal) == pytest.approx(1.0)
            checked += 1
    assert checked > 20 and (checked_exact > 20 or name == "ur5")


def test_critical_jacobians_against_finite_differences(arms):
    """J_o moves the robot point with its link, and n^T J_o is the rate of the exact hull distance."""
    robot = arms["panda"]
    scene = tq.Scene([tq.Sphere(0.05, [0.45, 0.15, 0.45], name="ball"), tq.Box([0.1, 0.3, 0.2], [0.3, -0.45, 0.3],
                                                                          name="box")])
    state = tq.State(robot, robot.q_home, scene)
    eps = 1e-6
    single = [name for name in robot.link_names if sum(s.name == name for s in robot.links) == 1]
    for cp in state.critical_points(0.4):
        if cp.link not in single:
            continue
        joint = robot.model.frames[robot.frame_id(cp.link)].parentJoint
        local = state.data.oMi[joint].actInv(cp.point_robot)
        row = [(r.link, r.obstacle) for r in state.critical_points(0.4)].index((cp.link, cp.obstacle))
        J_fd, rate_fd = np.zeros((3, robot.nv)), np.zeros(robot.nv)
        for k in range(robot.nv):
            dq = np.zeros(robot.nv)
            dq[k] = eps
            probe = tq.State(robot, robot.q_home + dq, scene)
            J_fd[:, k] = (probe.data.oMi[joint].act(local) - cp.point_robot) / eps
            rate_fd[k] = (probe.critical_points(0.4)[row].distance - cp.distance) / eps
        assert np.allclose(cp.jacobian, J_fd, atol=1e-5)
        if cp.obstacle == "ball":  # the distance to a sphere is differentiable (to a box only piecewise)
            assert np.allclose(cp.jacobian_1d[0], rate_fd, atol=1e-4)


@pytest.mark.parametrize("name", ["panda", "ur5", "xarm7"])
def test_closed_loop_holds_the_safety_distance(arms, name):
    """hqp + limits + collision constraint, the tool driven past a sphere: d ≥ d_s, within limits."""
    robot = arms[name]
    state = tq.State(robot, robot.q_home)
    tool = robot.end_effectors[0]
    start = state.frame_position(tool)
    goal = start + np.array([0.0, -0.3, 0.0])
    middle = 0.5 * (start + goal)
    for offset in ([0.0, 0.0, 0.09], [0.0, 0.0, -0.09], [0.09, 0.0, 0.0], [-0.09, 0.0, 0.0], [0.0, 0.0, 0.15]):
        scene = tq.Scene([tq.Sphere(0.04, middle + offset, name="near-path")])
        state = tq.State(robot, robot.q_home, scene)
        if state.min_distance()[0] > 0.08:  # a sphere the arm passes close to, clear of it at the start
            break
    assert state.min_distance()[0] > 0.08
    ee = tq.PositionTask(tool, gain=5.0)
    ee.set_target(goal)
    posture = tq.PostureTask(robot.q_home, gain=1.0, weight=1e-2)
    constraints = [tq.JointLimits(), tq.VelocityLimits(), tq.CollisionConstraint(d_s=D_S, d_i=D_I)]
    q, dt, closest = robot.q_home.copy(), 0.01, np.inf
    for _ in range(120):
        state.update(q)
        sol = tq.solve(state, [ee, posture], method="hqp", constraints=constraints, damping=1e-3, dt=dt)
        assert np.all(np.isfinite(sol.qdot)) and np.all(np.abs(sol.qdot) <= robot.v_max + 1e-6)
        q = robot.integrate(q, sol.qdot, dt)
        assert np.all(q >= robot.q_min - 1e-6) and np.all(q <= robot.q_max + 1e-6)
        closest = min(closest, state.min_distance()[0])
    assert closest >= D_S - 2e-3
    assert np.linalg.norm(state.frame_position(tool) - start) > 0.05  # it moved towards the goal


def test_panda_self_collision_pairs_are_apart_at_home(arms):
    robot = arms["panda"]
    state = tq.State(robot, robot.q_home, self_collision=True)
    assert len(robot.self_collision_pairs()) > 0
    assert state.min_distance()[0] > 0.0


def test_capsule_approximation_contains_the_mesh():
    """mesh="capsules": the fitted capsules are never farther than coal's distance to the meshes."""
    robot = load_example_robot("panda", mesh="capsules")
    assert all(s.hull is None for s in robot.links)
    ball = tq.Sphere(0.05, [0.4, 0.1, 0.5], name="ball")
    state = tq.State(robot, robot.q_home, tq.Scene([ball]))
    nearest: dict[str, float] = {}
    for cp in state.critical_points():
        nearest[cp.link] = min(nearest.get(cp.link, np.inf), cp.distance)
    for link, distance in nearest.items():
        assert distance <= _coal_link_distance(robot, state, link, ball)[0] + 1e-9


def test_data_folder_found():
    assert (example_robot_data_dir() / "example-robot-data" / "robots" / "panda_description").is_dir()


def test_panda_in_mujoco_and_mink_agree(arms, tmp_path):
    """MuJoCo loads the same Panda URDF: same joints, limits, tool pose and Jacobian as pinocchio; taskqp's
    "wqp" with mink's frame-task conventions returns mink's ``solve_ik`` velocity (the unique QP solution,
    limits included). Conventions: tests/test_against_mink.py."""
    mink = pytest.importorskip("mink")
    mujoco = pytest.importorskip("mujoco")
    from test_against_mink import MinkFrameTask, to_mink_se3

    from taskqp.scenarios.real import write_mujoco_urdf

    robot = arms["panda"]
    tool = robot.end_effectors[0]
    model = mujoco.MjModel.from_xml_path(str(write_mujoco_urdf(robot, tmp_path / "panda.urdf")))
    assert [model.joint(j).name for j in range(model.njnt)] == robot.joint_names
    np.testing.assert_allclose(model.jnt_range, np.column_stack([robot.q_min, robot.q_max]), atol=1e-12)
    configuration = mink.Configuration(model)
    rng = np.random.default_rng(5)
    dt = 0.01
    for _ in range(8):
        q = robot.random_configuration(rng, margin=0.05)
        configuration.update(q)
        state = tq.State(robot, q)
        pose = state.frame_pose(tool)
        np.testing.assert_allclose(configuration.get_transform_frame_to_world(tool, "body").as_matrix(),
                                   pose.homogeneous, atol=1e-10)
        target = pin.SE3(pin.exp3(rng.uniform(-0.3, 0.3, 3)) @ pose.rotation,
                         pose.translation + rng.uniform(-0.1, 0.1, 3))
        frame = mink.FrameTask(tool, "body", position_cost=1.0, orientation_cost=0.5, gain=0.5)
        frame.set_target(to_mink_se3(target))
        posture = mink.PostureTask(model, cost=0.1, gain=0.2)
        posture.set_target(robot.q_home)
        limits = [mink.ConfigurationLimit(model, gain=0.5),
                  mink.VelocityLimit(model, dict(zip(robot.joint_names, robot.v_max, strict=True)))]
        theirs = mink.solve_ik(configuration, [frame, posture], dt, solver="daqp", damping=1e-8, limits=limits,
                               primal_tol=1e-12)
        ours = tq.solve(state, [[MinkFrameTask(tool, target, np.ones(3), 0.5 * np.ones(3), 0.5, dt),
                                 tq.PostureTask(robot.q_home, gain=0.2 / dt, weight=0.01)]],
                        method="wqp", damping=1e-4, dt=dt, backend="daqp",
                        constraints=[tq.JointLimits(gain=0.5, a_max=np.inf), tq.VelocityLimits()])
        assert ours.status == "ok"
        assert np.max(np.abs(ours.qdot - theirs)) <= 1e-6 * max(1.0, float(np.max(np.abs(theirs))))
