"""Trapezoidal profile, straight line, Cartesian path and circle: exact values and derivatives by finite differences."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from taskqp.exceptions import InvalidInputError, ShapeError, TaskqpError
from taskqp.trajectories.line import CartesianPath, CircleTrajectory, LineTrajectory, TrapezoidalProfile

H = 1e-6  # s, finite-difference step


def fd(f, t, h=H):
    return (np.asarray(f(t + h)) - np.asarray(f(t - h))) / (2 * h)


# --------------------------------------------------------------------------- trapezoidal profile
def test_paper_defaults():
    p = TrapezoidalProfile(1.0)
    assert (p.v_max, p.a_max) == (0.4, 4.0)


def test_trapezoid_reaches_v_max_and_respects_a_max():
    p = TrapezoidalProfile(1.0, v_max=0.4, a_max=4.0)
    t = np.linspace(-0.5, p.duration + 0.5, 20001)
    sd = p.sdot(t)
    assert not p.triangular
    assert sd.max() == pytest.approx(0.4)
    assert np.all(sd >= 0) and np.all(sd <= 0.4 + 1e-12)
    accel = np.diff(sd) / np.diff(t)
    assert np.abs(accel).max() <= 4.0 + 1e-6
    assert np.abs(p.sddot(t)).max() == 4.0


def test_duration_formula_and_exact_distance():
    D, v, a = 1.3, 0.4, 4.0
    p = TrapezoidalProfile(D, v, a)
    assert p.duration == pytest.approx(D / v + v / a)
    assert p.s(p.duration) == pytest.approx(D, abs=1e-15)
    assert p.s(p.duration + 10.0) == D
    assert p.s(-1.0) == 0.0
    assert p.sdot(-1.0) == 0.0 and p.sdot(p.duration + 1.0) == 0.0
    # the integral of the speed is the distance
    t = np.linspace(0.0, p.duration, 200001)
    sd = p.sdot(t)
    assert float(np.sum((sd[1:] + sd[:-1]) / 2 * np.diff(t))) == pytest.approx(D, rel=1e-8)


def test_triangle_when_too_short():
    D, v, a = 0.02, 0.4, 4.0  # v²/a = 0.04 m > D
    p = TrapezoidalProfile(D, v, a)
    assert p.triangular
    assert p.t_cruise == 0.0
    assert p.duration == pytest.approx(2 * math.sqrt(D / a))
    assert p.v_peak == pytest.approx(math.sqrt(D * a)) and p.v_peak < v
    assert float(p.sdot(p.duration / 2)) == pytest.approx(p.v_peak)
    assert p.s(p.duration) == pytest.approx(D)


def test_boundary_between_triangle_and_trapezoid():
    p = TrapezoidalProfile(0.04, 0.4, 4.0)  # exactly v²/a: reaches v_max for an instant
    assert not p.triangular and p.t_cruise == pytest.approx(0.0, abs=1e-15)
    assert p.duration == pytest.approx(0.2)


def test_zero_distance():
    p = TrapezoidalProfile(0.0)
    assert p.duration == 0.0
    assert p.s(0.3) == 0.0 and p.sdot(0.3) == 0.0


def test_vectorised_and_scalar():
    p = TrapezoidalProfile(1.0)
    t = np.linspace(0.0, p.duration, 7)
    s = p.s(t)
    assert isinstance(s, np.ndarray) and s.shape == (7,)
    assert isinstance(p.s(0.5), float)
    assert np.allclose(s, [p.s(x) for x in t])
    assert np.all(np.diff(s) >= 0)


@settings(max_examples=60, deadline=None)
@given(D=st.floats(1e-4, 5.0), v=st.floats(0.05, 2.0), a=st.floats(0.5, 20.0), frac=st.floats(0.01, 0.99))
def test_profile_speed_is_derivative(D, v, a, frac):
    p = TrapezoidalProfile(D, v, a)
    t = frac * p.duration
    h = 1e-7 * p.duration
    assert float(p.sdot(t)) == pytest.approx(float(fd(p.s, t, h)), abs=1e-6 * max(1.0, p.v_peak))
    assert p.s(p.duration) == pytest.approx(D, rel=1e-12)
    assert p.v_peak <= v * (1 + 1e-12)


@pytest.mark.parametrize("kwargs", [{"v_max": 0.0}, {"v_max": -1.0}, {"a_max": 0.0}, {"a_max": float("nan")},
                                    {"distance": -0.1}, {"v_max": "fast"}])
def test_profile_bad_input(kwargs):
    args = {"distance": 1.0, **kwargs}
    with pytest.raises(InvalidInputError):
        TrapezoidalProfile(**args)


# --------------------------------------------------------------------------- line
P1 = np.array([0.8, -0.4, 0.0])
P2 = np.array([0.8, 0.6, 0.0])


def test_line_endpoints_and_hold():
    line = LineTrajectory(P1, P2, t0=0.5)
    assert np.allclose(line.goal, P2) and np.allclose(line.start, P1)
    assert line.duration == pytest.approx(1.0 / 0.4 + 0.4 / 4.0)
    assert line.t_end == pytest.approx(0.5 + line.duration)
    for t in (-1.0, 0.0, 0.5):
        p, v = line.sample(t)
        assert p.shape == (3,) and v.shape == (3,)
        assert np.allclose(p, P1) and np.allclose(v, 0.0)
    for t in (line.t_end, line.t_end + 3.0):
        p, v = line.sample(t)
        assert np.allclose(p, P2, atol=1e-15) and np.allclose(v, 0.0)


def test_line_velocity_is_derivative_and_along_the_line():
    line = LineTrajectory(P1, P2, v_max=0.4, a_max=4.0, t0=0.2)
    u = (P2 - P1) / np.linalg.norm(P2 - P1)
    for t in np.linspace(0.0, line.t_end + 0.2, 37):
        p, v = line.sample(t)
        assert np.allclose(v, fd(lambda x: line.sample(x)[0], t), atol=1e-6)
        assert np.linalg.norm(np.cross(p - P1, u)) < 1e-12
        assert np.linalg.norm(v) <= 0.4 + 1e-12
    speeds = np.linalg.norm(line.sample(np.linspace(0.0, line.t_end, 1001))[1], axis=1)
    assert speeds.max() == pytest.approx(0.4)


def test_line_vectorised():
    line = LineTrajectory(P1, P2)
    t = np.linspace(0.0, line.duration, 11)
    pos, vel = line.sample(t)
    assert pos.shape == (11, 3) and vel.shape == (11, 3)
    for k, tk in enumerate(t):
        p, v = line.sample(tk)
        assert np.allclose(pos[k], p) and np.allclose(vel[k], v)


def test_zero_length_line():
    line = LineTrajectory(P1, P1.copy())
    assert line.duration == 0.0
    p, v = line.sample(0.3)
    assert np.allclose(p, P1) and np.allclose(v, 0.0)


def test_line_sample_pose():
    line = LineTrajectory(P1, P2)
    pose, vel = line.sample_pose(0.5)
    assert isinstance(pose, pin.SE3) and vel.shape == (6,)
    assert np.allclose(pose.rotation, np.eye(3)) and np.allclose(vel[3:], 0.0)
    assert np.allclose(pose.translation, line.sample(0.5)[0])


@pytest.mark.parametrize("args,kwargs,exc", [
    ((P1, [0.0, 1.0]), {}, ShapeError),
    ((P1, [0.0, np.nan, 1.0]), {}, InvalidInputError),
    ((P1, P2), {"v_max": 0.0}, InvalidInputError),
    ((P1, P2), {"a_max": -4.0}, InvalidInputError),
    ((P1, P2), {"t0": [0.0, 1.0]}, ShapeError),
])
def test_line_bad_input(args, kwargs, exc):
    with pytest.raises(exc):
        LineTrajectory(*args, **kwargs)


def test_line_bad_time():
    line = LineTrajectory(P1, P2)
    with pytest.raises(TaskqpError):
        line.sample(np.nan)
    with pytest.raises(ShapeError):
        line.sample(np.zeros((2, 2)))


# --------------------------------------------------------------------------- Cartesian path
def _random_path(rest_at_ends=True, seed=3):
    rng = np.random.default_rng(seed)
    times = np.array([0.0, 0.7, 1.5, 2.0, 3.2])
    positions = rng.normal(scale=0.3, size=(5, 3))
    rotations = [pin.exp3(rng.normal(scale=1.2, size=3)) for _ in range(5)]
    return CartesianPath(times, positions, rotations, rest_at_ends=rest_at_ends), times, positions, rotations


@pytest.mark.parametrize("rest", [True, False])
def test_path_passes_through_key_poses(rest):
    path, times, positions, rotations = _random_path(rest)
    assert path.duration == pytest.approx(3.2)
    for t, p, R in zip(times, positions, rotations, strict=True):
        pose, _ = path.sample(t)
        assert np.allclose(pose.translation, p, atol=1e-12)
        assert np.allclose(pose.rotation, R, atol=1e-12)


@pytest.mark.parametrize("rest", [True, False])
def test_path_velocity_is_derivative(rest):
    path, times, _, _ = _random_path(rest)
    ts = np.concatenate([np.linspace(0.01, 3.19, 41), times[1:-1] + 1e-3, times[1:-1] - 1e-3])
    for t in ts:
        _, vel = path.sample(t)
        plus, _ = path.sample(t + H)
        minus, _ = path.sample(t - H)
        v_fd = (plus.translation - minus.translation) / (2 * H)
        w_fd = pin.log3(plus.rotation @ minus.rotation.T) / (2 * H)
        assert np.allclose(vel[:3], v_fd, atol=1e-6), t
        assert np.allclose(vel[3:], w_fd, atol=1e-6), t


def test_path_is_c1_at_key_times():
    path, times, _, _ = _random_path()
    for t in times[1:-1]:
        before = path.sample(t - 1e-9)[1]
        after = path.sample(t + 1e-9)[1]
        assert np.allclose(before, after, atol=1e-6)


def test_path_rest_at_ends_and_hold():
    path, times, positions, rotations = _random_path(rest_at_ends=True)
    for t in (times[0], times[-1], -1.0, 10.0):
        _, vel = path.sample(t)
        assert np.allclose(vel, 0.0, atol=1e-12)
    pose, _ = path.sample(10.0)
    assert np.allclose(pose.translation, positions[-1]) and np.allclose(pose.rotation, rotations[-1])


def test_two_key_poses_is_slerp_with_smooth_timing():
    R0, R1 = np.eye(3), pin.exp3(np.array([0.0, 0.0, 1.2]))
    path = CartesianPath([0.0, 2.0], [[0, 0, 0], [1, 0, 0]], [R0, R1])
    pose, vel = path.sample(1.0)
    assert np.allclose(pose.translation, [0.5, 0, 0])
    assert np.allclose(pose.rotation, pin.exp3(np.array([0.0, 0.0, 0.6])))
    assert np.allclose(vel[3:5], 0.0)  # rotation about z only


def test_path_without_rotations_and_from_poses():
    path = CartesianPath([0.0, 1.0, 2.0], [[0, 0, 0], [1, 0, 0], [1, 1, 0]])
    pose, vel = path.sample(0.5)
    assert np.allclose(pose.rotation, np.eye(3)) and np.allclose(vel[3:], 0.0)
    poses = [pin.SE3(pin.exp3(np.array([0.1 * k, 0, 0])), np.array([k, 0.0, 0.0])) for k in range(3)]
    path2 = CartesianPath.from_poses([0.0, 1.0, 2.0], poses)
    assert np.allclose(path2.sample(1.0)[0].rotation, poses[1].rotation)


def test_sample_position_vectorised():
    path, _, _, _ = _random_path()
    t = np.linspace(-0.5, 3.5, 9)
    pos, vel = path.sample_position(t)
    assert pos.shape == (9, 3)
    for k, tk in enumerate(t):
        pose, v = path.sample(tk)
        assert np.allclose(pos[k], pose.translation) and np.allclose(vel[k], v[:3])


@pytest.mark.parametrize("times,positions,rotations,exc", [
    ([0.0, 1.0, 1.0], np.zeros((3, 3)), None, InvalidInputError),          # not strictly increasing
    ([0.0, 2.0, 1.0], np.zeros((3, 3)), None, InvalidInputError),
    ([0.0], np.zeros((1, 3)), None, InvalidInputError),                     # one key
    ([0.0, 1.0], np.zeros((3, 3)), None, ShapeError),                       # positions rows
    ([0.0, 1.0], np.zeros((2, 2)), None, ShapeError),                       # positions cols
    ([0.0, 1.0], np.zeros((2, 3)), [np.eye(3)], ShapeError),                # rotations count
    ([0.0, 1.0], np.zeros((2, 3)), [np.eye(3), 2 * np.eye(3)], InvalidInputError),   # not a rotation
    ([0.0, 1.0], np.zeros((2, 3)), [np.eye(3), -np.eye(3)], InvalidInputError),      # det -1
    ([0.0, np.inf], np.zeros((2, 3)), None, InvalidInputError),
])
def test_path_bad_input(times, positions, rotations, exc):
    with pytest.raises(exc):
        CartesianPath(times, positions, rotations)


def test_from_poses_rejects_non_se3():
    with pytest.raises(InvalidInputError):
        CartesianPath.from_poses([0.0, 1.0], [np.eye(4), np.eye(4)])


# --------------------------------------------------------------------------- circle
def test_circle_geometry_and_derivative():
    c = CircleTrajectory([0.5, 0.0, 0.4], 0.1, normal=[0, 0, 2.0], period=2.0)
    assert c.duration == 2.0
    p0, v0 = c.sample(0.0)
    assert np.allclose(p0, [0.6, 0.0, 0.4])                  # starts on +x
    assert np.allclose(v0, [0.0, 0.1 * np.pi, 0.0])          # counter-clockwise about +z
    t = np.linspace(0.0, 4.0, 33)
    pos, vel = c.sample(t)
    assert np.allclose(np.linalg.norm(vel, axis=1), 0.1 * np.pi)
    assert np.allclose(np.linalg.norm(pos - c.center, axis=1), 0.1)
    assert np.allclose((pos - c.center) @ c.normal, 0.0)
    assert np.allclose(pos[0], pos[8 * 2])                   # periodic
    for tk in t:
        assert np.allclose(c.sample(tk)[1], fd(lambda x: c.sample(x)[0], tk), atol=1e-7)


def test_circle_any_normal():
    c = CircleTrajectory([0, 0, 0], 0.2, normal=[1.0, 0.0, 0.0], period=1.0, phase=0.3)
    pos, _ = c.sample(np.linspace(0, 1, 9))
    assert np.allclose(pos[:, 0], 0.0)
    pose, vel = c.sample_pose(0.25)
    assert vel.shape == (6,) and np.allclose(pose.translation, c.sample(0.25)[0])


@pytest.mark.parametrize("kwargs", [{"radius": 0.0}, {"period": -1.0}, {"normal": [0, 0, 0]},
                                    {"center": [0, 0]}, {"phase": np.nan}])
def test_circle_bad_input(kwargs):
    args = {"center": [0, 0, 0], "radius": 0.1, "normal": [0, 0, 1], "period": 1.0, **kwargs}
    with pytest.raises(TaskqpError):
        CircleTrajectory(**args)
