"""The paper's obstacle controllers EX, AP, PRIMARY, SMOOTH and their gains (eq. 14-31)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from taskqp.exceptions import InvalidInputError, ShapeError
from taskqp.methods import (
    ALPHA_V_MIN_DISTANCE,
    alpha_h,
    alpha_v,
    ap_solve,
    avoidance_velocity,
    ex_solve,
    obstacle_weights,
    primary_solve,
    smooth_solve,
)
from taskqp.solvers.closed_form import (
    dls_pinv,
    nullspace_projector,
    nullspace_solve,
    pinv,
    smallest_singular_value,
)

SETTINGS = settings(max_examples=60, deadline=None, database=None)
seeds = st.integers(0, 2**32 - 1)
dampings = st.floats(1e-3, 1.0)


def assert_close(a, b, tol: float = 1e-8) -> None:
    b = np.asarray(b, dtype=float)
    np.testing.assert_allclose(a, b, rtol=0, atol=tol * max(1.0, float(np.max(np.abs(b), initial=0.0))))


@st.composite
def problems(draw, min_obstacles: int = 0, max_obstacles: int = 4, spare: int = 1):
    """End-effector task (m × n, full row rank, at least ``spare`` redundant DOF per obstacle) and k
    obstacle rows with velocities."""
    rng = np.random.default_rng(draw(seeds))
    k = draw(st.integers(min_obstacles, max_obstacles))
    m = draw(st.integers(1, 6))
    n = m + spare * k + draw(st.integers(0, 2))
    J = rng.standard_normal((m, n))
    rows = [rng.standard_normal(n) for _ in range(k)]
    return J, rng.standard_normal(m), rows, rng.standard_normal(k)


def well_posed(J, rows) -> None:
    """Assume the stacked end-effector and obstacle rows are well conditioned."""
    assume(smallest_singular_value(np.vstack([J, *rows]) if rows else J) > 1e-3)


# --------------------------------------------------------------------------- gains (15), (16), (18), (20)
@SETTINGS
@given(st.floats(0.01, 1.0), st.floats(0.01, 1.0), st.floats(-1.0, 3.0))
def test_alpha_h_is_continuous_and_bounded(d_m, width, d):
    d_i = d_m + width
    a = alpha_h(d, d_m, d_i)
    assert 0.0 <= a <= 1.0
    assert alpha_h(d_m, d_m, d_i) == 1.0
    assert alpha_h(d_i, d_m, d_i) == pytest.approx(0.0, abs=1e-15)
    step = 1e-7 * width
    assert abs(alpha_h(d + step, d_m, d_i) - a) < 1e-5  # continuous (Lipschitz π/(2 width))
    assert alpha_h(d + step, d_m, d_i) <= a  # non-increasing with the distance
    if d <= d_m:
        assert a == 1.0
    if d >= d_i:
        assert a == 0.0


def test_alpha_h_printed_form_is_reachable_and_discontinuous():
    d_m, d_i = 0.2, 0.4
    d = np.linspace(0.21, 0.39, 7)
    assert_close(alpha_h(d, d_m, d_i, printed=True), 1.0 - alpha_h(d, d_m, d_i))
    assert alpha_h(d_m + 1e-9, d_m, d_i, printed=True) < 1e-6  # jumps from 1 at d_m
    assert alpha_h(d_i - 1e-9, d_m, d_i, printed=True) > 1 - 1e-6  # jumps to 0 at d_i
    assert alpha_h(0.1, d_m, d_i, printed=True) == 1.0
    assert alpha_h(0.5, d_m, d_i, printed=True) == 0.0


@SETTINGS
@given(st.floats(0.01, 1.0), st.floats(-1.0, 3.0))
def test_alpha_v(d_m, d):
    a = alpha_v(d, d_m)
    assert alpha_v(d_m, d_m) == 0.0  # smooth start at d_m (section 4.3)
    assert np.isfinite(a) and a >= 0.0
    if d >= d_m:
        assert a == 0.0
    elif d > ALPHA_V_MIN_DISTANCE * d_m:
        assert a == pytest.approx((d_m / d) ** 2 - 1.0)
    else:  # penetration or contact: clamped, finite, the largest value
        assert a == pytest.approx(1.0 / ALPHA_V_MIN_DISTANCE**2 - 1.0)
    assert alpha_v(d - 1e-3, d_m) >= a  # grows as the robot comes closer
    assert avoidance_velocity(d, d_m, 0.3) == pytest.approx(0.3 * a)


@SETTINGS
@given(st.lists(st.floats(-0.5, 1.0), min_size=1, max_size=6), st.floats(0.05, 1.0))
def test_obstacle_weights_sum_to_one(distances, d_i):
    w = obstacle_weights(distances, d_i)
    assert w.shape == (len(distances),)
    assert np.all(w >= 0) and w.sum() == pytest.approx(1.0)
    d = np.asarray(distances)
    if np.any(d < d_i):
        assert np.all(w[d >= d_i] == 0)
        closer = np.argmin(d)
        assert w[closer] == w.max()


def test_obstacle_weights_special_cases():
    assert_close(obstacle_weights([0.4, 0.4, 0.4], 0.4), np.full(3, 1 / 3))  # all exactly at d_i
    assert_close(obstacle_weights([0.1, 0.3], 0.4), [0.75, 0.25])
    assert obstacle_weights([], 0.4).shape == (0,)


# --------------------------------------------------------------------------- EX (17)-(20)
@SETTINGS
@given(problems(1, 1))
def test_ex_achieves_both_tasks_exactly(problem):
    J, xdot, rows, xo = problem
    well_posed(J, rows)
    q = ex_solve(J, xdot, rows, xo)
    assert_close(J @ q, xdot)
    assert_close(rows[0] @ q, xo[0])


@SETTINGS
@given(problems(1, 1), st.floats(0.0, 1.0))
def test_ex_is_the_compensating_two_level_solution(problem, a):
    J, xdot, rows, xo = problem
    q_full = nullspace_solve([J, rows[0]], [xdot, xo], compensating=True)
    q0 = pinv(J) @ xdot
    assert_close(ex_solve(J, xdot, rows, xo), q_full)
    assert_close(ex_solve(J, xdot, rows, xo, alpha_h=[a]), q0 + a * (q_full - q0))  # (17)
    assert_close(ex_solve(J, xdot, rows, xo, alpha_h=0.0), q0)


@SETTINGS
@given(problems(1, 1), dampings)
def test_ex_damped_is_the_damped_compensating_solution(problem, lam):
    J, xdot, rows, xo = problem
    well_posed(J, rows)
    expected = nullspace_solve([J, rows[0]], [xdot, xo], damping=lam, compensating=True)
    assert_close(ex_solve(J, xdot, rows, xo, damping=lam), expected)


@SETTINGS
@given(problems(), seeds)
def test_ex_several_obstacles_is_weighted_sum_19(problem, seed):
    J, xdot, rows, xo = problem
    rng = np.random.default_rng(seed)
    a, w = rng.uniform(0, 1, len(rows)), rng.uniform(0, 1, len(rows))
    N = nullspace_projector(J)
    q0 = pinv(J) @ xdot
    expected = q0 + sum((wi * ai * pinv(r[None] @ N) @ [x - r @ q0] for r, x, ai, wi in
                         zip(rows, xo, a, w, strict=True)), np.zeros_like(q0))
    assert_close(ex_solve(J, xdot, rows, xo, alpha_h=a, weights=w), expected, 1e-7)


@SETTINGS
@given(problems(), dampings, st.booleans())
def test_ex_with_a_rank_deficient_end_effector_task(problem, lam, damped):
    """A repeated end-effector row: J# is the (damped) inverse on the rank-r row space and N projects onto its
    exact null space; the compiled EX still equals (19) written with those."""
    J, xdot, rows, xo = problem
    assume(J.shape[0] >= 2)
    J = J.copy()
    J[1] = J[0]
    lam = lam if damped else 0.0
    N = nullspace_projector(J)
    q0 = (dls_pinv(J, lam) if lam else pinv(J)) @ xdot
    expected = q0.copy()
    for r, x in zip(rows, xo, strict=True):
        rn = r @ N
        if rn @ rn > 1e-20 * (r @ r):
            expected += rn * (x - r @ q0) / (rn @ rn + lam * lam) / len(rows)
    assert_close(ex_solve(J, xdot, rows, xo, damping=lam), expected, 1e-7)


# --------------------------------------------------------------------------- AP (21)-(23)
@SETTINGS
@given(problems())
def test_ap_keeps_end_effector_exact_and_is_22_23(problem):
    J, xdot, rows, xo = problem
    well_posed(J, rows)
    q = ap_solve(J, xdot, rows, xo)
    assert_close(J @ q, xdot)
    N = nullspace_projector(J)
    expected = pinv(J) @ xdot + N @ sum((pinv(r[None]) @ [x] for r, x in zip(rows, xo, strict=True)),
                                        np.zeros(J.shape[1]))
    assert_close(q, expected)
    if len(rows) == 1:
        assert_close(q, nullspace_solve([J, rows[0]], [xdot, xo], compensating=False))


@SETTINGS
@given(problems(1, 1))
def test_ap_reaches_less_critical_point_velocity_than_ex(problem):
    """Section 4.4: AP's critical-point velocity falls short of ẋ_o where EX's is exact."""
    J, xdot, rows, xo = problem
    well_posed(J, rows)
    J_do = rows[0]
    q_ap, q_ex = ap_solve(J, xdot, rows, xo), ex_solve(J, xdot, rows, xo)
    assert abs(J_do @ q_ex - xo[0]) < 1e-8 * max(1.0, abs(xo[0]))
    assert abs(J_do @ q_ap - xo[0]) >= abs(J_do @ q_ex - xo[0]) - 1e-12
    # AP's own contribution is ρ ẋ_o with ρ = J_do N J_do^T / ‖J_do‖² in [0, 1]: with a static end
    # effector (ẋ = 0) the achieved velocity is never larger than the commanded one, EX's equals it.
    still = ap_solve(J, np.zeros_like(xdot), rows, xo)
    assert abs(J_do @ still) <= abs(xo[0]) * (1 + 1e-12)
    rho = J_do @ nullspace_projector(J) @ J_do / (J_do @ J_do)
    assert_close(J_do @ still, rho * xo[0])


# --------------------------------------------------------------------------- PRIMARY (24)-(25)
@SETTINGS
@given(problems(min_obstacles=1), st.booleans())
def test_primary_keeps_avoidance_exact(problem, compensating):
    J, xdot, rows, xo = problem
    J_a = np.vstack(rows)
    assume(smallest_singular_value(J_a) > 1e-3)
    q = primary_solve(J_a, xo, J, xdot, compensating=compensating)
    assert_close(J_a @ q, xo)
    if compensating:
        assert_close(q, nullspace_solve([J_a, J], [xo, xdot]))
    else:  # the printed (25)
        assert_close(q, pinv(J_a) @ xo + nullspace_projector(J_a) @ pinv(J) @ xdot, 1e-7)


# --------------------------------------------------------------------------- SMOOTH (26)-(31)
@SETTINGS
@given(problems(min_obstacles=1), st.floats(0.0, 1.0))
def test_smooth_limits_and_interpolation(problem, lam):
    J, xdot, rows, xo = problem
    J_a = np.vstack(rows)
    k = len(rows)
    for damping in (0.0, lam):
        plain = dls_pinv(J, damping) @ xdot
        assert_close(smooth_solve(J_a, xo, np.zeros(k), J, xdot, damping=damping), plain)
        assert_close(smooth_solve(J_a, xo, 1.0, J, xdot, damping=damping),
                     primary_solve(J_a, xo, J, xdot, damping=damping, compensating=False), 1e-7)
    if k == 1:  # with one row, q̇ is affine in α_h: a continuous blend of the two limits
        q0, q1 = smooth_solve(J_a, xo, 0.0, J, xdot), smooth_solve(J_a, xo, 1.0, J, xdot)
        assert_close(smooth_solve(J_a, xo, lam, J, xdot), (1 - lam) * q0 + lam * q1, 1e-7)


@SETTINGS
@given(problems(1, 1), st.floats(0.0, 1.0))
def test_smooth_printed_30(problem, a):
    J, xdot, rows, xo = problem
    J_do = rows[0][None]
    printed = pinv(J_do) @ xo + (np.eye(J.shape[1]) - a * pinv(J_do) @ J_do) @ pinv(J) @ xdot
    assert_close(smooth_solve(J_do, xo, a, J, xdot, scale_avoidance=False), printed, 1e-7)
    # on the paper's schedule ẋ_o = α_v v_o is 0 unless α_h = 1: both forms agree there
    assert_close(smooth_solve(J_do, [0.0], a, J, xdot), smooth_solve(J_do, [0.0], a, J, xdot,
                                                                      scale_avoidance=False))


# --------------------------------------------------------------------------- no obstacles
@SETTINGS
@given(problems(0, 0), st.floats(0.0, 1.0))
def test_every_controller_reduces_to_plain_inverse_without_obstacles(problem, lam):
    J, xdot, _, _ = problem
    plain = dls_pinv(J, lam) @ xdot
    n = J.shape[1]
    assert_close(ex_solve(J, xdot, [], [], damping=lam), plain)
    assert_close(ap_solve(J, xdot, [], [], damping=lam), plain)
    assert_close(primary_solve(np.zeros((0, n)), [], J, xdot, damping=lam), plain)
    assert_close(primary_solve([], [], J, xdot, damping=lam, compensating=False), plain)
    assert_close(smooth_solve(np.zeros((0, n)), [], [], J, xdot, damping=lam), plain)


# --------------------------------------------------------------------------- section 4.2
def planar_position(q: np.ndarray, lengths: np.ndarray, link: int, fraction: float = 1.0) -> np.ndarray:
    """Position of the point at ``fraction`` along link ``link`` (0-based) of a planar revolute arm."""
    th = np.cumsum(q)[: link + 1]
    L = np.array(lengths[: link + 1], dtype=float)
    L[-1] *= fraction
    return np.array([L @ np.cos(th), L @ np.sin(th)])


def planar_jacobian(q: np.ndarray, lengths: np.ndarray, link: int, fraction: float = 1.0) -> np.ndarray:
    """Analytic 2 × n Jacobian of that point: column j sums (-l_i sin θ_i, l_i cos θ_i) over i >= j."""
    th = np.cumsum(q)[: link + 1]
    L = np.array(lengths[: link + 1], dtype=float)
    L[-1] *= fraction
    J = np.zeros((2, len(q)))
    for j in range(link + 1):
        J[:, j] = [-L[j:] @ np.sin(th[j:]), L[j:] @ np.cos(th[j:])]
    return J


def test_planar_jacobian_matches_finite_differences():
    q, lengths = np.array([0.3, -0.8, 1.1]), np.array([1.0, 0.8, 0.6])
    for link, fraction in ((2, 1.0), (1, 0.5)):
        h = 1e-6
        fd = np.column_stack([(planar_position(q + h * e, lengths, link, fraction)
                               - planar_position(q - h * e, lengths, link, fraction)) / (2 * h)
                              for e in np.eye(3)])
        assert_close(planar_jacobian(q, lengths, link, fraction), fd, 1e-8)


@SETTINGS
@given(st.tuples(*[st.floats(-np.pi, np.pi)] * 3), st.floats(0, 2 * np.pi), st.floats(0.05, 1.0), seeds)
def test_section_4_2_reduced_operational_space(q, angle, v, seed):
    """Planar 3-DOF arm, 2-D end-effector task: with a 2-D ẋ_o, rank(J_o N) = 1 and the exact
    solution misses ẋ_o; the 1-D task n^T J_o (14) is reached exactly."""
    q, lengths = np.array(q), np.array([1.0, 0.8, 0.6])
    J = planar_jacobian(q, lengths, link=2)  # end effector
    J_o = planar_jacobian(q, lengths, link=1, fraction=0.5)  # critical point in the middle of link 2
    normal = np.array([np.cos(angle), np.sin(angle)])
    J_do = normal @ J_o
    N = nullspace_projector(J)
    assume(smallest_singular_value(J) > 0.05 and np.linalg.norm(J_do @ N) > 0.05)
    xdot = np.random.default_rng(seed).standard_normal(2)
    assert np.linalg.matrix_rank(J_o @ N, tol=1e-9) == 1

    xo_2d = v * normal
    q_2d = nullspace_solve([J, J_o], [xdot, xo_2d])  # (11) with the 2-D critical-point task
    assert_close(J @ q_2d, xdot)
    achievable = J_o @ J.T @ np.linalg.solve(J @ J.T, xdot) + J_o @ N @ np.linalg.lstsq(J_o @ N, xo_2d - J_o
                                                                   @ pinv(J) @ xdot, rcond=1e-9)[0]
    assert_close(J_o @ q_2d, achievable, 1e-7)  # the best it can do in the 1-D range of J_o N ...
    miss = xo_2d - J_o @ pinv(J) @ xdot
    U = np.linalg.svd(J_o @ N)[0]
    assume(abs(U[:, 1] @ miss) > 1e-3)  # ... which generically is not ẋ_o
    assert np.linalg.norm(J_o @ q_2d - xo_2d) > 1e-4

    q_1d = ex_solve(J, xdot, [J_do], [v])
    assert_close(J @ q_1d, xdot)
    assert_close(J_do @ q_1d, v)


# --------------------------------------------------------------------------- bad input
def test_bad_shapes_raise_with_expected_and_received():
    J, x = np.ones((2, 4)), np.ones(2)
    with pytest.raises(ShapeError, match=r"J_do_list.*\(1, 4\).*received"):
        ex_solve(J, x, [np.ones(3)], [0.1])
    with pytest.raises(ShapeError, match=r"xdo_list.*expected shape \(1,\), received \(2,\)"):
        ap_solve(J, x, [np.ones(4)], [0.1, 0.2])
    with pytest.raises(ShapeError, match=r"xdot for J.*expected shape \(2,\), received \(3,\)"):
        ex_solve(J, np.ones(3), [], [])
    with pytest.raises(ShapeError, match=r"J_a.*4\).*received \(1, 3\)"):
        primary_solve(np.ones(3), [0.1], J, x)
    with pytest.raises(ShapeError, match=r"alpha_h.*\(2,\).*\(3,\)"):
        smooth_solve(np.ones((2, 4)), [0.1, 0.1], [1, 1, 1], J, x)
    with pytest.raises(ShapeError, match="weights"):
        ex_solve(J, x, [np.ones(4)], [0.1], weights=[0.5, 0.5])


def test_bad_values_raise():
    J, x, row = np.ones((2, 4)), np.ones(2), np.arange(4.0)
    with pytest.raises(InvalidInputError, match="NaN"):
        ex_solve(J, [np.nan, 0.0], [row], [0.1])
    with pytest.raises(InvalidInputError, match="NaN"):
        ap_solve(J, x, [row], [np.inf])
    with pytest.raises(InvalidInputError, match="NaN"):
        alpha_h(np.nan, 0.2, 0.4)
    with pytest.raises(InvalidInputError, match="damping"):
        ex_solve(J, x, [row], [0.1], damping=-1.0)
    with pytest.raises(InvalidInputError, match="damping"):
        primary_solve(row, [0.1], J, x, damping=-1e-3)
    with pytest.raises(InvalidInputError, match="alpha_h"):
        smooth_solve(row, [0.1], 1.5, J, x)
    with pytest.raises(InvalidInputError, match="weights"):
        ex_solve(J, x, [row], [0.1], weights=[-1.0])
    with pytest.raises(InvalidInputError, match="d_i"):
        alpha_h(0.3, 0.4, 0.2)
    with pytest.raises(InvalidInputError, match="d_m"):
        alpha_v(0.3, -0.2)
    with pytest.raises(InvalidInputError, match="v_o"):
        avoidance_velocity(0.1, 0.2, -1.0)


def test_zero_rows_and_singular_projections_stay_finite():
    J, x = np.array([[1.0, 0.0, 0.0]]), np.array([0.5])
    dependent = np.array([2.0, 0.0, 0.0])  # J_do N = 0: no redundancy left for this obstacle
    for q in (ex_solve(J, x, [dependent, np.zeros(3)], [0.3, 0.3]),
              ap_solve(J, x, [np.zeros(3)], [0.3]),
              smooth_solve(np.zeros(3), [0.3], 1.0, J, x),
              primary_solve(dependent, [0.3], J, x)):
        assert np.all(np.isfinite(q))
    assert_close(ex_solve(J, x, [dependent], [0.3]), pinv(J) @ x)
