"""DMP (44)-(48) and its obstacle coupling term (49)-(54), corrected as in docs/equations.md."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from taskqp.exceptions import InvalidInputError, ShapeError, TaskqpError
from taskqp.trajectories.dmp import DMP, DMPRollout, NotFittedError, ObstacleCoupling

P0 = np.array([0.4, -0.25, 0.5])
P1 = np.array([0.4, 0.25, 0.5])


def minjerk(p0, p1, T=1.0, n=201, bow=0.0, t=None):
    """Minimum-jerk reach p0 -> p1 in T s, optionally bowed in z by ``bow`` m (a curved 3-D demo)."""
    t = np.linspace(0.0, T, n) if t is None else np.asarray(t, float)
    s = t / T
    m = 10 * s**3 - 15 * s**4 + 6 * s**5
    y = p0 + np.outer(m, np.asarray(p1) - np.asarray(p0))
    y[:, 2] += bow * np.sin(np.pi * m)
    y[:, 0] += 0.5 * bow * np.sin(2 * np.pi * m)
    return t, y


class Ball:
    """Duck-typed obstacle: a sphere with a position (m), radius (m) and optional velocity (m/s)."""

    def __init__(self, position, radius=0.0, velocity=None):
        self.position = np.asarray(position, float)
        self.radius = radius
        if velocity is not None:
            self.velocity = np.asarray(velocity, float)


def resample(roll: DMPRollout, t: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(t, roll.t, roll.y[:, j]) for j in range(roll.y.shape[1])], axis=1)


@pytest.fixture(scope="module")
def curved():
    t, y = minjerk(P0, P1, bow=0.06)
    return t, y, DMP(n_basis=30).fit(t, y)


@pytest.fixture(scope="module")
def straight():
    t, y = minjerk(P0, P1)
    return t, y, DMP(n_basis=30).fit(t, y)


# ------------------------------------------------------------------------------------------------------------
# learning and reproduction (44)-(48)
# ------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("method", ["lstsq", "lwr"])
def test_reproduces_demonstration(curved, method):
    t, y, _ = curved
    dmp = DMP(n_basis=30).fit(t, y, method=method)
    roll = dmp.rollout(dt=0.002)
    extent = float(np.max(np.ptp(y, axis=0)))
    rms = math.sqrt(np.mean(np.sum((resample(roll, t) - y) ** 2, axis=1)))
    assert rms <= 0.01 * extent
    assert roll.t[-1] == pytest.approx(1.2 * dmp.tau)
    if method == "lstsq":
        assert np.linalg.norm(roll.y[-1] - y[-1]) <= 1e-3


def test_rollout_fields_and_defaults(curved):
    _, y, dmp = curved
    assert dmp.beta_z == dmp.alpha_z / 4 and dmp.alpha_x == pytest.approx(4.6) and dmp.dofs == 3
    roll = dmp.rollout(dt=0.01)
    n = roll.t.shape[0]
    assert roll.y.shape == roll.yd.shape == roll.ydd.shape == roll.coupling.shape == (n, 3)
    assert roll.x.shape == (n,) and roll.x[0] == 1.0 and roll.x[-1] == pytest.approx(math.exp(-4.6 * 1.2))
    np.testing.assert_allclose(roll.y[0], y[0])
    assert not np.any(roll.coupling)
    # velocity is the derivative of position, acceleration the derivative of velocity (semi-implicit Euler)
    np.testing.assert_allclose(np.diff(roll.y, axis=0) / 0.01, roll.yd[1:], atol=1e-12)
    np.testing.assert_allclose(np.diff(roll.yd, axis=0) / 0.01, roll.ydd[:-1], atol=1e-9)


def test_non_uniform_time_stamps_and_one_dof():
    rng = np.random.default_rng(3)
    t = np.sort(np.concatenate([[0.0, 1.3], rng.uniform(0.0, 1.3, 300)]))
    _, y = minjerk(P0, P1, T=1.3, bow=0.05, t=t)
    dmp = DMP().fit(t + 5.0, y)            # time need not start at 0
    assert dmp.tau == pytest.approx(1.3)
    roll = dmp.rollout()
    rms = math.sqrt(np.mean(np.sum((resample(roll, t) - y) ** 2, axis=1)))
    assert rms <= 0.01 * 0.5
    one = DMP().fit(t, y[:, 1])            # a 1-D demonstration: one DOF
    r1 = one.rollout()
    assert one.dofs == 1 and r1.y.shape[1] == 1
    np.testing.assert_allclose(r1.y[:, 0], roll.y[:, 1], atol=2e-3)
    y1, yd1, ydd1 = one.step(0.002)
    assert y1.shape == yd1.shape == ydd1.shape == (1,)


def test_new_goal_moves_end_point(curved):
    _, _, dmp = curved
    goal = P1 + np.array([0.1, -0.05, 0.08])
    roll = dmp.rollout(goal=goal)
    assert np.linalg.norm(roll.y[-1] - goal) <= 1e-3
    start = P0 + np.array([0.0, 0.05, -0.05])
    roll2 = dmp.rollout(start=start, goal=goal)
    np.testing.assert_allclose(roll2.y[0], start)
    assert np.linalg.norm(roll2.y[-1] - goal) <= 1e-3


def test_goal_scaling_stretches_the_shape(curved):
    t, y, _ = curved
    dmp = DMP(goal_scaling=True).fit(t, y)
    # same goal: identical to the paper's (46)
    np.testing.assert_allclose(dmp.rollout().y, DMP().fit(t, y).rollout().y, atol=1e-12)
    # doubled start-goal vector along the demonstrated displacement (y): that DOF's shape doubles,
    # the flat DOFs (x, z: zero net displacement) keep their shape
    goal = P0 + 2.0 * (P1 - P0)
    roll = dmp.rollout(goal=goal)
    expected = y.copy()
    expected[:, 1] = P0[1] + 2.0 * (y[:, 1] - P0[1])
    got = resample(roll, t)
    assert np.max(np.abs(got - expected)) <= 0.01 * 1.0
    assert np.linalg.norm(roll.y[-1] - goal) <= 2e-3


def test_tau_scales_the_motion_in_time(curved):
    _, _, dmp = curved
    roll = dmp.rollout(dt=0.002)
    slow = dmp.rollout(dt=0.002, tau=2.0 * dmp.tau, duration=2.0 * roll.t[-1])
    # with the same dt: equal within the integration error
    np.testing.assert_allclose(slow.y[::2], roll.y, atol=1e-3)
    np.testing.assert_allclose(2.0 * slow.yd[::2], roll.yd, atol=1e-2)
    # with dt scaled as tau, the phase-space discretisation is identical
    slow2 = dmp.rollout(dt=0.004, tau=2.0 * dmp.tau, duration=2.0 * roll.t[-1])
    np.testing.assert_allclose(slow2.y, roll.y, atol=1e-12)
    np.testing.assert_allclose(2.0 * slow2.yd, roll.yd, atol=1e-12)
    np.testing.assert_allclose(slow2.t, 2.0 * roll.t, atol=1e-12)


# ------------------------------------------------------------------------------------------------------------
# online stepping
# ------------------------------------------------------------------------------------------------------------
def test_online_stepping_equals_rollout(curved):
    _, _, dmp = curved
    goal = P1 + np.array([0.0, 0.05, 0.05])
    roll = dmp.rollout(dt=0.002, goal=goal)
    state = dmp.reset(goal=goal)
    assert state.t == 0.0 and state.x == 1.0
    ys, yds, ydds = [], [], []
    for _ in range(roll.t.shape[0] - 1):
        y, yd, ydd = dmp.step(0.002)
        ys.append(y)
        yds.append(yd)
        ydds.append(ydd)
    np.testing.assert_allclose(np.array(ys), roll.y[1:], atol=1e-14)
    np.testing.assert_allclose(np.array(yds), roll.yd[1:], atol=1e-14)
    np.testing.assert_allclose(np.array(ydds), roll.ydd[:-1], atol=1e-12)
    assert dmp.state.t == pytest.approx(roll.t[-1])


def test_online_stepping_with_obstacles_equals_rollout(straight):
    _, _, dmp = straight
    obstacles = [Ball([0.4, 0.0, 0.5], 0.08)]
    roll = dmp.rollout(dt=0.002, obstacles=obstacles)
    dmp.reset()
    out = np.array([dmp.step(0.002, obstacles=obstacles)[0] for _ in range(roll.t.shape[0] - 1)])
    np.testing.assert_allclose(out, roll.y[1:], atol=1e-14)


def test_returns_to_learned_motion_after_a_push(curved):
    _, _, dmp = curved
    roll = dmp.rollout(dt=0.002)
    dmp.reset()
    k_push = 150                                          # t = 0.3 s
    for _ in range(k_push):
        dmp.step(0.002)
    dmp.push([0.03, -0.02, 0.04])                         # m
    err = [np.linalg.norm(dmp.y - roll.y[k_push])]
    for k in range(k_push + 1, roll.t.shape[0]):
        y, _, _ = dmp.step(0.002)
        err.append(np.linalg.norm(y - roll.y[k]))
    err = np.array(err)
    assert err[0] == pytest.approx(math.sqrt(0.03**2 + 0.02**2 + 0.04**2))
    assert err[250] < 1e-3                                # 0.5 s after the push
    assert err[-1] < 1e-4
    # setting y directly works the same way
    dmp.reset()
    dmp.y = P0 + 0.05
    for _ in range(roll.t.shape[0] - 1):
        y, _, _ = dmp.step(0.002)
    assert np.linalg.norm(y - roll.y[-1]) < 1e-4


def test_phase_stopping_slows_the_phase(curved):
    t, y, _ = curved
    dmp = DMP(phase_stop=1000.0).fit(t, y)
    dmp.reset()
    for _ in range(100):
        dmp.step(0.002, actual=P0 - 0.05)                # the robot lags 8.7 cm behind
    free = math.exp(-dmp.alpha_x * 0.2 / dmp.tau)
    assert dmp.state.x > free + 0.05
    dmp.reset()
    for _ in range(100):
        dmp.step(0.002, actual=dmp.y)                     # no tracking error: plain (48)
    assert dmp.state.x == pytest.approx(free)


def test_external_coupling_is_added_to_zdot(curved):
    _, _, dmp = curved
    dmp.reset()
    _, _, a0 = dmp.step(0.002)
    dmp.reset()
    _, _, a1 = dmp.step(0.002, external=[1.0, 0.0, 0.0])
    np.testing.assert_allclose(a1 - a0, np.array([1.0, 0.0, 0.0]) / dmp.tau**2)


# ------------------------------------------------------------------------------------------------------------
# coupling term (49)-(53)
# ------------------------------------------------------------------------------------------------------------
vec = st.lists(st.floats(-1.0, 1.0, allow_nan=False), min_size=3, max_size=3).map(np.array)


def _skew_rotation(axis, angle):
    a = axis / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


@settings(max_examples=300, deadline=None)
@given(y=vec, v=vec, o=vec)
@example(y=np.array([1.0, 0.21875, 0.0]), v=np.array([1.0, 1.0, 0.21875]), o=np.array([0.0, 1.0, 1.0]))  # phi = pi/2
@example(y=np.array([0.0, 0.4, 0.0]), v=np.array([0.4, 0.4, 0.0]), o=np.array([0.4, 0.0, 0.0]))
def test_coupling_orthogonal_and_in_plane(y, v, o):
    c = ObstacleCoupling(d=5.0, fade=0.0)                 # sig ~ 1 everywhere; the bare (49), no fade
    u = o - y
    if np.linalg.norm(u) < 1e-3 or np.linalg.norm(v) < 1e-3:
        return
    ct = c.term(y, v, o)
    assert np.all(np.isfinite(ct))
    n = np.cross(u, v)
    cos_phi = u @ v / (np.linalg.norm(u) * np.linalg.norm(v))
    if abs(cos_phi) < 1e-9:  # phi = pi/2, where the bare switch jumps: rounding decides the side
        return
    if cos_phi <= 0:
        assert not np.any(ct)                             # moving away: off (default switch)
        return
    scale = np.linalg.norm(ct) + 1e-300
    assert abs(ct @ u) / (scale * np.linalg.norm(u)) < 1e-9       # orthogonal to o - y
    if np.linalg.norm(n) > 1e-6 * np.linalg.norm(u) * np.linalg.norm(v):
        assert abs(ct @ n) / (scale * np.linalg.norm(n)) < 1e-9   # in the plane of o - y and ydot
        v_perp = v - (v @ u) / (u @ u) * u
        assert ct @ v_perp > 0                                    # to the side the motion leans: away
        # (52) with the corrected (53): R = rotation about unit((o - y) x ydot) by pi/2 - phi
        phi = math.acos(np.clip(cos_phi, -1, 1))
        R = _skew_rotation(n, math.pi / 2 - phi)
        mag = c.gamma * c.sig(np.linalg.norm(u)) * (math.pi - phi) * math.exp(-c.beta * phi)
        np.testing.assert_allclose(ct, mag * R @ v, atol=1e-9 * max(1.0, np.linalg.norm(mag * v)))


def test_rotation_sign_convention():
    """Only +(pi/2 - phi) about (o - y) x ydot makes R ydot orthogonal to o - y; the opposite sign does not."""
    u = np.array([1.0, 0.0, 0.0])
    v = np.array([math.cos(0.4), math.sin(0.4), 0.0])
    n = np.cross(u, v)
    plus = _skew_rotation(n, math.pi / 2 - 0.4) @ v
    minus = _skew_rotation(n, -(math.pi / 2 - 0.4)) @ v
    assert abs(plus @ u) < 1e-12 and plus[1] > 0
    assert abs(minus @ u) > 0.5
    ct = ObstacleCoupling().term(np.zeros(3), v, 0.1 * u)
    np.testing.assert_allclose(ct / np.linalg.norm(ct), plus, atol=1e-12)


def test_printed_axis_is_not_orthogonal():
    """Erratum (53): the printed axis (from y, not ydot, not unit) breaks the orthogonality of the text."""
    y, v, o = np.array([0.3, -0.2, 0.5]), np.array([0.1, 0.8, 0.05]), np.array([0.35, 0.0, 0.52])
    good = ObstacleCoupling().term(y, v, o)
    bad = ObstacleCoupling(printed_axis=True).term(y, v, o)
    u = (o - y) / np.linalg.norm(o - y)
    assert abs(good @ u) < 1e-9 * np.linalg.norm(good)
    assert abs(bad @ u) > 0.1 * np.linalg.norm(bad)


def test_coupling_switch_and_degenerate_cases():
    c = ObstacleCoupling()
    y, o = np.zeros(3), np.array([0.1, 0.0, 0.0])
    away = np.array([-1.0, 0.3, 0.0])
    assert not np.any(c.term(y, away, o))                           # moving away, switch on
    off = ObstacleCoupling(only_approaching=False)
    assert np.linalg.norm(off.term(y, away, o)) > 0                 # printed (49) for every angle
    assert not np.any(off.term(y, -o, o))                           # phi = pi: (pi - phi) = 0
    assert not np.any(c.term(y, np.zeros(3), o))                    # ydot = 0
    assert not np.any(c.term(o, [1.0, 0.0, 0.0], o))                # y = o
    for direction in (np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0]),
                      np.array([1.0, 2.0, 3.0]) / math.sqrt(14.0)):
        ct = c.term(y, 0.5 * direction, 0.1 * direction)            # obstacle exactly on the line
        assert np.all(np.isfinite(ct)) and np.linalg.norm(ct) > 0
        assert abs(ct @ direction) < 1e-12 * np.linalg.norm(ct)     # perpendicular, deterministic
        np.testing.assert_array_equal(ct, c.term(y, 0.5 * direction, 0.1 * direction))
        # maximal: (pi - 0) exp(0) gamma sig |v|
        assert np.linalg.norm(ct) == pytest.approx(c.gamma * c.sig(0.1) * math.pi * 0.5)
    # far away: the sigmoid switches it off, no overflow
    assert not np.any(c.term(y, [1.0, 0.0, 0.0], [1e6, 0.0, 0.0]))


def test_several_obstacles_are_summed_and_point_clouds():
    c = ObstacleCoupling()
    y, yd = np.array([0.4, -0.1, 0.5]), np.array([0.0, 0.8, 0.1])
    o1, o2 = np.array([0.42, 0.0, 0.5]), np.array([0.38, 0.02, 0.55])
    total = c(y, yd, [Ball(o1, 0.03), o2])
    np.testing.assert_allclose(total, c.term(y, yd, o1, 0.03) + c.term(y, yd, o2), atol=1e-12)
    assert np.linalg.norm(c.term(y, yd, o1, 0.03)) > 0 and np.linalg.norm(c.term(y, yd, o2)) > 0

    class Cloud:
        points = np.array([o1, o2, [0.5, 0.3, 0.4], [0.4, -0.1, 0.5]])   # the last one at y: ignored
        radius = 0.01

    expected = sum(c.term(y, yd, p, 0.01) for p in Cloud.points[:3])
    np.testing.assert_allclose(c(y, yd, [Cloud()]), expected, atol=1e-9)
    for flag in ("printed_axis", "only_approaching"):
        cf = ObstacleCoupling(**{flag: not getattr(c, flag)})
        np.testing.assert_allclose(cf(y, yd, [Cloud()]),
                                   sum(cf.term(y, yd, p, 0.01) for p in Cloud.points[:3]), atol=1e-9)


def test_relative_velocity_of_moving_obstacles():
    y, yd, o = np.zeros(3), np.array([0.0, 0.5, 0.0]), np.array([0.02, 0.1, 0.0])
    ball = Ball(o, 0.02, velocity=[0.0, -0.5, 0.0])
    plain = ObstacleCoupling()(y, yd, [ball])
    rel = ObstacleCoupling(relative_velocity=True)(y, yd, [ball])
    np.testing.assert_allclose(rel, 2.0 * plain, rtol=1e-12)        # same direction, twice the speed


# ------------------------------------------------------------------------------------------------------------
# avoidance in rollouts (54)
# ------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("radius", [0.05, 0.08, 0.1])
@pytest.mark.parametrize("offset", [(0.0, 0.0, 0.0), (0.0, 0.0, 0.02), (0.03, 0.0, 0.0), (0.0, 0.0, -0.04)])
@pytest.mark.parametrize("frac", [0.35, 0.5, 0.65])
def test_avoids_sphere_on_the_path(straight, radius, offset, frac):
    _, _, dmp = straight
    centre = P0 + frac * (P1 - P0) + np.asarray(offset)
    ref = dmp.rollout()
    assert np.min(np.linalg.norm(ref.y - centre, axis=1)) < radius     # the plain motion hits it
    roll = dmp.rollout(obstacles=[Ball(centre, radius)])
    dist = np.linalg.norm(roll.y - centre, axis=1)
    assert np.min(dist) > radius + 0.005                               # positive clearance (5 mm margin)
    assert np.linalg.norm(roll.y[-1] - P1) <= 1e-2                     # still reaches the goal
    dev = np.linalg.norm(roll.y - ref.y, axis=1)
    assert dev.max() > 0.03                                            # it did detour
    after = roll.t >= dmp.tau                                          # back on the learned motion
    assert dev[after].max() < 5e-3
    assert np.all(np.isfinite(roll.y)) and np.all(np.isfinite(roll.ydd))


def test_avoidance_with_taskqp_sphere(straight):
    scene = pytest.importorskip("taskqp.scene")
    if not hasattr(scene, "Sphere"):
        pytest.skip("taskqp.scene.Sphere not available")
    _, _, dmp = straight
    sphere = scene.Sphere(0.08, position=[0.4, 0.0, 0.5])
    roll = dmp.rollout(obstacles=[sphere])
    assert np.min(np.linalg.norm(roll.y - sphere.position, axis=1)) > 0.08
    assert np.linalg.norm(roll.y[-1] - P1) <= 1e-2
    np.testing.assert_allclose(dmp.rollout(obstacles=[Ball([0.4, 0.0, 0.5], 0.08)]).y, roll.y)


def test_two_spheres(straight):
    _, _, dmp = straight
    balls = [Ball([0.4, -0.08, 0.5], 0.05), Ball([0.4, 0.1, 0.52], 0.06)]
    roll = dmp.rollout(obstacles=balls)
    for b in balls:
        assert np.min(np.linalg.norm(roll.y - b.position, axis=1)) > b.radius
    assert np.linalg.norm(roll.y[-1] - P1) <= 1e-2
    # the applied term is the sum of the single-obstacle terms at every sample
    c = ObstacleCoupling()
    for k in range(0, roll.t.shape[0], 37):
        expected = sum(c.term(roll.y[k], dmp.tau * roll.yd[k], b.position, b.radius) for b in balls)
        np.testing.assert_allclose(roll.coupling[k], expected, atol=1e-9)


def test_avoiding_path_is_independent_of_tau(straight):
    _, _, dmp = straight
    ball = [Ball([0.4, 0.0, 0.5], 0.08)]
    a = dmp.rollout(dt=0.002, obstacles=ball)
    b = dmp.rollout(dt=0.004, tau=2.0 * dmp.tau, obstacles=ball)
    np.testing.assert_allclose(a.y, b.y, atol=1e-12)


def test_moving_obstacle(straight):
    _, _, dmp = straight
    # a ball crossing the path: the rollout moves it at its velocity, step reads its current position
    ball = Ball([0.4, 0.0, 0.35], 0.06, velocity=[0.0, 0.0, 0.25])
    roll = dmp.rollout(dt=0.002, obstacles=[ball])
    np.testing.assert_array_equal(ball.position, [0.4, 0.0, 0.35])   # not modified
    centres = ball.position + np.outer(roll.t, ball.velocity)
    assert np.min(np.linalg.norm(roll.y - centres, axis=1)) > 0.06
    assert np.linalg.norm(roll.y[-1] - P1) <= 1e-2
    dmp.reset()
    ys = []
    for k in range(roll.t.shape[0] - 1):
        ball.position = centres[k]
        ys.append(dmp.step(0.002, obstacles=[ball])[0])
    np.testing.assert_allclose(np.array(ys), roll.y[1:], atol=1e-12)


def test_custom_coupling_and_add_to_y(straight):
    t, y, _ = straight
    calls = []

    def push_up(yy, yd, obstacles, tau):
        calls.append(len(obstacles))
        return np.array([0.0, 0.0, 1.0])

    roll = DMP(coupling=push_up).fit(t, y).rollout(obstacles=[[0.4, 0.0, 0.5]])
    assert calls and all(n == 1 for n in calls) and roll.y[-1, 2] > P1[2]
    roll_y = DMP(coupling=ObstacleCoupling(gamma=1.0, add_to="y")).fit(t, y).rollout(
        obstacles=[Ball([0.4, 0.0, 0.5], 0.08)])
    assert np.all(np.isfinite(roll_y.y))


# ------------------------------------------------------------------------------------------------------------
# bad input
# ------------------------------------------------------------------------------------------------------------
def test_bad_inputs(straight):
    t, y, dmp = straight
    with pytest.raises(InvalidInputError):
        DMP().fit([0.0], [[0.0, 0.0, 0.0]])                          # fewer than two samples
    with pytest.raises(InvalidInputError):
        DMP().fit([0.0, 0.5, 0.5, 1.0], np.zeros((4, 3)))            # non-increasing time
    with pytest.raises(InvalidInputError):
        DMP().fit([0.0, 1.0, 0.5], np.zeros((3, 3)))
    y_nan = y.copy()
    y_nan[5, 1] = np.nan
    with pytest.raises(InvalidInputError):
        DMP().fit(t, y_nan)
    with pytest.raises(InvalidInputError):
        DMP().fit(np.where(np.arange(t.size) == 3, np.inf, t), y)
    with pytest.raises(ShapeError):
        DMP().fit(t[:-1], y)                                         # mismatched lengths
    with pytest.raises(ShapeError):
        DMP().fit(t, y[None])
    with pytest.raises(InvalidInputError):
        DMP().fit(t, y, method="gmr")
    with pytest.raises(NotFittedError):
        DMP().rollout()                                              # rollout before fit
    with pytest.raises(NotFittedError):
        DMP().reset()
    with pytest.raises(NotFittedError):
        DMP().step(0.002)
    for kwargs in ({"tau": 0.0}, {"tau": -1.0}, {"dt": 0.0}, {"dt": -0.01}, {"duration": 0.0},
                   {"tau": float("nan")}):
        with pytest.raises(InvalidInputError):
            dmp.rollout(**kwargs)
    with pytest.raises(InvalidInputError):
        dmp.step(0.0)
    with pytest.raises(ShapeError):
        dmp.rollout(goal=[0.1, 0.2])
    with pytest.raises(InvalidInputError):
        dmp.rollout(start=[0.1, np.nan, 0.2])
    with pytest.raises(ShapeError):
        dmp.push([0.1, 0.2])
    two = DMP().fit(t, y[:, :2])
    with pytest.raises(InvalidInputError, match="3-D"):
        two.rollout(obstacles=[Ball([0.4, 0.0], 0.05)])              # coupling on a non-3-D DMP
    with pytest.raises(InvalidInputError, match="3-D"):
        two.step(0.002, obstacles=[[0.4, 0.0, 0.5]])
    with pytest.raises(InvalidInputError):
        dmp.rollout(obstacles=[Ball([0.4, np.nan, 0.5], 0.05)])
    with pytest.raises(ShapeError):
        dmp.rollout(obstacles=[[0.4, 0.0]])
    for kwargs in ({"n_basis": 1}, {"n_basis": 2.5}, {"alpha_z": 0.0}, {"alpha_x": -1.0},
                   {"coupling": 3.0}, {"phase_stop": -1.0}):
        with pytest.raises(InvalidInputError):
            DMP(**kwargs)
    for kwargs in ({"eta": 0.0}, {"gamma": -1.0}, {"d": float("nan")}, {"add_to": "x"}):
        with pytest.raises(InvalidInputError):
            ObstacleCoupling(**kwargs)
    assert issubclass(NotFittedError, TaskqpError)


def test_two_sample_demonstration():
    dmp = DMP().fit([0.0, 1.0], [[0.0, 0.0, 0.0], [0.2, 0.1, 0.0]])
    roll = dmp.rollout(duration=3.0)
    assert np.linalg.norm(roll.y[-1] - [0.2, 0.1, 0.0]) < 1e-2


def test_coupling_fades_out_continuously_at_right_angles():
    """With only_approaching the term goes to 0 as phi -> pi/2 (no jump from ~3 % of its peak to 0)."""
    coupling = ObstacleCoupling(d=5.0)
    o = np.array([1.0, 0.0, 0.0])
    mags = []
    for phi in np.linspace(np.pi / 2 - 0.3, np.pi / 2 + 0.05, 200):
        v = np.array([np.cos(phi), np.sin(phi), 0.0])
        mags.append(np.linalg.norm(coupling.term(np.zeros(3), v, o)))
    mags = np.array(mags)
    assert np.max(np.abs(np.diff(mags))) < 0.05 * mags.max()
    assert mags[-1] == 0.0 and mags[0] > 0.0


def test_coupling_is_importable_from_its_own_module_and_the_package():
    import taskqp as tq
    from taskqp.trajectories import coupling

    assert tq.ObstacleCoupling is ObstacleCoupling is coupling.ObstacleCoupling


@pytest.mark.parametrize(("name", "value"), [("gamma", -1.0), ("beta", np.nan), ("eta", 0.0), ("d", -0.01),
                                             ("fade", np.inf), ("gamma", "strong"), ("add_to", "x")])
def test_coupling_parameter_writes_are_checked_like_the_constructor(name, value):
    c = ObstacleCoupling()
    before = getattr(c, name)
    with pytest.raises(InvalidInputError) as written:
        setattr(c, name, value)
    with pytest.raises(InvalidInputError) as built:
        ObstacleCoupling(**{name: value})
    assert str(written.value) == str(built.value)
    assert getattr(c, name) == before


@pytest.mark.parametrize(("name", "value"), [("gamma", 300.0), ("beta", 1.0), ("eta", 40.0), ("d", 0.1),
                                             ("fade", 0.4)])
def test_a_changed_coupling_parameter_gives_the_fresh_coupling_term(name, value):
    """Everything derived from a parameter (the fade's start angle) follows a write: the term equals that of
    a coupling built with the new value, for a point obstacle and for a point cloud."""
    changed = ObstacleCoupling()
    setattr(changed, name, value)
    fresh = ObstacleCoupling(**{name: value})
    y, v = np.zeros(3), np.array([1.0, 0.0, 0.0])
    angle = 1.45  # rad between o - y and v: inside the 0.4 rad fade, beyond the default 0.1 rad one
    o = 0.06 * np.array([math.cos(angle), math.sin(angle), 0.0])
    cloud = Ball(o)
    cloud.points = o + np.array([[0.0, 0.0, 0.0], [0.0, 0.01, 0.0]])
    for obstacles in ([Ball(o, 0.01)], [cloud]):
        np.testing.assert_allclose(changed(y, v, obstacles), fresh(y, v, obstacles), rtol=0, atol=1e-15)
    assert np.any(fresh(y, v, [Ball(o, 0.01)]) != ObstacleCoupling()(y, v, [Ball(o, 0.01)]))


@pytest.mark.parametrize(("name", "value"), [("n_basis", 1), ("n_basis", 2.5), ("alpha_z", -1.0),
                                             ("beta_z", np.nan), ("alpha_x", 0.0), ("phase_stop", -0.1),
                                             ("coupling", 3.0)])
def test_dmp_parameter_writes_are_checked_like_the_constructor(name, value):
    dmp = DMP()
    before = getattr(dmp, name)
    with pytest.raises(InvalidInputError) as written:
        setattr(dmp, name, value)
    with pytest.raises(InvalidInputError) as built:
        DMP(**{name: value})
    assert str(written.value) == str(built.value)
    assert getattr(dmp, name) is before or getattr(dmp, name) == before


def test_basis_parameters_rebuild_the_basis_before_the_fit_and_are_fixed_after_it(straight):
    """Before ``fit`` a new n_basis or alpha_x gives the basis of a DMP built with it; after ``fit`` the
    weights depend on every gain, so a write is refused (the weights would no longer reproduce the demo)."""
    t, y, _ = straight
    dmp = DMP()
    dmp.n_basis, dmp.alpha_x, dmp.alpha_z = 12, 3.0, 30.0
    fresh = DMP(n_basis=12, alpha_x=3.0, alpha_z=30.0, beta_z=25.0 / 4.0)
    np.testing.assert_array_equal(dmp.centers, fresh.centers)
    np.testing.assert_array_equal(dmp.widths, fresh.widths)
    np.testing.assert_allclose(dmp.fit(t, y).rollout().y, fresh.fit(t, y).rollout().y, rtol=0, atol=1e-12)
    for name in ("n_basis", "alpha_z", "beta_z", "alpha_x"):
        with pytest.raises(InvalidInputError, match="fitted with"):
            setattr(dmp, name, 2 * getattr(dmp, name))
    dmp.phase_stop = 10.0  # a run-time gain: free to change after the fit
    assert dmp.phase_stop == 10.0
