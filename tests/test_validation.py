"""Validation on every write: an attribute assigned after construction is checked like the constructor
argument, with the same TaskqpError message; a refused value leaves the object as it was."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import taskqp as tq
from taskqp.scene import Box, Capsule, PointCloud, Scene, Sphere
from taskqp.state import State

BAD_RADII = [(np.nan, "finite and > 0"), (-0.1, "finite and > 0"), (0.0, "finite and > 0"), (np.inf, "finite"),
             ("big", "expected a number")]


def _message(make) -> str:
    with pytest.raises(tq.TaskqpError) as info:
        make()
    return str(info.value)


@pytest.mark.parametrize(("value", "match"), BAD_RADII, ids=["nan", "negative", "zero", "inf", "text"])
def test_sphere_radius_write_is_checked_like_the_constructor(value, match):
    ball = Sphere(0.1, name="ball")
    with pytest.raises(tq.InvalidInputError, match=match) as info:
        ball.radius = value
    assert str(info.value) == _message(lambda: Sphere(value))
    assert ball.radius == 0.1


def test_a_refused_radius_keeps_the_obstacle_protecting_the_robot():
    """The issue's reproducer: ``radius = nan`` made the obstacle vanish while it penetrated (status "ok").
    Now it is refused, the State still sees the penetration and the solver says so."""
    robot = tq.load_robot("planar3")
    state = State(robot, robot.q_home)
    ball = Sphere(0.1, state.frame_position("ee"), name="ball")
    state.scene = Scene([ball])
    with pytest.raises(tq.InvalidInputError):
        ball.radius = np.nan
    state.update(robot.q_home)
    assert state.min_distance()[0] < 0
    avoid = tq.AvoidanceTask(d_m=0.05, d_i=0.3)
    ee = tq.PositionTask("ee")
    ee.set_target(state.frame_pose("ee"))
    solution = tq.solve(state, [avoid, ee], method="hqp")
    assert np.all(np.isfinite(solution.qdot))
    closest = min(state.critical_points(0.3), key=lambda cp: cp.distance)
    assert closest.obstacle == "ball" and closest.distance < 0
    assert (closest.jacobian_1d @ solution.qdot).item() >= -1e-9  # the robot does not dig deeper


@pytest.mark.parametrize(("value", "match"), [(-0.2, ">= 0"), (np.nan, ">= 0"), ("long", "expected a number")])
def test_capsule_length_write_is_checked(value, match):
    bar = Capsule(0.05, 0.4, name="bar")
    with pytest.raises(tq.InvalidInputError, match=match) as info:
        bar.length = value
    assert str(info.value) == _message(lambda: Capsule(0.05, value))
    bar.length = 0.0  # a capsule of zero length is a sphere
    assert bar.length == 0.0


@pytest.mark.parametrize("value", [[0.1, 0.0, 0.1], [0.1, -0.1, 0.1], [0.1, np.nan, 0.1], [0.1, 0.1], "cube"])
def test_box_size_write_is_checked(value):
    box = Box([0.1, 0.2, 0.3], name="box")
    with pytest.raises(tq.InvalidInputError) as info:
        box.size = value
    assert str(info.value) == _message(lambda: Box(value))
    np.testing.assert_array_equal(box.size, [0.1, 0.2, 0.3])


@pytest.mark.parametrize(("value", "error"), [(np.zeros((4, 2)), tq.ShapeError),
                                              (np.zeros((0, 3)), tq.InvalidInputError),
                                              (np.full((2, 3), np.nan), tq.InvalidInputError)])
def test_point_cloud_points_write_is_checked(value, error):
    cloud = PointCloud(np.zeros((3, 3)), 0.01, name="cloud")
    with pytest.raises(error) as info:
        cloud.points = value
    assert str(info.value) == _message(lambda: PointCloud(value, name="cloud"))
    with pytest.raises(tq.InvalidInputError, match=">= 0"):
        cloud.radius = -0.01
    assert cloud.points.shape == (3, 3) and cloud.radius == 0.01


@pytest.mark.parametrize("attribute", ["position", "velocity"])
@pytest.mark.parametrize(("value", "error"), [([1.0, 2.0], tq.ShapeError),
                                              ([np.nan, 0.0, 0.0], tq.InvalidInputError),
                                              ("here", tq.InvalidInputError)])
def test_pose_and_velocity_writes_are_checked(attribute, value, error):
    for obstacle in (Sphere(0.1, name="ball"), PointCloud(np.zeros((2, 3)), name="cloud")):
        with pytest.raises(error, match=attribute):
            setattr(obstacle, attribute, value)
        np.testing.assert_array_equal(getattr(obstacle, attribute), np.zeros(3))


def test_rotation_motion_and_name_writes_are_checked():
    box = Box([0.1, 0.1, 0.1], name="box")
    with pytest.raises(tq.InvalidInputError, match="rotation"):
        box.rotation = 2.0 * np.eye(3)
    with pytest.raises(tq.InvalidInputError, match="function of time"):
        box.motion = [0.0, 0.0, 1.0]  # type: ignore[assignment]
    with pytest.raises(tq.InvalidInputError, match="non-empty string"):
        box.name = ""
    with pytest.raises(tq.InvalidInputError, match="non-empty string"):
        Box([0.1, 0.1, 0.1], name=3)  # type: ignore[arg-type]


@pytest.mark.parametrize(("dt", "match"), [(-1.0, ">= 0"), (np.nan, ">= 0"), (np.inf, ">= 0"), ("0.01", None)])
def test_integrate_refuses_a_bad_time_step(dt, match):
    robot = tq.load_robot("planar3")
    if match is None:  # a number written as text is read as a number, like every other argument
        np.testing.assert_allclose(robot.integrate(robot.q_home, np.ones(3), dt), robot.q_home + 0.01)
        return
    with pytest.raises(tq.InvalidInputError, match=match):
        robot.integrate(robot.q_home, np.ones(3), dt)


def test_integrate_refuses_wrong_shapes_and_non_finite_input():
    robot = tq.load_robot("planar3")
    with pytest.raises(tq.ShapeError, match=r"nq=3.*expected shape \(3,\), received \(4,\)"):
        robot.integrate(np.zeros(4), np.zeros(3), 0.01)
    with pytest.raises(tq.ShapeError, match=r"qdot.*nv=3.*received \(2,\)"):
        robot.integrate(robot.q_home, np.zeros(2), 0.01)
    with pytest.raises(tq.InvalidInputError, match="NaN"):
        robot.integrate(robot.q_home, np.array([0.0, np.nan, 0.0]), 0.01)
    with pytest.raises(tq.InvalidInputError, match="NaN"):
        robot.integrate([0.0, np.inf, 0.0], np.zeros(3), 0.01)
    np.testing.assert_allclose(robot.integrate([0.1, 0.2, 0.3], [1, 1, 1], 0.1), [0.2, 0.3, 0.4])


def test_robot_limit_writes_are_checked():
    robot = tq.load_robot("planar3")
    q_min, q_max, v_max, version = robot.q_min.copy(), robot.q_max.copy(), robot.v_max.copy(), robot.version
    with pytest.raises(tq.ShapeError, match=r"v_max.*nv=3.*received \(2,\)"):
        robot.v_max = [1.0, 1.0]
    for bad in ([1.0, 0.0, 1.0], [1.0, -2.0, 1.0], [1.0, np.nan, 1.0]):
        with pytest.raises(tq.InvalidInputError, match="v_max"):
            robot.v_max = bad
    with pytest.raises(tq.InvalidInputError, match="q_min must be <= q_max"):
        robot.q_min = q_max + 0.1
    with pytest.raises(tq.InvalidInputError, match="q_min must be <= q_max"):
        robot.q_max = q_min - 0.1
    with pytest.raises(tq.InvalidInputError, match="NaN"):
        robot.q_max = [np.nan, 1.0, 1.0]
    with pytest.raises(tq.ShapeError, match="q_home"):
        robot.q_home = np.zeros(4)
    with pytest.raises(tq.InvalidInputError, match="q_home"):
        robot.q_home = [0.0, np.inf, 0.0]
    np.testing.assert_array_equal(robot.q_min, q_min)
    np.testing.assert_array_equal(robot.q_max, q_max)
    np.testing.assert_array_equal(robot.v_max, v_max)
    assert robot.version == version  # nothing was changed
    robot.v_max = [np.inf, 1.0, 2.0]  # inf: that joint has no velocity limit
    robot.set_position_limits(np.full(3, -np.inf), np.full(3, np.inf))
    assert robot.version == version + 2
    assert np.array_equal(robot.clip(np.array([9.0, -9.0, 0.0])), [9.0, -9.0, 0.0])


def test_the_constructor_checks_v_max_like_the_setter():
    robot = tq.load_robot("planar3")
    with pytest.raises(tq.InvalidInputError) as info:
        tq.Robot(robot.model, robot.collision_model, name="planar3", v_max=[1.0, -1.0, 1.0])
    setter = _message(lambda: setattr(robot, "v_max", [1.0, -1.0, 1.0]))
    assert str(info.value) == setter


def test_scene_time_and_counters():
    """The counters are read-only (only the setters move them); the time is finite and assigning it moves the
    obstacles that have a motion, like ``set_time``."""
    ball = Sphere(0.1, name="ball", motion=lambda t: [t, 0.0, 0.0])
    scene = Scene([ball])
    with pytest.raises(AttributeError):
        scene.motion_version = 0  # type: ignore[misc]
    scene.time = 2.0
    assert scene.time == 2.0 and ball.position[0] == 2.0
    for bad in (np.nan, np.inf, "soon"):
        with pytest.raises(tq.InvalidInputError, match=r"Scene\.set_time"):
            scene.set_time(bad)
    assert scene.time == 2.0


# -- tasks and constraints: every attribute with a range is checked on write, like the constructor -------------

def _refused_like_the_constructor(make, attribute: str, value: object, **good: object) -> None:
    """``setattr(make(**good), attribute, value)`` raises the constructor's own message for ``value`` and leaves
    the attribute as it was."""
    obj = make(**good)
    before = getattr(obj, attribute)
    with pytest.raises(tq.InvalidInputError) as info:
        setattr(obj, attribute, value)
    assert str(info.value) == _message(lambda: make(**{**good, attribute: value}))
    after = getattr(obj, attribute)
    assert after is before or np.array_equal(after, before)


@pytest.mark.parametrize(("attribute", "value"), [
    ("d_m", 0.5), ("d_m", -0.1), ("d_m", np.nan), ("d_i", 0.1), ("d_i", np.inf), ("d_h", 0.4), ("d_h", -0.01),
    ("v_o", -0.3), ("v_o", "fast"), ("max_speed", 0.0), ("d_b", -0.01), ("reaction_time", np.nan),
    ("mode", "2d"), ("weight", -1.0), ("weight", np.nan)])
def test_avoidance_task_writes_are_checked(attribute, value):
    """The issue's reproducer: d_m set above d_i by hand solved "ok"; now every write is checked."""
    _refused_like_the_constructor(tq.AvoidanceTask, attribute, value, d_m=0.2, d_i=0.4)


def test_avoidance_d_h_follows_d_m_unless_given():
    """(18) blends in from d_m: a d_h left at its default follows a new d_m; one given stays."""
    avoid = tq.AvoidanceTask(d_m=0.2, d_i=0.4)
    avoid.d_m = 0.3
    assert avoid.d_h == 0.3
    avoid.d_h = 0.1
    avoid.d_m = 0.25
    assert avoid.d_h == 0.1


@pytest.mark.parametrize(("attribute", "value"), [
    ("d_s", -0.01), ("d_s", 0.3), ("d_i", 0.05), ("d_i", np.nan), ("xi", 0.0), ("xi", -1.0), ("max_rows", -3),
    ("max_rows", 2.5), ("max_rows", True), ("reaction_time", -1.0), ("a_max", [1.0, -1.0])])
def test_collision_constraint_writes_are_checked(attribute, value):
    _refused_like_the_constructor(tq.CollisionConstraint, attribute, value, d_s=0.05, d_i=0.3)


def test_a_refused_max_rows_keeps_solving():
    """``max_rows = -3`` set by hand used to solve "ok"; it is refused and the constraint keeps its rows."""
    robot = tq.load_robot("planar3")
    state = State(robot, robot.q_home, scene=Scene([Sphere(0.1, [0.8, 0.3, 0.0], name="ball")]))
    collision = tq.CollisionConstraint(max_rows=4)
    with pytest.raises(tq.InvalidInputError, match=r"max_rows.*whole number >= 0.*-3"):
        collision.max_rows = -3
    G, lower, _, names = collision.damper(state)
    assert G.shape[0] == len(lower) == len(names) >= 4


@pytest.mark.parametrize(("make", "attribute", "value"), [
    (tq.JointLimits, "gain", 1.5), (tq.JointLimits, "gain", 0.0), (tq.JointLimits, "gain", np.nan),
    (tq.JointLimits, "a_max", -2.0), (tq.VelocityLimits, "scale", 0.0), (tq.VelocityLimits, "scale", -1.0),
    (tq.VelocityLimits, "scale", "half"), (tq.VelocityLimits, "v_max", [1.0, 0.0]),
    (tq.AccelerationLimits, "a_max", [np.nan]), (tq.AccelerationLimits, "a_max", "big")])
def test_limit_writes_are_checked(make, attribute, value):
    _refused_like_the_constructor(make, attribute, value)


@pytest.mark.parametrize(("make", "good"), [
    (tq.FrameTask, {"frame": "ee"}), (tq.PositionTask, {"frame": "ee"}), (tq.JointTask, {"joints": ["j1"],
                                                                                          "targets": [0.0]}),
    (tq.PostureTask, {"target": np.zeros(3)}), (tq.GradientTask, {}),
    (tq.RelativeFrameTask, {"frame_a": "ee", "frame_b": "link1"})])
@pytest.mark.parametrize(("attribute", "value"), [("gain", -1.0), ("gain", np.nan), ("gain", "stiff"),
                                                  ("weight", 0.0), ("weight", -2.0), ("weight", np.nan)])
def test_gains_and_weights_of_every_task_are_checked(make, good, attribute, value):
    _refused_like_the_constructor(make, attribute, value, **good)


def test_a_vector_gain_write_is_checked():
    task = tq.FrameTask("ee", gain=[1.0, 2.0, 3.0], axes="xyz")
    with pytest.raises(tq.InvalidInputError, match=r"gains must be >= 0"):
        task.gain = [1.0, -2.0, 3.0]
    with pytest.raises(tq.InvalidInputError, match="NaN"):
        task.gain = [1.0, np.nan, 3.0]
    np.testing.assert_array_equal(task.gain, [1.0, 2.0, 3.0])
    _refused_like_the_constructor(tq.FrameTask, "max_feedback", 0.0, frame="ee")


def _reflection() -> np.ndarray:
    return np.diag([1.0, 1.0, -1.0])


@pytest.mark.parametrize(("rotation", "match"), [(2.0 * np.eye(3), "not orthonormal"),
                                                 (_reflection(), r"det R = -1"),
                                                 (np.eye(3) + 1e-3, "not orthonormal")])
def test_frame_targets_must_be_rotations(rotation, match):
    """The issue's reproducer: a 4 x 4 with R = 2I was accepted. A 4 x 4, an SE3 and a 3 x 3 are checked for
    RᵀR = I and det R = +1; a refused target leaves the old one."""
    task = tq.FrameTask("ee")
    task.set_target(np.eye(4))
    pose = np.eye(4)
    pose[:3, :3] = rotation
    pose[:3, 3] = [9.0, 9.0, 9.0]
    se3 = pin.SE3.Identity()
    se3.rotation = rotation  # pinocchio stores any matrix
    for target in (pose, se3, rotation):
        with pytest.raises(tq.InvalidInputError, match=match):
            task.set_target(target)
    with pytest.raises(tq.InvalidInputError, match=match):
        task.target_rotation = rotation
    np.testing.assert_array_equal(task.target_rotation, np.eye(3))
    np.testing.assert_array_equal(task.target_position, np.zeros(3))
    relative = tq.RelativeFrameTask("ee", "link1")
    with pytest.raises(tq.InvalidInputError, match=match):
        relative.set_target(se3)
    assert relative.target is None


def test_a_rotation_within_the_tolerance_is_accepted():
    R = pin.exp3(np.array([0.3, -0.2, 0.5]))
    task = tq.FrameTask("ee")
    task.set_target(np.round(R, 7))  # typed with 7 decimals
    np.testing.assert_allclose(task.target_rotation, R, atol=1e-7)


def test_a_custom_task_whose_error_does_not_fit_its_jacobian_is_refused():
    """The issue's reproducer raised a raw reshape error; now it is an InvalidInputError naming the task."""

    class Mismatched(tq.Task):
        def compute_jacobian(self, state):
            return np.ones((2, state.robot.nv))

        def compute_error(self, state):
            return np.zeros(3)

    robot = tq.load_robot("planar3")
    state = State(robot, robot.q_home)
    for method in ("dls", "wqp", "hqp"):
        with pytest.raises(tq.InvalidInputError, match=r"'mismatched'.*Jacobian \(2, 3\) and error \(3,\)"):
            tq.solve(state, [Mismatched("mismatched")], method=method)


def test_joint_and_posture_targets_are_checked():
    joint = tq.JointTask(["j1"], [0.0])
    for bad in ([], ["j1", "j1"], 7):
        with pytest.raises(tq.InvalidInputError, match="distinct joint names"):
            joint.joints = bad
    with pytest.raises(tq.InvalidInputError, match="NaN"):
        joint.targets = [np.nan]
    posture = tq.PostureTask(np.zeros(3))
    with pytest.raises(tq.InvalidInputError, match="NaN"):
        posture.target = [0.0, np.inf, 0.0]
    with pytest.raises(tq.InvalidInputError, match="velocity"):
        posture.target_velocity = ["slow"]
    assert joint.joints == ["j1"] and np.array_equal(posture.target, np.zeros(3))
