"""Nothing a State caches goes stale: after any change of its scene, obstacles or copies, the State gives the
answer of a State built fresh from the same robot, q and obstacles."""

from __future__ import annotations

import copy

import numpy as np
import pytest

import taskqp as tq
from taskqp.scene import Box, Capsule, PointCloud, Scene, Sphere
from taskqp.state import State


@pytest.fixture(scope="module")
def lwr():
    return tq.load_robot("lwr")


def _pairs(state: State) -> dict[tuple[str, str], float]:
    """Every (link, obstacle) distance of the state's pair table, m."""
    cs = state.critical_set(np.inf)
    return {(link, obs): float(d) for link, obs, d in zip(cs.links, cs.obstacles, cs.distance, strict=True)}


def _assert_fresh(state: State) -> None:
    """``state`` agrees with a State built now from the same robot, q, scene and self-collision flag."""
    fresh = State(state.robot, state.q.copy(), state.scene, state.self_collision)
    got, expected = _pairs(state), _pairs(fresh)
    assert got.keys() == expected.keys()
    for key, d in expected.items():
        assert got[key] == pytest.approx(d, abs=1e-12), key
    assert state.min_distance()[0] == pytest.approx(fresh.min_distance()[0], abs=1e-12)


def _scene_at_tool(state: State) -> tuple[Scene, np.ndarray]:
    p = state.frame_position("ee")
    scene = Scene([Sphere(0.05, p + [0.0, 0.3, 0.0], name="ball"),
                   Capsule.between(p + [0.3, 0.1, 0.0], p + [0.3, 0.5, 0.0], 0.05, name="bar"),
                   Box([0.1, 0.2, 0.1], p + [-0.3, 0.0, 0.0], name="crate"),
                   PointCloud(p + np.array([[0.0, -0.3, 0.0], [0.05, -0.3, 0.0]]), 0.02, name="cloud")])
    return scene, p


def test_assigning_a_new_scene_uses_its_obstacles_at_once(lwr):
    """The issue's reproducer: a far obstacle, then a Scene with one at the tool. The old State reported the
    far one's 2.35 m; it must report the penetration a fresh State reports, before and after the next update."""
    state = State(lwr, lwr.q_home, Scene([Sphere(0.1, [3.0, 0.0, 0.0], name="far")]))
    assert state.min_distance()[0] > 2.0
    state.scene = Scene([Sphere(0.1, state.frame_position("ee"), name="near")])
    assert state.min_distance()[0] < 0.0
    assert state.min_distance()[2] == "near"
    _assert_fresh(state)
    state.update(lwr.q_home + 0.05)
    _assert_fresh(state)


def test_a_scene_with_the_same_version_counters_is_not_mistaken_for_the_old_one(lwr):
    """Two scenes built alike have equal counters: the State must still read the second one."""
    state = State(lwr, lwr.q_home, Scene([Sphere(0.1, [3.0, 0.0, 0.0], name="a")]))
    other = Scene([Sphere(0.1, [0.0, 3.0, 0.0], name="b")])
    assert (other.structure_version, other.motion_version) == (state.scene.structure_version,
                                                               state.scene.motion_version)
    state.scene = other
    state.update(lwr.q_home)
    assert {obs for _, obs in _pairs(state)} == {"b"}
    _assert_fresh(state)


def test_state_scene_refuses_what_is_not_a_scene(lwr):
    state = State(lwr, lwr.q_home)
    with pytest.raises(tq.InvalidInputError, match="expected a taskqp Scene"):
        state.scene = [Sphere(0.1, [1.0, 0.0, 0.0])]  # type: ignore[assignment]


def _grow_ball(scene: Scene) -> None:
    scene["ball"].radius = 0.2


def _lengthen_bar(scene: Scene) -> None:
    scene["bar"].length = 0.9


def _resize_crate(scene: Scene) -> None:
    scene["crate"].size = [0.5, 0.5, 0.5]


def _move_cloud_points(scene: Scene) -> None:
    scene["cloud"].points = scene["cloud"].points + [0.0, 0.2, 0.0]


def _replace_cloud_with_more_points(scene: Scene) -> None:
    scene["cloud"].points = np.random.default_rng(0).normal(scene["cloud"].position, 0.1, (9, 3))


def _inflate_cloud(scene: Scene) -> None:
    scene["cloud"].radius = 0.15


def _add_obstacle(scene: Scene) -> None:
    scene.add(Sphere(0.1, scene["ball"].position + [0.0, -0.1, 0.0], name="new"))


def _remove_obstacle(scene: Scene) -> None:
    scene.remove("bar")


def _rename_obstacle(scene: Scene) -> None:
    scene["ball"].name = "renamed"


def _turn_crate(scene: Scene) -> None:
    c, s = np.cos(0.7), np.sin(0.7)
    scene["crate"].rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


CHANGES = [_grow_ball, _lengthen_bar, _resize_crate, _move_cloud_points, _replace_cloud_with_more_points,
           _inflate_cloud, _add_obstacle, _remove_obstacle, _rename_obstacle, _turn_crate]


@pytest.mark.parametrize("change", CHANGES, ids=lambda f: f.__name__.lstrip("_"))
def test_an_obstacle_changed_after_the_state_was_built_is_seen_at_the_next_update(lwr, change):
    """Every setter of an obstacle or scene bumps the scene's counters: the next update equals a fresh State."""
    state = State(lwr, lwr.q_home)
    scene, _ = _scene_at_tool(state)
    state.scene = scene
    before = _pairs(state)
    change(scene)
    state.update(lwr.q_home)
    _assert_fresh(state)
    assert _pairs(state) != before  # the change moved at least one distance (or the set of pairs)


def test_renamed_obstacle_is_indexed_by_its_new_name_and_clashes_are_refused():
    ball, box = Sphere(0.1, name="ball"), Box([0.1, 0.1, 0.1], [1.0, 0.0, 0.0], name="box")
    scene = Scene([ball, box])
    ball.name = "orb"
    assert scene.names == ["orb", "box"] and scene["orb"] is ball and "ball" not in scene
    with pytest.raises(tq.InvalidInputError, match="already in the scene"):
        ball.name = "box"
    assert ball.name == "orb"


def test_a_point_cloud_with_a_motion_moves_its_points(lwr):
    """``motion`` translates the whole cloud, not only its centroid: distances equal those of a cloud built at
    the moved points."""
    state = State(lwr, lwr.q_home)
    scene, p = _scene_at_tool(state)
    cloud = scene["cloud"]
    start = cloud.points.copy()
    cloud.motion = lambda t: p + [0.0, -0.3 + 0.1 * t, 0.0]
    state.scene = scene
    scene.set_time(1.0)
    state.update(lwr.q_home)
    _assert_fresh(state)
    shift = cloud.points - start
    np.testing.assert_allclose(shift, shift[0] + np.zeros_like(shift), atol=1e-15)
    np.testing.assert_allclose(cloud.point_velocities, np.tile([0.0, 0.1, 0.0], (len(start), 1)), atol=1e-6)


def test_toggling_self_collision_rebuilds_the_pairs():
    robot = tq.load_robot("dual_lwr")
    state = State(robot, robot.q_home)
    assert state.pair_count() == 0
    state.self_collision = True
    assert state.pair_count() > 0
    _assert_fresh(state)
    with pytest.raises(tq.InvalidInputError, match="True or False"):
        state.self_collision = "yes"  # type: ignore[assignment]


@pytest.mark.parametrize("copier", [copy.copy, copy.deepcopy], ids=["copy", "deepcopy"])
def test_copies_of_a_state_are_independent(lwr, copier):
    """A copy owns its pinocchio data: updating it moves its frames and distances, never the original's."""
    scene, _ = _scene_at_tool(State(lwr, lwr.q_home))
    state = State(lwr, lwr.q_home, scene)
    pose = state.frame_pose("ee").homogeneous.copy()
    distances = _pairs(state)
    twin = copier(state)
    assert twin.data is not state.data
    twin.update(lwr.q_home + 0.3)
    np.testing.assert_array_equal(state.frame_pose("ee").homogeneous, pose)
    assert _pairs(state) == distances
    assert not np.allclose(twin.frame_pose("ee").homogeneous, pose)
    _assert_fresh(twin)
    _assert_fresh(state)


def test_a_shallow_copy_shares_the_scene_and_a_deep_copy_does_not(lwr):
    scene, _ = _scene_at_tool(State(lwr, lwr.q_home))
    state = State(lwr, lwr.q_home, scene)
    shallow, deep = copy.copy(state), copy.deepcopy(state)
    scene["ball"].radius = 0.25
    shallow.update(state.q)
    deep.update(state.q)
    assert shallow.scene is scene and deep.scene is not scene
    assert deep.scene["ball"].radius == 0.05
    _assert_fresh(shallow)
    _assert_fresh(deep)


def test_obstacle_arrays_are_read_only_views():
    """Writing into a returned array would bypass the setters that tell the scenes: numpy refuses it."""
    cloud = PointCloud(np.zeros((3, 3)), 0.01, name="cloud")
    box = Box([0.1, 0.2, 0.3], name="box")
    for array in (cloud.points, cloud.velocity, cloud.point_velocities, cloud.position, box.size,
                  box.position, box.velocity):
        with pytest.raises(ValueError, match="read-only"):
            array[0] = 1.0


def test_robot_limit_setters_bump_the_version():
    robot = tq.load_robot("planar3")
    start = robot.version
    robot.v_max = robot.v_max * 0.5
    robot.q_max = robot.q_max - 0.1
    robot.q_min = robot.q_min + 0.1
    robot.set_position_limits(robot.q_min - 0.1, robot.q_max + 0.1)
    robot.q_home = robot.q_home * 0.5
    assert robot.version == start + 5
    for array in (robot.q_min, robot.q_max, robot.v_max, robot.q_home):
        with pytest.raises(ValueError, match="read-only"):
            array[0] = 0.0
    with pytest.raises(AttributeError):
        robot.version = 0  # type: ignore[misc]


def test_copies_of_obstacles_and_scenes_do_not_share_membership():
    """A copied obstacle is in no scene, a copied scene has its own index, and a deep-copied scene's
    obstacles report to the copy only: changing one side never bumps the other's counters."""
    ball = Sphere(0.1, name="ball")
    scene = Scene([ball])
    versions = (scene.structure_version, scene.motion_version)
    twin = copy.copy(ball)
    twin.radius = 0.3
    Scene([twin])
    assert (scene.structure_version, scene.motion_version) == versions and ball.radius == 0.1
    shallow = copy.copy(scene)
    shallow.add(Sphere(0.1, name="other"))
    assert scene.names == ["ball"] and shallow["ball"] is ball
    deep = copy.deepcopy(scene)
    deep["ball"].position = [1.0, 0.0, 0.0]
    assert deep.motion_version > 0 and scene["ball"].position[0] == 0.0
    ball.radius = 0.2  # the original reports to both scenes that hold it, not to the deep copy
    assert deep["ball"].radius == 0.1 and scene.structure_version > versions[0]
    assert shallow.structure_version > 1


def test_an_array_the_caller_keeps_writing_into_does_not_move_the_obstacle_unseen(lwr):
    """Setters keep their own copy: writing later into the array that was assigned changes nothing, so the
    State's distances never differ from what the scene's counters announce."""
    state = State(lwr, lwr.q_home)
    where = state.frame_position("ee") + [0.0, 0.3, 0.0]
    ball = Sphere(0.05, where, name="ball")
    state.scene = Scene([ball])
    limits = np.full(lwr.nv, 1.5)
    robot = tq.load_robot("lwr")
    robot.v_max = limits
    where[1] -= 0.3  # onto the tool, in the caller's array only
    limits[:] = -1.0
    state.update(lwr.q_home)
    _assert_fresh(state)
    assert state.min_distance()[0] > 0.1 and np.all(robot.v_max == 1.5)
