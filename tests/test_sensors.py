"""Human frames, stream files, the tracker (frames → moving obstacles) and the synthetic human arm."""

from __future__ import annotations

import dataclasses
import itertools
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import taskqp as tq
from taskqp.exceptions import InvalidInputError, ShapeError
from taskqp.perception import (
    ARM_EDGES,
    DroppedFrameWarning,
    HumanFrame,
    HumanStream,
    HumanStreamWarning,
    HumanTracker,
    InvalidPointWarning,
    StampOrderWarning,
    look_at,
    synthetic_human_arm,
)
from taskqp.scene import Capsule, PointCloud, Scene

CAMERA = look_at([2.0, 0.3, 1.2], [0.2, 0.2, 0.6])
SHOULDER = (0.2, 0.62, 1.05)
KEYFRAMES = [(0.1, (0.20, 0.62, 0.52)), (1.0, (0.19, 0.14, 0.78))]


def arm(kind: str = "skeleton", noise: float = 0.0, **kwargs) -> HumanStream:
    return synthetic_human_arm(KEYFRAMES, SHOULDER, CAMERA, kind=kind, noise=noise, **kwargs)


def to_base(points: np.ndarray) -> np.ndarray:
    return np.array([CAMERA.act(p) for p in points])


def tracker(mode: str = "capsules", **kwargs) -> tuple[HumanTracker, Scene]:
    scene = Scene()
    return HumanTracker(CAMERA, scene, mode=mode, **kwargs), scene


def feed(tr: HumanTracker, frames) -> list[warnings.WarningMessage]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for frame in frames:
            tr.update(frame)
            assert_finite(tr)
    return caught


def assert_finite(tr: HumanTracker) -> None:
    for obstacle in tr.obstacles:
        assert np.all(np.isfinite(obstacle.position)) and np.all(np.isfinite(obstacle.velocity))
        if isinstance(obstacle, PointCloud):
            assert np.all(np.isfinite(obstacle.points)) and np.all(np.isfinite(obstacle.point_velocities))
    if tr.velocities is not None:
        assert np.all(np.isfinite(tr.velocities))


# -- frames and files ------------------------------------------------------------------------------------
def test_frame_validates_its_input() -> None:
    with pytest.raises(ShapeError):
        HumanFrame(0.0, np.zeros((4, 2)))
    with pytest.raises(ShapeError):
        HumanFrame(0.0, np.zeros((0, 3)))
    with pytest.raises(InvalidInputError, match="skeleton, cloud"):
        HumanFrame(0.0, np.zeros((4, 3)), kind="mesh")
    with pytest.raises(InvalidInputError):
        HumanFrame("soon", np.zeros((4, 3)))  # type: ignore[arg-type]
    frame = HumanFrame(0.5, [[0.0, np.nan, 1.0]])
    assert frame == HumanFrame(0.5, [[0.0, np.nan, 1.0]])  # NaN points compare equal
    assert not frame.points.flags.writeable


def awkward_stream() -> HumanStream:
    """Skeleton frames and cloud frames with a lost point, a repeated and a backwards stamp, a NaN stamp."""
    stream = arm(noise=0.003)[:6] + arm(kind="cloud", n_cloud=9)[:3]
    stream[2] = HumanFrame(stream[2].t, np.where(np.arange(4)[:, None] == 1, np.nan, stream[2].points))
    stream[3] = HumanFrame(stream[2].t, stream[3].points)   # duplicate stamp
    stream[4] = HumanFrame(0.01, stream[4].points)          # out of order
    stream[5] = HumanFrame(np.nan, stream[5].points)
    return HumanStream(stream)


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_stream_round_trip_gives_the_same_frames(tmp_path: Path, suffix: str) -> None:
    stream = awkward_stream()
    loaded = HumanStream.load(stream.save(tmp_path / f"human{suffix}"))
    assert isinstance(loaded, HumanStream)
    assert len(loaded) == len(stream)
    assert all(a == b for a, b in zip(loaded, stream, strict=True))
    assert [f.kind for f in loaded] == [f.kind for f in stream]


def test_csv_format_is_documented_columns(tmp_path: Path) -> None:
    path = arm()[:2].save(tmp_path / "two.csv")
    lines = [line for line in path.read_text().splitlines() if not line.startswith("#")]
    assert lines[0] == "frame,t,kind,point_index,x,y,z"
    assert len(lines) == 1 + 2 * 4
    assert lines[5].startswith("1,0.03333333333333333,skeleton,0,")


def test_load_rejects_bad_files(tmp_path: Path) -> None:
    with pytest.raises(InvalidInputError, match=r"\.csv or \.npz"):
        arm().save(tmp_path / "human.txt")
    with pytest.raises(InvalidInputError, match="no file"):
        HumanStream.load(tmp_path / "missing.csv")
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x,y,z\n0,1,2,3\n")
    with pytest.raises(InvalidInputError, match="header"):
        HumanStream.load(bad)
    bad.write_text("frame,t,kind,point_index,x,y,z\n0,0.0,skeleton,0,1,2,oops\n")
    with pytest.raises(InvalidInputError, match="line 2"):
        HumanStream.load(bad)


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_saved_stream_gives_the_same_run(tmp_path: Path, suffix: str) -> None:
    from taskqp.scenarios.human import LWR_HUMAN

    scenario = dataclasses.replace(LWR_HUMAN, duration=1.4)
    path = scenario.stream().save(tmp_path / f"recording{suffix}")
    live = scenario.run("ap", progress=False)
    replay = dataclasses.replace(scenario, recording=str(path)).run("ap", progress=False)
    assert live.min_distance.min() < scenario.d_i, "the human is seen by the controller in this window"
    np.testing.assert_array_equal(replay.q, live.q)
    np.testing.assert_array_equal(replay.min_distance, live.min_distance)


# -- tracker ---------------------------------------------------------------------------------------------
def test_capsules_follow_the_skeleton_in_the_base_frame() -> None:
    stream = arm()
    tr, scene = tracker()
    tr.update(stream[0])
    capsules = list(scene)
    assert [o.name for o in capsules] == ["human_0_1", "human_1_2", "human_2_3"]
    assert all(isinstance(o, Capsule) and o.radius == 0.06 for o in capsules)
    version = scene.structure_version
    for frame in stream[1:]:
        tr.update(frame)
    assert list(scene) == capsules and scene.structure_version == version, "the same obstacles move"
    joints = to_base(stream[-1].points)
    for capsule, (i, j) in zip(capsules, ARM_EDGES, strict=True):
        a, b = capsule.endpoints()
        np.testing.assert_allclose(0.5 * (a + b), 0.5 * (joints[i] + joints[j]), atol=1e-12)
        np.testing.assert_allclose(np.cross(b - a, joints[j] - joints[i]), 0.0, atol=1e-12)
    np.testing.assert_allclose([c.length for c in capsules], [0.30, 0.27, 0.08], atol=1e-9)


def test_velocities_equal_finite_differences() -> None:
    stream = arm(noise=0.002)
    tr, _ = tracker()
    tr.update(stream[0])
    np.testing.assert_array_equal(tr.velocities, 0.0)
    for previous, frame in itertools.pairwise(stream):
        tr.update(frame)
        fd = (to_base(frame.points) - to_base(previous.points)) / (frame.t - previous.t)
        np.testing.assert_allclose(tr.velocities, fd, atol=1e-9)
        for capsule, (i, j) in zip(tr.obstacles, ARM_EDGES, strict=True):
            np.testing.assert_allclose(capsule.velocity, 0.5 * (fd[i] + fd[j]), atol=1e-9)


def test_cloud_velocities_per_point() -> None:
    stream = arm(kind="cloud", n_cloud=30, noise=0.001)
    tr, scene = tracker("cloud", radius=0.02)
    tr.update(stream[0])
    cloud = scene["human"]
    for previous, frame in itertools.pairwise(stream):
        tr.update(frame)
        fd = (to_base(frame.points) - to_base(previous.points)) / (frame.t - previous.t)
        np.testing.assert_allclose(cloud.point_velocities, fd, atol=1e-9)
        np.testing.assert_allclose(cloud.points, to_base(frame.points), atol=1e-12)
    assert scene["human"] is cloud and cloud.radius == 0.02


def test_dropped_frames_warn_and_use_the_mean_velocity_over_the_gap() -> None:
    stream = arm()
    kept = stream[:10] + stream[13:20]
    tr, _ = tracker()
    caught = feed(tr, kept[:11])
    assert [w.category for w in caught] == [DroppedFrameWarning]
    assert "frame(s) dropped" in str(caught[0].message)
    gap_fd = (to_base(kept[10].points) - to_base(kept[9].points)) / (kept[10].t - kept[9].t)
    np.testing.assert_allclose(tr.velocities, gap_fd, atol=1e-9)
    assert not feed(tr, kept[11:]), "regular frames after the gap do not warn"


def test_a_long_gap_resets_the_velocity() -> None:
    stream = arm(duration=2.0)
    tr, _ = tracker(max_gap=0.3)
    caught = feed(tr, [*stream[:5], stream[40]])
    assert any(w.category is DroppedFrameWarning and "reset" in str(w.message) for w in caught)
    np.testing.assert_array_equal(tr.velocities, 0.0)


def test_lost_joint_is_held_and_never_gives_nan() -> None:
    stream = arm()
    tr, _ = tracker()
    feed(tr, stream[:5])
    held = tr.positions[2].copy()
    lost = stream[5].points.copy()
    lost[2] = np.nan
    caught = feed(tr, [HumanFrame(stream[5].t, lost)])
    assert [w.category for w in caught] == [InvalidPointWarning]
    np.testing.assert_array_equal(tr.positions[2], held)
    np.testing.assert_array_equal(tr.velocities[2], 0.0)
    assert tr.accepted == 6


def test_lost_joint_in_the_first_frame_skips_it() -> None:
    stream = arm()
    lost = stream[0].points.copy()
    lost[1] = np.nan
    tr, scene = tracker()
    caught = feed(tr, [HumanFrame(0.0, lost), stream[1]])
    assert [w.category for w in caught] == [InvalidPointWarning]
    assert tr.skipped == 1 and tr.accepted == 1 and len(scene) == 3
    np.testing.assert_array_equal(tr.velocities, 0.0)


def test_cloud_lost_points_held_or_dropped() -> None:
    stream = arm(kind="cloud", n_cloud=12)
    tr, scene = tracker("cloud")
    first = stream[0].points.copy()
    first[[0, 5]] = np.nan
    caught = feed(tr, [HumanFrame(0.0, first, "cloud")])
    assert caught and caught[0].category is InvalidPointWarning and "dropped" in str(caught[0].message)
    assert scene["human"].points.shape == (10, 3)
    feed(tr, stream[1:3])
    later = stream[3].points.copy()
    later[4] = np.inf
    caught = feed(tr, [HumanFrame(stream[3].t, later, "cloud")])
    assert "held" in str(caught[0].message)
    np.testing.assert_array_equal(scene["human"].point_velocities[4], 0.0)


@pytest.mark.parametrize("stamp", ["duplicate", "backwards", "nan", "inf"])
def test_bad_stamps_skip_the_frame(stamp: str) -> None:
    stream = arm()
    tr, scene = tracker()
    feed(tr, stream[:6])
    before = [o.position.copy() for o in scene]
    t = {"duplicate": stream[5].t, "backwards": stream[2].t, "nan": np.nan, "inf": np.inf}[stamp]
    caught = feed(tr, [HumanFrame(t, stream[9].points)])
    assert [w.category for w in caught] == [StampOrderWarning]
    assert tr.skipped == 1 and tr.last_time == stream[5].t
    for obstacle, position in zip(scene, before, strict=True):
        np.testing.assert_array_equal(obstacle.position, position)
    feed(tr, stream[6:8])
    fd = (to_base(stream[7].points) - to_base(stream[6].points)) / (stream[7].t - stream[6].t)
    np.testing.assert_allclose(tr.velocities, fd, atol=1e-9)


def test_frames_without_valid_points_or_joints_are_skipped() -> None:
    stream = arm()
    tr, _ = tracker()
    caught = feed(tr, [stream[0], HumanFrame(stream[1].t, np.full((4, 3), np.nan)),
                       HumanFrame(stream[2].t, stream[2].points[:2])])
    assert [w.category for w in caught] == [InvalidPointWarning, InvalidPointWarning]
    assert tr.accepted == 1 and tr.skipped == 2
    with pytest.raises(InvalidInputError, match="mode='cloud'"):
        tr.update(HumanFrame(1.0, stream[3].points, "cloud"))


def test_corrupted_stream_never_gives_nan_in_the_controller() -> None:
    """Random drops, lost points, shuffled and repeated stamps: the state and the solver stay finite."""
    rng = np.random.default_rng(7)
    frames = list(arm(noise=0.003, duration=1.2))
    corrupted = []
    for frame in frames:
        r = rng.uniform()
        if r < 0.15:
            continue  # dropped
        points = frame.points.copy()
        if r < 0.35:
            points[rng.integers(0, 4)] = np.nan
        t = frame.t if r < 0.8 else frame.t - rng.uniform(0.0, 0.2)
        corrupted.append(HumanFrame(t, points))
    robot = tq.load_robot("lwr")
    tr, scene = tracker()
    player = tr.follow(corrupted, clock=scene)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        player.advance_to(0.0)
        state = tq.State(robot, robot.q_home, scene)
        q = robot.q_home.copy()
        avoid = tq.AvoidanceTask(d_m=0.2, d_i=0.4)
        for k in range(300):
            scene.set_time(k * 0.004)
            player(k * 0.004, 0.004)
            state.update(q)
            assert_finite(tr)
            sol = tq.solve(state, [tq.PositionTask("ee"), avoid], method="ap")
            assert np.all(np.isfinite(sol.qdot))
            q = robot.integrate(q, sol.qdot, 0.004)
    assert caught and all(issubclass(w.category, HumanStreamWarning) for w in caught)
    assert {w.category for w in caught} >= {StampOrderWarning, InvalidPointWarning}


def test_player_feeds_frames_when_time_reaches_their_stamps() -> None:
    stream = arm()
    tr, _ = tracker()
    player = tr.follow(stream)
    assert player.advance_to(0.05) == 2 and tr.last_time == pytest.approx(1 / 30)
    assert player.advance_to(0.05) == 0
    player(0.5, 0.002)
    assert tr.last_time == pytest.approx(15 / 30)


def test_tracker_validates_its_configuration() -> None:
    with pytest.raises(InvalidInputError, match="capsules"):
        HumanTracker(CAMERA, Scene(), mode="mesh")
    with pytest.raises(InvalidInputError, match="skeleton_edges"):
        HumanTracker(CAMERA, Scene(), skeleton_edges=[(1, 1)])
    with pytest.raises(InvalidInputError, match="proper rotation"):
        HumanTracker(np.diag([1.0, 1.0, -1.0, 1.0]), Scene())
    tr, _ = tracker()
    assert tr.distance_to([0.0, 0.0, 0.0]) == np.inf


def test_distance_to_the_human() -> None:
    tr, _ = tracker()
    frame = HumanFrame(0.0, camera_view([[0, 0, 0], [0.3, 0, 0], [0.6, 0, 0], [0.7, 0, 0]]))
    tr.update(frame)
    assert tr.distance_to([0.3, 0.5, 0.0]) == pytest.approx(0.5 - 0.06)
    assert tr.distance_to([1.0, 0.0, 0.0]) == pytest.approx(0.3 - 0.06)


def camera_view(base_points) -> np.ndarray:
    return (np.asarray(base_points, float) - CAMERA.translation) @ CAMERA.rotation


# -- synthetic arm ---------------------------------------------------------------------------------------
def test_synthetic_arm_is_a_rigid_arm_on_its_path() -> None:
    stream = arm()
    assert len(stream) == 31 and stream.period == pytest.approx(1 / 30)
    for frame in stream:
        joints = to_base(frame.points)
        np.testing.assert_allclose(joints[0], SHOULDER, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(np.diff(joints, axis=0), axis=1), [0.30, 0.27, 0.08], atol=1e-9)
    np.testing.assert_allclose(to_base(stream[0].points)[2], KEYFRAMES[0][1], atol=1e-12)
    np.testing.assert_allclose(to_base(stream[-1].points)[2], KEYFRAMES[1][1], atol=1e-12)
    speeds = np.linalg.norm(np.diff([to_base(f.points)[2] for f in stream], axis=0), axis=1) * 30
    assert speeds[0] < 0.01 and speeds.max() > 0.5 and speeds[-1] < 0.05, "minimum-jerk reach, at rest at the ends"


def test_synthetic_noise_and_cloud() -> None:
    clean, noisy = arm(), arm(noise=0.005, seed=3)
    diff = np.concatenate([a.points - b.points for a, b in zip(clean, noisy, strict=True)])
    assert np.std(diff) == pytest.approx(0.005, rel=0.25)
    cloud = arm(kind="cloud", n_cloud=40)
    assert all(f.kind == "cloud" and f.points.shape == (40, 3) for f in cloud)
    # every cloud point lies on the skin, 4 cm from its bone (closer to another bone only inside a bend)
    joints = to_base(clean[10].points)
    pts = to_base(cloud[10].points)
    dist = np.array([_segment_distance(pts, joints[i], joints[i + 1]) for i in range(3)])
    assert np.all(np.min(np.abs(dist - 0.04), axis=0) < 1e-9)
    assert np.all(dist.min(axis=0) <= 0.04 + 1e-9)


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    s = np.clip((p - a) @ (b - a) / np.dot(b - a, b - a), 0.0, 1.0)
    return np.linalg.norm(a + s[:, None] * (b - a) - p, axis=1)


def test_look_at_points_the_optical_axis_at_the_target() -> None:
    T = look_at([2.0, 0.0, 1.0], [0.0, 0.0, 1.0])
    np.testing.assert_allclose(T.rotation[:, 2], [-1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(T.rotation[:, 1], [0.0, 0.0, -1.0], atol=1e-12)  # image y down
    assert isinstance(T, pin.SE3) and np.linalg.det(T.rotation) == pytest.approx(1.0)
