"""State: frame and critical-point Jacobians against finite differences, distances against closed forms."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import taskqp as tq
from taskqp.robot import BUNDLED, load_robot
from taskqp.scene import Box, Capsule, PointCloud, Scene, Sphere, rotation_z_to
from taskqp.state import State

ROBOTS = list(BUNDLED)
EPS = 1e-6


def _fd_frame_jacobian(robot, frame, q):
    """Central differences of the frame position and of the log of its rotation, world axes."""
    st = State(robot, q)
    pose0 = st.frame_pose(frame)
    cols = []
    for i in range(robot.nv):
        dq = np.zeros(robot.nv)
        dq[i] = EPS
        plus = State(robot, pin.integrate(robot.model, q, dq)).frame_pose(frame)
        minus = State(robot, pin.integrate(robot.model, q, -dq)).frame_pose(frame)
        lin = (plus.translation - minus.translation) / (2 * EPS)
        ang = pin.log3(plus.rotation @ minus.rotation.T) / (2 * EPS)
        cols.append(np.concatenate([lin, ang]))
    return np.array(cols).T, pose0


@pytest.mark.parametrize("name", ROBOTS)
def test_frame_jacobian_matches_finite_differences(name):
    robot = load_robot(name)
    rng = np.random.default_rng(1)
    for _ in range(3):
        q = robot.random_configuration(rng, margin=0.1)
        for frame in robot.end_effectors:
            J_fd, _ = _fd_frame_jacobian(robot, frame, q)
            J = State(robot, q).frame_jacobian(frame)
            assert J.shape == (6, robot.nv)
            np.testing.assert_allclose(J, J_fd, atol=1e-6)


def _scene_near(robot, rng, count=4):
    """Spheres placed around the robot's links so that every link has an obstacle within reach."""
    st = State(robot, robot.q_home)
    pts = [st.frame_position(s.name) for s in robot.links]
    centre = np.mean(pts, axis=0)
    return Scene([Sphere(0.05 + 0.05 * rng.random(), centre + rng.normal(0, 0.3, 3), name=f"ball{i}")
                  for i in range(count)])


@pytest.mark.parametrize("name", ROBOTS)
def test_critical_point_jacobian_moves_the_attached_point(name):
    """cp.jacobian (3 x nv) equals the finite-difference motion of the robot point fixed to its link."""
    robot = load_robot(name)
    rng = np.random.default_rng(2)
    scene = _scene_near(robot, rng)
    q = robot.q_home + rng.normal(0, 0.2, robot.nq)
    st = State(robot, q, scene)
    cps = st.critical_points()
    assert cps, "the test scene must produce critical points"
    for cp in cps[:6]:
        frame = robot.frame_id(cp.link)
        local = st.data.oMf[frame].actInv(cp.point_robot)
        cols = []
        for i in range(robot.nv):
            dq = np.zeros(robot.nv)
            dq[i] = EPS
            p = [State(robot, pin.integrate(robot.model, q, s * dq)).data.oMf[frame].act(local) for s in (1, -1)]
            cols.append((p[0] - p[1]) / (2 * EPS))
        np.testing.assert_allclose(cp.jacobian, np.array(cols).T, atol=1e-6)
        np.testing.assert_allclose(st.point_jacobian(cp.link, cp.point_robot), cp.jacobian, atol=1e-12)


@pytest.mark.parametrize("name,solids", [("planar5", False), ("lwr", False), ("dual_lwr", False), ("lwr", True)])
def test_jacobian_1d_is_the_derivative_of_the_distance(name, solids):
    """n^T J_o (eq. 14) is the gradient of the distance where the closest points are unique (spheres, and
    capsules and boxes)."""
    robot = load_robot(name)
    rng = np.random.default_rng(3)
    scene = _solid_scene(robot, rng) if solids else _scene_near(robot, rng, count=3)
    q = robot.q_home + rng.normal(0, 0.2, robot.nq)
    st = State(robot, q, scene)

    def distances(qq):
        s = State(robot, qq, scene)
        return {(c.link, c.obstacle): c.distance for c in s.critical_points()}

    for cp in st.critical_points()[:8]:
        key = (cp.link, cp.obstacle)
        grad = []
        for i in range(robot.nv):
            dq = np.zeros(robot.nv)
            dq[i] = EPS
            grad.append((distances(pin.integrate(robot.model, q, dq))[key]
                         - distances(pin.integrate(robot.model, q, -dq))[key]) / (2 * EPS))
        np.testing.assert_allclose(cp.jacobian_1d, np.array([grad]), atol=1e-5)
        assert cp.jacobian_1d.shape == (1, robot.nv)


def test_normals_are_unit_and_point_from_obstacle_to_robot():
    robot = load_robot("lwr")
    rng = np.random.default_rng(4)
    st = State(robot, robot.q_home, _scene_near(robot, rng, count=6))
    for cp in st.critical_points():
        assert abs(np.linalg.norm(cp.normal) - 1) < 1e-12
        if cp.distance > 1e-9:
            direction = cp.point_robot - cp.point_obstacle
            np.testing.assert_allclose(direction / np.linalg.norm(direction), cp.normal, atol=1e-9)
            assert np.isclose(np.linalg.norm(direction), cp.distance)


def test_sphere_distance_to_planar_link_side_is_closed_form():
    """A sphere beside the middle of a planar link: distance = centre offset − sphere radius − link radius."""
    robot = load_robot("planar3")
    q = np.zeros(robot.nq)
    link = robot.links[0]
    length = np.linalg.norm(link.b_local - link.a_local)
    mid = State(robot, q).data.oMi[link.joint].act((link.a_local + link.b_local) / 2)
    ball = Sphere(0.1, mid + [0.0, 0.5, 0.0], name="ball")
    st = State(robot, q, Scene([ball]))
    cp = {c.link: c for c in st.critical_points()}[link.name]
    assert np.isclose(cp.distance, 0.5 - 0.1 - link.radius, atol=1e-12)
    np.testing.assert_allclose(cp.normal, [0.0, -1.0, 0.0], atol=1e-12)
    assert length > 0


def test_sphere_sphere_and_penetration_are_signed():
    robot = load_robot("planar3")
    q = np.zeros(robot.nq)
    tip = State(robot, q).frame_position("ee")
    last = robot.links[-1]
    st = State(robot, q, Scene([Sphere(0.05, tip + [0.0, 0.0, 0.0], name="inside")]))
    d = {c.link: c.distance for c in st.critical_points()}[last.name]
    assert d < 0, "an obstacle centred on the link is a penetration: negative distance"


def test_batched_distances_agree_with_coal():
    """The batched capsule–sphere kernel equals coal's distance for every pair."""
    import coal

    robot = load_robot("lwr")
    rng = np.random.default_rng(5)
    scene = _scene_near(robot, rng, count=10)
    st = State(robot, robot.q_home + rng.normal(0, 0.3, 7), scene)
    geoms = robot.collision_model.geometryObjects
    request, result = coal.DistanceRequest(), coal.DistanceResult()
    shapes = {s.name: s for s in robot.links}
    for cp in st.critical_points():
        shape = shapes[cp.link]
        obj = geoms[shape.geometry_index]
        tf = coal.Transform3s(st.data.oMi[shape.joint] * obj.placement)
        ball = scene[cp.obstacle]
        d = coal.distance(obj.geometry, tf, coal.Sphere(ball.radius), coal.Transform3s(np.eye(3), ball.position),
                          request, result)
        result.clear()
        assert abs(d - cp.distance) < 1e-8


def test_moving_obstacle_is_seen_at_next_update():
    robot = load_robot("planar5")
    scene = Scene([Sphere(0.1, [1.0, 1.0, 0.0], name="ball")])
    st = State(robot, robot.q_home, scene)
    before = st.min_distance()[0]
    scene["ball"].position = [1.0, 2.0, 0.0]
    scene["ball"].velocity = [0.0, 0.2, 0.0]
    st.update(robot.q_home)
    after = st.min_distance()[0]
    assert after > before + 0.5
    cp = st.critical_points()[0]
    np.testing.assert_allclose(cp.obstacle_velocity, [0.0, 0.2, 0.0])


def test_obstacle_motion_function_of_time():
    ball = Sphere(0.1, [0.0, 0.0, 0.0], name="ball", motion=lambda t: np.array([0.3 * t, 0.0, 0.5]))
    scene = Scene([ball])
    scene.set_time(2.0)
    np.testing.assert_allclose(ball.position, [0.6, 0.0, 0.5])
    np.testing.assert_allclose(ball.velocity, [0.3, 0.0, 0.0], atol=1e-6)


def test_point_cloud_gives_one_closest_point_per_link():
    robot = load_robot("planar4")
    rng = np.random.default_rng(6)
    pts = np.c_[rng.uniform(0.2, 1.4, 40), rng.uniform(0.3, 0.9, 40), np.zeros(40)]
    scene = Scene([PointCloud(pts, radius=0.01, name="cloud")])
    st = State(robot, robot.q_home, scene)
    cps = st.critical_points()
    assert sorted(c.link for c in cps) == sorted(robot.link_names)
    balls = State(robot, robot.q_home, Scene([Sphere(0.01, p, name=f"p{i}") for i, p in enumerate(pts)]))
    best = {}
    for c in balls.critical_points():
        best[c.link] = min(best.get(c.link, np.inf), c.distance)
    for c in cps:
        assert np.isclose(c.distance, best[c.link], atol=1e-12)


def test_capsule_and_box_obstacles_through_coal():
    robot = load_robot("lwr")
    st0 = State(robot, robot.q_home)
    p = st0.frame_position("ee")
    scene = Scene([Box([0.1, 0.1, 0.1], p + [0.0, 0.0, -0.3], name="box"),
                   Capsule.between(p + [0.3, -0.2, 0.0], p + [0.3, 0.2, 0.0], 0.05, name="bar")])
    st = State(robot, robot.q_home, scene)
    by_obstacle = {}
    for c in st.critical_points():
        by_obstacle[c.obstacle] = min(by_obstacle.get(c.obstacle, np.inf), c.distance)
    assert set(by_obstacle) == {"box", "bar"}
    assert by_obstacle["bar"] < 0.3


def _solid_scene(robot, rng, count=6):
    """Capsules and boxes of random size and orientation around the arm; some cut through links."""
    st = State(robot, robot.q_home)
    centre = np.mean([st.frame_position(s.name) for s in robot.links], axis=0)
    obstacles = []
    for k in range(count):
        position = centre + rng.normal(0, 0.25, 3)
        rotation = pin.exp3(rng.normal(size=3))
        if k % 2:
            obstacles.append(Capsule(rng.uniform(0.02, 0.08), rng.uniform(0.0, 0.4), position, rotation, name=f"c{k}"))
        else:
            obstacles.append(Box(rng.uniform(0.05, 0.3, 3), position, rotation, name=f"b{k}"))
    return Scene(obstacles)


def _coal_distance(robot, st, link, other_shape, other_tf):
    import coal

    shape = next(s for s in robot.links if s.name == link)
    obj = robot.collision_model.geometryObjects[shape.geometry_index]
    result = coal.DistanceResult()
    return coal.distance(obj.geometry, coal.Transform3s(st.data.oMi[shape.joint] * obj.placement), other_shape,
                         other_tf, coal.DistanceRequest(), result)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_capsule_and_box_distances_agree_with_coal(seed):
    """The compiled capsule–capsule and capsule–box distances equal coal's for every (link, obstacle) pair
    outside contact (coal's signed distance inside is not exact), and the points and normal are consistent:
    p_robot − p_obstacle = d n with n a unit vector."""
    import coal

    robot = load_robot("lwr")
    rng = np.random.default_rng(20 + seed)
    scene = _solid_scene(robot, rng)
    for _ in range(4):
        st = State(robot, robot.random_configuration(rng, margin=0.1), scene)
        cs = st.critical_set(np.inf)
        assert len(cs) == len(robot.links) * len(scene)
        np.testing.assert_allclose(np.linalg.norm(cs.normal, axis=1), 1.0, atol=1e-12)
        np.testing.assert_allclose(cs.point_robot - cs.point_obstacle, cs.distance[:, None] * cs.normal, atol=1e-9)
        for link, name, d in zip(cs.links, cs.obstacles, cs.distance, strict=True):
            o = scene[name]
            shape = coal.Capsule(o.radius, o.length) if isinstance(o, Capsule) else coal.Box(*o.size)
            expected = _coal_distance(robot, st, link, shape, coal.Transform3s(o.rotation, o.position))
            if expected > 1e-6:
                assert abs(d - expected) < 1e-7, (link, name, d, expected)
            else:
                assert d < 1e-6, (link, name, d, expected)


def test_box_penetration_depth_is_the_nearest_face():
    """A link axis point inside a box: the distance is −(depth to the nearest face) − the link radius."""
    robot = load_robot("planar3")
    st = State(robot, robot.q_home)
    shape = robot.links[1]
    mid = 0.5 * (st.data.oMi[shape.joint].act(shape.a_local) + st.data.oMi[shape.joint].act(shape.b_local))
    axis = st.data.oMi[shape.joint].act(shape.b_local) - st.data.oMi[shape.joint].act(shape.a_local)
    side = np.cross([0.0, 0.0, 1.0], axis / np.linalg.norm(axis))
    # a thin box across the link, its face 0.01 m beyond the axis on one side
    box = Box([0.05, 0.05, 0.05], mid + 0.015 * side, rotation_z_to_side(side), name="slab")
    st = State(robot, robot.q_home, Scene([box]))
    cp = next(c for c in st.critical_points() if c.link == shape.name)
    assert cp.distance < -shape.radius
    assert cp.distance == pytest.approx(-(0.025 - 0.015) - shape.radius, abs=1e-9)
    np.testing.assert_allclose(cp.normal, -side, atol=1e-9)


def rotation_z_to_side(side):
    """A rotation whose local x axis is ``side`` and z the world z (planar arms move in the xy plane)."""
    x = side / np.linalg.norm(side)
    z = np.array([0.0, 0.0, 1.0])
    return np.column_stack([x, np.cross(z, x), z])


_MIXED_URDF = """<robot name="mixed">
  <link name="base"/>
  <link name="upper"><collision><origin xyz="0 0 0.2"/><geometry><cylinder radius="0.04" length="0.4"/></geometry>
  </collision></link>
  <link name="fore"><collision><origin xyz="0 0 0.15"/><geometry><box size="0.06 0.08 0.3"/></geometry>
  </collision></link>
  <link name="hand"><collision><geometry><sphere radius="0.05"/></geometry></collision></link>
  <link name="ee"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="upper"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="1" velocity="2"/></joint>
  <joint name="j2" type="revolute"><parent link="upper"/><child link="fore"/><origin xyz="0 0 0.4"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="1" velocity="2"/></joint>
  <joint name="j3" type="revolute"><parent link="fore"/><child link="hand"/><origin xyz="0 0 0.3"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="1" velocity="2"/></joint>
  <joint name="tool" type="fixed"><parent link="hand"/><child link="ee"/><origin xyz="0 0 0.05"/></joint>
</robot>"""


def test_non_primitive_robot_shapes_go_through_coal_beside_the_kernels(tmp_path):
    """A user URDF with a box link: its pairs come from coal, the capsule and sphere links' from the kernels,
    in one critical set; every distance equals coal's and n^T J_o is the distance's derivative."""
    import coal

    path = tmp_path / "mixed.urdf"
    path.write_text(_MIXED_URDF)
    robot = tq.Robot.from_urdf(path)
    assert [s.primitive for s in robot.links] == [True, False, True]
    scene = Scene([Sphere(0.05, [0.25, 0.0, 0.5], name="ball"), Box([0.1, 0.1, 0.1], [-0.2, 0.0, 0.6], name="box"),
                   Capsule.between([0.2, -0.2, 0.2], [0.2, 0.2, 0.2], 0.03, name="bar")])
    q = np.array([0.3, 0.8, -0.4])
    st = State(robot, q, scene)
    cs = st.critical_set(np.inf)
    assert len(cs) == 3 * 3
    shapes = {"ball": coal.Sphere(0.05), "box": coal.Box(0.1, 0.1, 0.1), "bar": coal.Capsule(0.03, 0.4)}
    for link, name, d in zip(cs.links, cs.obstacles, cs.distance, strict=True):
        o = scene[name]
        expected = _coal_distance(robot, st, link, shapes[name], coal.Transform3s(o.rotation, o.position))
        assert abs(d - expected) < 1e-7, (link, name, d, expected)
    for k, (link, name) in enumerate(zip(cs.links, cs.obstacles, strict=True)):
        grad = []
        for i in range(robot.nv):
            dq = np.zeros(robot.nv)
            dq[i] = EPS
            plus = State(robot, q + dq, scene).critical_set(np.inf)
            minus = State(robot, q - dq, scene).critical_set(np.inf)
            grad.append((plus.distance[k] - minus.distance[k]) / (2 * EPS))
        np.testing.assert_allclose(cs.jacobian_1d[k], grad, atol=1e-5, err_msg=f"{link}-{name}")


def test_self_collision_distances_agree_with_coal():
    """Every self-collision pair of dual_lwr (compiled capsule–capsule) equals coal's distance."""
    import coal

    robot = load_robot("dual_lwr")
    rng = np.random.default_rng(31)
    geoms = robot.collision_model.geometryObjects
    by_name = {s.name: s for s in robot.links}
    for _ in range(4):
        st = State(robot, robot.random_configuration(rng, margin=0.1), self_collision=True)
        cs = st.critical_set(np.inf)
        assert len(cs) == len(robot.self_collision_pairs())
        for link, other, d in zip(cs.links, cs.obstacles, cs.distance, strict=True):
            o = by_name[other]
            tf = coal.Transform3s(st.data.oMi[o.joint] * geoms[o.geometry_index].placement)
            expected = _coal_distance(robot, st, link, geoms[o.geometry_index].geometry, tf)
            if expected > 1e-6:
                assert abs(d - expected) < 1e-7, (link, other, d, expected)


def test_self_collision_pairs_between_the_two_arms():
    robot = load_robot("dual_lwr")
    st = State(robot, robot.q_home, self_collision=True)
    pairs = {(c.link.split("_")[0], c.obstacle.split("_")[0]) for c in st.critical_points()}
    assert ("left", "right") in pairs
    assert all(c.distance > 0 for c in st.critical_points()), "home configuration must be collision free"


def test_scene_add_remove_and_index():
    scene = Scene()
    ball = scene.add(Sphere(0.1, [0, 0, 0], name="ball"))
    assert scene["ball"] is ball and "ball" in scene and len(scene) == 1
    robot = load_robot("planar3")
    st = State(robot, robot.q_home, scene)
    assert len(st.critical_points()) == robot.nq
    scene.remove("ball")
    st.update(robot.q_home)
    assert st.critical_points() == []


# -- bad input ------------------------------------------------------------------------------------------------
def test_unknown_robot_lists_bundled():
    with pytest.raises(tq.UnknownNameError, match=r"unknown robot .ur5.*dual_lwr.*planar5"):
        load_robot("ur5")


def test_unknown_frame_lists_frames():
    st = State(load_robot("planar3"))
    with pytest.raises(tq.UnknownNameError) as err:
        st.frame_pose("tool0")
    assert "ee" in str(err.value) and "tool0" in str(err.value)


def test_unknown_obstacle_lists_names():
    scene = Scene([Sphere(0.1, [0, 0, 0], name="ball")])
    with pytest.raises(tq.UnknownNameError, match="ball"):
        scene["cube"]


@pytest.mark.parametrize("q", [np.zeros(4), [0.0, np.nan, 0.0], [np.inf, 0, 0], "abc"])
def test_bad_configuration(q):
    robot = load_robot("planar3")
    with pytest.raises(tq.TaskqpError):
        State(robot, q)


def test_wrong_size_gives_expected_and_received():
    with pytest.raises(tq.ShapeError, match=r"expected shape \(3,\), received \(4,\)"):
        State(load_robot("planar3"), np.zeros(4))


@pytest.mark.parametrize("make", [lambda: Sphere(0.0), lambda: Sphere(-1.0), lambda: Capsule(-0.1, 0.2),
                                  lambda: Box([0.1, 0.0, 0.1]), lambda: PointCloud(np.zeros((0, 3)))])
def test_non_positive_sizes(make):
    with pytest.raises(tq.InvalidInputError):
        make()


def test_missing_and_malformed_urdf(tmp_path):
    with pytest.raises(tq.URDFError, match="not found"):
        tq.Robot.from_urdf(tmp_path / "nothing.urdf")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(tq.URDFError, match="cannot parse"):
        tq.Robot.from_urdf(bad)


def test_duplicate_obstacle_name():
    scene = Scene([Sphere(0.1, [0, 0, 0], name="ball")])
    with pytest.raises(tq.InvalidInputError, match="already"):
        scene.add(Sphere(0.2, [1, 0, 0], name="ball"))


def test_resizing_an_obstacle_is_seen_at_next_update():
    robot = tq.load_robot("lwr")
    p = State(robot, robot.q_home).frame_position("ee")
    bar = Capsule.between(p + [0.3, -0.2, 0.0], p + [0.3, 0.2, 0.0], 0.05, name="bar")
    ball = Sphere(0.05, p + [0.0, 0.3, 0.0], name="ball")
    scene = Scene([bar, ball])
    st = State(robot, robot.q_home, scene)
    before = {c.obstacle: c.distance for c in st.critical_points() if c.link == "lwr_link_7"}
    bar.radius = 0.15
    ball.radius = 0.1
    st.update(robot.q_home)
    after = {c.obstacle: c.distance for c in st.critical_points() if c.link == "lwr_link_7"}
    assert np.isclose(after["bar"], before["bar"] - 0.1, atol=1e-9)
    assert np.isclose(after["ball"], before["ball"] - 0.05, atol=1e-12)


def test_placement_view_follows_pinocchio_and_matches_the_copy_path():
    """The zero-copy view of data.oMi reads the new placements after every update, and a State forced onto
    the copying fallback gives the same distances, points and Jacobians."""
    from taskqp.state import _copy_placement_rows

    robot = load_robot("dual_lwr")
    rng = np.random.default_rng(11)
    scene = _scene_near(robot, rng, count=6)
    fast = State(robot, robot.q_home, scene)
    slow = State(robot, robot.q_home, scene)
    assert fast._placements is not None
    slow._placements = None
    for _ in range(5):
        q = robot.random_configuration(rng, margin=0.1)
        fast.update(q)
        slow.update(q)
        np.testing.assert_array_equal(fast._placements, _copy_placement_rows(fast.data.oMi))
        np.testing.assert_array_equal(fast.frame_placements(), _copy_placement_rows(fast.data.oMf))
        a, b = fast.critical_set(np.inf), slow.critical_set(np.inf)
        np.testing.assert_allclose(a.distance, b.distance, atol=1e-14)
        np.testing.assert_allclose(a.point_robot, b.point_robot, atol=1e-14)
        np.testing.assert_allclose(a.jacobian_1d, b.jacobian_1d, atol=1e-14)


def test_critical_sets_are_not_changed_by_the_next_update():
    robot = load_robot("lwr")
    scene = _scene_near(robot, np.random.default_rng(12), count=5)
    st = State(robot, robot.q_home, scene)
    cs = st.critical_set(np.inf)
    kept = (cs.distance.copy(), cs.jacobian_1d.copy(), list(cs.links))
    st.update(robot.q_home + 0.3)
    assert not np.allclose(st.critical_set(np.inf).distance, kept[0])
    np.testing.assert_array_equal(cs.distance, kept[0])
    np.testing.assert_array_equal(cs.jacobian_1d, kept[1])
    assert list(cs.links) == kept[2]


def test_obstacle_on_a_link_axis_gets_a_unit_normal_perpendicular_to_it():
    """A sphere centred on the capsule axis: the distance is −(r_link + r_ball) and the normal is a
    deterministic unit vector perpendicular to the axis (no NaN)."""
    robot = load_robot("planar3")
    st = State(robot, robot.q_home)
    shape = robot.links[1]
    a = st.data.oMi[shape.joint].act(shape.a_local)
    b = st.data.oMi[shape.joint].act(shape.b_local)
    st = State(robot, robot.q_home, Scene([Sphere(0.02, (a + b) / 2, name="on_axis")]))
    cp = next(c for c in st.critical_points() if c.link == shape.name)
    assert np.isclose(cp.distance, -(shape.radius + 0.02))
    assert np.isclose(np.linalg.norm(cp.normal), 1.0)
    assert abs(cp.normal @ (b - a)) < 1e-12


def test_critical_points_behave_as_a_list():
    robot = load_robot("planar5")
    st = State(robot, robot.q_home, Scene([Sphere(0.2, [0.55, 1.05, 0.0], name="o")]))
    points = st.critical_points()
    assert len(points) == robot.nq == len(list(points))
    assert [c.link for c in points[:2]] == [c.link for c in list(points)[:2]]
    assert points[-1].link == list(points)[-1].link
    assert st.critical_points(-1.0) == []


def _kernel_capsule_pair(a1, b1, r1, a2, b2, r2):
    """The kernel's row for two world capsules (robot first)."""
    from taskqp.geometry import solid_kernels as sk

    row = np.empty(13)
    sk._capsule_row(np.asarray(a1, float), np.asarray(b1, float) - a1, r1, np.asarray(a2, float),
                    np.asarray(b2, float) - a2, r2, row)
    return row


def _coal_capsules(a1, b1, r1, a2, b2, r2):
    import coal

    from taskqp.scene import rotation_z_to

    def shape(a, b, r):
        a, b = np.asarray(a, float), np.asarray(b, float)
        axis = b - a
        R = rotation_z_to(axis) if np.linalg.norm(axis) > 0 else np.eye(3)
        return coal.Capsule(r, float(np.linalg.norm(axis))), coal.Transform3s(R, (a + b) / 2)

    (s1, t1), (s2, t2) = shape(a1, b1, r1), shape(a2, b2, r2)
    return coal.distance(s1, t1, s2, t2, coal.DistanceRequest(), coal.DistanceResult())


@pytest.mark.parametrize("case", ["parallel", "parallel_offset", "collinear", "crossing", "skew", "point_segment",
                                  "points", "end_to_end"])
def test_capsule_pair_kernel_in_degenerate_configurations(case):
    """Segment–segment closest points where the generic formula breaks down (parallel or collinear axes,
    crossing axes, zero-length capsules): distance equals coal's, the normal is a unit vector and the points
    satisfy p_robot − p_other = d n."""
    a1, b1 = np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])
    other = {"parallel": ([0.2, 0.3, 0.0], [0.8, 0.3, 0.0]), "parallel_offset": ([1.5, 0.3, 0.0], [2.5, 0.3, 0.0]),
             "collinear": ([1.4, 0.0, 0.0], [2.0, 0.0, 0.0]), "crossing": ([0.5, -0.5, 0.0], [0.5, 0.5, 0.0]),
             "skew": ([0.3, -0.5, 0.4], [0.6, 0.5, 0.4]), "point_segment": ([0.4, 0.5, 0.0], [0.4, 0.5, 0.0]),
             "points": ([0.0, 0.0, 0.7], [0.0, 0.0, 0.7]), "end_to_end": ([1.0, 0.0, 0.0], [1.0, 1.0, 0.0])}[case]
    if case == "points":
        b1 = a1.copy()
    a2, b2 = np.array(other[0]), np.array(other[1])
    row = _kernel_capsule_pair(a1, b1, 0.05, a2, b2, 0.04)
    n = row[1:4]
    assert np.isclose(np.linalg.norm(n), 1.0)
    np.testing.assert_allclose(row[4:7] - row[7:10], row[0] * n, atol=1e-12)
    expected = _coal_capsules(a1, b1, 0.05, a2, b2, 0.04)
    if expected > 0:
        assert row[0] == pytest.approx(expected, abs=1e-9)
    else:  # crossing axes: both capsules overlap by their radii
        assert row[0] == pytest.approx(-0.09, abs=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=12, max_size=12), st.floats(0.0, 0.1), st.floats(0.01, 0.1))
def test_capsule_pair_kernel_equals_coal(coords, r1, r2):
    a1, b1, a2, b2 = (np.array(coords[i:i + 3]) for i in range(0, 12, 3))
    expected = _coal_capsules(a1, b1, max(r1, 1e-9), a2, b2, r2)
    assume(expected > 1e-6)
    row = _kernel_capsule_pair(a1, b1, max(r1, 1e-9), a2, b2, r2)
    assert row[0] == pytest.approx(expected, abs=1e-8)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-0.6, 0.6), min_size=6, max_size=6), st.lists(st.floats(-3.0, 3.0), min_size=3,
                                                                          max_size=3),
       st.lists(st.floats(0.02, 0.3), min_size=3, max_size=3), st.floats(0.0, 0.05))
def test_capsule_box_kernel_equals_coal(ends, turn, size, radius):
    """The capsule–box line search equals coal's distance outside contact, for any box orientation."""
    import coal

    from taskqp.geometry import solid_kernels as sk

    a, b = np.array(ends[:3]), np.array(ends[3:])
    R = pin.exp3(np.array(turn))
    centre = np.array([0.05, -0.02, 0.1])
    solid = np.zeros(sk.SOLID_COLUMNS)
    solid[0], solid[1:4], solid[4:13], solid[13:16] = sk.BOX, centre, R.ravel(order="F"), 0.5 * np.array(size)
    point, closest, normal = np.empty(3), np.empty(3), np.empty(3)
    d = sk._capsule_box(a, b - a, solid, point, closest, normal) - radius
    axis = b - a
    length = float(np.linalg.norm(axis))
    frame = rotation_z_to(axis) if length > 0 else np.eye(3)
    expected = coal.distance(coal.Capsule(max(radius, 1e-9), length), coal.Transform3s(frame, (a + b) / 2),
                             coal.Box(*size), coal.Transform3s(R, centre), coal.DistanceRequest(),
                             coal.DistanceResult())
    assume(expected > 1e-6)
    assert d == pytest.approx(expected, abs=1e-8)
    assert np.isclose(np.linalg.norm(normal), 1.0)


def test_deep_copied_state_follows_its_own_updates():
    """copy.deepcopy gives a State with its own pinocchio data and placement views: updating the copy moves
    its distances and leaves the original alone."""
    import copy

    robot = load_robot("lwr")
    st = State(robot, robot.q_home, _scene_near(robot, np.random.default_rng(4), count=3))
    twin = copy.deepcopy(st)
    np.testing.assert_array_equal(twin.critical_set(np.inf).distance, st.critical_set(np.inf).distance)
    q = robot.q_home + 0.3
    twin.update(q)
    expected = State(robot, q, st.scene).critical_set(np.inf).distance
    np.testing.assert_allclose(twin.critical_set(np.inf).distance, expected, atol=1e-14)
    assert not np.allclose(twin.critical_set(np.inf).distance, st.critical_set(np.inf).distance)
