"""Identities of the closed-form inverses and task-priority solutions (eq. 5-6, 25, 32-43)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from taskqp.exceptions import InvalidInputError, ShapeError, TaskqpError
from taskqp.solvers.closed_form import (
    adaptive_dls_pinv,
    dls_pinv,
    extended_solve,
    nullspace_projector,
    nullspace_solve,
    pinv,
    pwdls_inverse,
    pwdls_solve,
    smallest_singular_value,
    task_mapping,
)

SETTINGS = settings(max_examples=60, deadline=None, database=None)
seeds = st.integers(0, 2**32 - 1)
dampings = st.floats(1e-3, 3.0)


def low_rank(rng: np.random.Generator, m: int, n: int, rank: int) -> np.ndarray:
    """An m × n matrix of the given rank, a product of thin Gaussian factors (rank 0: zero)."""
    return rng.standard_normal((m, rank)) @ rng.standard_normal((rank, n))


@st.composite
def matrices(draw, full_rank: bool = False, max_m: int = 8, max_n: int = 9) -> np.ndarray:
    m, n = draw(st.integers(1, max_m)), draw(st.integers(1, max_n))
    rank = min(m, n) if full_rank else draw(st.integers(0, min(m, n)))
    return low_rank(np.random.default_rng(draw(seeds)), m, n, rank)


@st.composite
def stacks(draw, min_levels: int = 1, max_levels: int = 4) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Task levels with rank-deficient Jacobians and rows dependent on higher levels."""
    rng = np.random.default_rng(draw(seeds))
    n = draw(st.integers(1, 9))
    Js: list[np.ndarray] = []
    for _ in range(draw(st.integers(min_levels, max_levels))):
        m = draw(st.integers(1, 5))
        J = low_rank(rng, m, n, draw(st.integers(0, min(m, n))))
        dependent = draw(st.integers(0, m)) if Js else 0
        if dependent:  # rows that are combinations of the rows of the levels above
            J[:dependent] = rng.standard_normal((dependent, sum(len(P) for P in Js))) @ np.vstack(Js)
        Js.append(J)
    return Js, [rng.standard_normal(len(J)) for J in Js]


def sigma_gap(A: np.ndarray, ref: float, keep: float = 1e-5, drop: float = 1e-11) -> int:
    """Rank of A, assuming (hypothesis) a clear gap between its singular values relative to ``ref``."""
    s = np.linalg.svd(A, compute_uv=False)
    assume(not np.any((s > drop * ref) & (s < keep * ref)))
    return int(np.sum(s >= keep * ref))


def lexicographic(Js: list[np.ndarray], xs: list[np.ndarray]) -> np.ndarray:
    """Independent minimum-norm lexicographic solution: least squares in successive null-space bases."""
    n = Js[0].shape[1]
    q, Z = np.zeros(n), np.eye(n)
    for J, x in zip(Js, xs, strict=True):
        if Z.shape[1] == 0:
            break
        A = J @ Z
        U, s, Vt = np.linalg.svd(A, full_matrices=True)
        r = sigma_gap(A, max(np.linalg.norm(J), 1e-300))
        q = q + Z @ (Vt[:r].T @ ((U[:, :r].T @ (x - J @ q)) / s[:r]))
        Z = Z @ Vt[r:].T  # orthonormal basis of what the levels so far leave free
    return q


def assert_close(a: np.ndarray, b: np.ndarray, tol: float = 1e-8) -> None:
    scale = max(1.0, float(np.max(np.abs(b), initial=0.0)))
    np.testing.assert_allclose(a, b, rtol=0, atol=tol * scale)


# --------------------------------------------------------------------------- pinv, DLS (6)
@SETTINGS
@given(matrices())
def test_pinv_moore_penrose_conditions(J):
    sigma_gap(J, max(np.linalg.norm(J), 1e-300))
    P = pinv(J)
    assert P.shape == J.shape[::-1]
    assert_close(J @ P @ J, J)
    assert_close(P @ J @ P, P)
    assert_close((J @ P).T, J @ P)
    assert_close((P @ J).T, P @ J)
    assert_close(P, np.linalg.pinv(J, rcond=1e-10))


@SETTINGS
@given(matrices(), dampings)
def test_dls_pinv_equals_explicit_formula(J, lam):
    m, n = J.shape
    explicit = J.T @ np.linalg.solve(J @ J.T + lam**2 * np.eye(m), np.eye(m))
    assert_close(dls_pinv(J, lam), explicit)
    assert_close(dls_pinv(J, lam), np.linalg.solve(J.T @ J + lam**2 * np.eye(n), J.T))


@SETTINGS
@given(matrices(full_rank=True))
def test_dls_pinv_tends_to_pinv_for_full_rank(J):
    assume(smallest_singular_value(J) > 1e-2 * np.linalg.norm(J, 2))
    s_min = smallest_singular_value(J)
    errors = [np.linalg.norm(dls_pinv(J, c * s_min) - pinv(J), 2) for c in (1e-1, 1e-3, 1e-5)]
    assert errors[2] < 1e-8 * np.linalg.norm(pinv(J), 2)  # relative error ≈ (λ/σ_min)²
    assert errors[0] >= errors[1] >= errors[2]


@SETTINGS
@given(matrices())
def test_dls_pinv_with_zero_damping_is_pinv(J):
    assert_close(dls_pinv(J, 0.0), pinv(J))


@SETTINGS
@given(seeds, st.integers(1, 6), st.integers(0, 3), st.floats(1e-4, 2.0), st.floats(0.01, 1.0))
def test_adaptive_dls_damps_only_near_singularity(seed, m, extra, s_min, eps):
    rng = np.random.default_rng(seed)
    n = m + extra
    U = np.linalg.qr(rng.standard_normal((m, m)))[0]
    V = np.linalg.qr(rng.standard_normal((n, m)))[0]
    s = np.sort(np.concatenate([[s_min], rng.uniform(2.0, 3.0, m - 1)]))[::-1]
    J = (U * s) @ V.T
    assert smallest_singular_value(J) == pytest.approx(s_min)
    lam_max = 0.3
    expected = pinv(J) if s_min >= eps else dls_pinv(J, lam_max * np.sqrt(1 - (s_min / eps) ** 2))
    assert_close(adaptive_dls_pinv(J, lam_max, eps), expected)


@SETTINGS
@given(matrices())
def test_smallest_singular_value(J):
    assert smallest_singular_value(J) == pytest.approx(np.linalg.svd(J, compute_uv=False)[-1], abs=1e-12)


# --------------------------------------------------------------------------- null-space projector (5)
@SETTINGS
@given(matrices())
def test_projector_idempotent_symmetric_annihilating(J):
    N = nullspace_projector(J)
    rank = sigma_gap(J, max(np.linalg.norm(J), 1e-300))
    assert_close(N @ N, N)
    assert_close(N.T, N)
    assert_close(J @ N, np.zeros_like(J))
    assert round(np.trace(N)) == J.shape[1] - rank


@SETTINGS
@given(matrices(), dampings)
def test_projector_with_given_inverse(J, lam):
    Jd = dls_pinv(J, lam)
    assert_close(nullspace_projector(J, Jd), np.eye(J.shape[1]) - Jd @ J)


@SETTINGS
@given(seeds, st.integers(1, 5), st.integers(1, 4), st.integers(0, 4))
def test_projector_absorbs_into_projected_pinv(seed, m, m_o, extra):
    """N (J_o N)+ = (J_o N)+: why (11) may omit N in front of (J_o N)#."""
    rng = np.random.default_rng(seed)
    n = m + extra + 1
    J, J_o = rng.standard_normal((m, n)), rng.standard_normal((m_o, n))
    N = nullspace_projector(J)
    JN_pinv = pinv(J_o @ N)
    assert_close(N @ JN_pinv, JN_pinv)


# --------------------------------------------------------------------------- strict priority
@SETTINGS
@given(seeds, st.integers(1, 6), st.integers(0, 4), st.integers(1, 5))
def test_compensating_first_level_exact_when_feasible(seed, m1, extra, m2):
    rng = np.random.default_rng(seed)
    n = m1 + extra
    Js = [rng.standard_normal((m1, n)), rng.standard_normal((m2, n))]
    xs = [rng.standard_normal(m1), rng.standard_normal(m2)]
    assume(smallest_singular_value(Js[0]) > 1e-3)
    q = nullspace_solve(Js, xs)
    assert_close(Js[0] @ q, xs[0])


@SETTINGS
@given(seeds, st.lists(st.integers(1, 4), min_size=1, max_size=4), st.integers(0, 3))
def test_compensating_every_level_exact_when_redundancy_suffices(seed, sizes, extra):
    rng = np.random.default_rng(seed)
    n = sum(sizes) + extra
    Js = [rng.standard_normal((m, n)) for m in sizes]
    xs = [rng.standard_normal(m) for m in sizes]
    assume(smallest_singular_value(np.vstack(Js)) > 1e-3)
    q = nullspace_solve(Js, xs)
    for J, x in zip(Js, xs, strict=True):
        assert_close(J @ q, x, 1e-7)
    assert_close(q, pinv(np.vstack(Js)) @ np.concatenate(xs), 1e-7)  # the minimum-norm solution


@settings(max_examples=150, deadline=None, database=None)
@given(stacks())
def test_compensating_is_minimum_norm_lexicographic(stack):
    Js, xs = stack
    assert_close(nullspace_solve(Js, xs), lexicographic(Js, xs), 1e-6)


@SETTINGS
@given(seeds, st.lists(st.integers(1, 3), min_size=1, max_size=4), st.integers(0, 3))
def test_non_compensating_equals_compensating_for_orthogonal_row_spaces(seed, sizes, extra):
    rng = np.random.default_rng(seed)
    n = sum(sizes) + extra
    Q = np.linalg.qr(rng.standard_normal((n, n)))[0]
    cols = np.split(Q[:, : sum(sizes)], np.cumsum(sizes)[:-1], axis=1)
    Js = [rng.standard_normal((m, m)) @ C.T for m, C in zip(sizes, cols, strict=True)]
    xs = [rng.standard_normal(m) for m in sizes]
    assert_close(nullspace_solve(Js, xs, compensating=False), nullspace_solve(Js, xs), 1e-7)


@SETTINGS
@given(stacks(min_levels=2, max_levels=2))
def test_non_compensating_two_levels_is_printed_25(stack):
    (Ja, Jb), (xa, xb) = stack
    expected = pinv(Ja) @ xa + nullspace_projector(Ja) @ pinv(Jb) @ xb
    sigma_gap(Ja, max(np.linalg.norm(Ja), 1e-300))
    sigma_gap(Jb, max(np.linalg.norm(Jb), 1e-300))
    assert_close(nullspace_solve([Ja, Jb], [xa, xb], compensating=False), expected, 1e-6)


@SETTINGS
@given(seeds, st.integers(1, 4), st.integers(1, 4), st.integers(0, 3), dampings)
def test_damped_compensating_uses_dls_of_projected_jacobian(seed, m1, m2, extra, lam):
    rng = np.random.default_rng(seed)
    n = m1 + m2 + extra
    J1, J2 = rng.standard_normal((m1, n)), rng.standard_normal((m2, n))
    x1, x2 = rng.standard_normal(m1), rng.standard_normal(m2)
    assume(smallest_singular_value(J1) > 1e-2 and smallest_singular_value(J2 @ nullspace_projector(J1)) > 1e-2)
    q1 = dls_pinv(J1, lam) @ x1
    expected = q1 + dls_pinv(J2 @ nullspace_projector(J1), lam) @ (x2 - J2 @ q1)
    assert_close(nullspace_solve([J1, J2], [x1, x2], damping=lam), expected)
    assert_close(nullspace_solve([J1], [x1], damping=lam), q1)


def test_dependent_and_zero_levels_are_harmless():
    rng = np.random.default_rng(1)
    J1 = rng.standard_normal((2, 5))
    x1 = rng.standard_normal(2)
    J2 = np.vstack([J1[0] + J1[1], rng.standard_normal(5)])  # first row dependent on level 1
    x2 = np.array([123.0, 0.5])
    q = nullspace_solve([J1, J2, np.zeros((3, 5))], [x1, x2, np.ones(3)])
    assert_close(J1 @ q, x1)
    assert_close(J2[1] @ q, 0.5)
    assert np.all(np.isfinite(q))
    assert np.all(np.isfinite(nullspace_solve([J1, J2], [x1, x2], damping=1e-8)))


# --------------------------------------------------------------------------- extended Jacobian, PWDLS
@SETTINGS
@given(stacks(), st.floats(0.0, 2.0))
def test_extended_solve_is_stacked_inverse(stack, lam):
    Js, xs = stack
    assert_close(extended_solve(Js, xs, lam), dls_pinv(np.vstack(Js), lam) @ np.concatenate(xs))


@SETTINGS
@given(stacks(), dampings, st.floats(0.1, 10.0))
def test_pwdls_with_equal_priorities_is_dls(stack, lam, p):
    Js, xs = stack
    J_E, x_E = np.vstack(Js), np.concatenate(xs)
    ones = [1.0] * len(Js)
    assert_close(pwdls_solve(Js, xs, ones, lam), dls_pinv(J_E, lam) @ x_E)
    assert_close(pwdls_solve(Js, xs, [p] * len(Js), lam), dls_pinv(J_E, lam * np.sqrt(p)) @ x_E)


@SETTINGS
@given(stacks(), st.floats(0.05, 2.0), st.lists(st.floats(0.2, 5.0), min_size=4, max_size=4))
def test_pwdls_m_and_n_forms_agree(stack, lam, p):
    Js, xs = stack
    p = p[: len(Js)]
    assert_close(pwdls_solve(Js, xs, p, lam, form="m"), pwdls_solve(Js, xs, p, lam, form="n"), 1e-7)


@SETTINGS
@given(stacks(), dampings, st.lists(st.floats(0.1, 10.0), min_size=4, max_size=4))
def test_pwdls_minimises_weighted_damped_cost(stack, lam, p):
    """(38) minimises λ²‖q̇‖² + Σ (1/p_i)‖ẋ_i - J_i q̇‖² (the corrected (40))."""
    Js, xs = stack
    p = p[: len(Js)]
    q = pwdls_solve(Js, xs, p, lam)
    gradient = lam**2 * q - sum(J.T @ (x - J @ q) / pi for J, x, pi in zip(Js, xs, p, strict=True))
    assert_close(gradient, np.zeros_like(q), 1e-8)
    # the cost is ‖[W^½ (ẋ_E - J_E q̇); λ q̇]‖²: an ordinary least-squares problem (stabler than the
    # normal equations, whose condition number is ~‖J‖²/λ²)
    w = np.repeat(1.0 / np.sqrt(p), [len(J) for J in Js])
    A = np.vstack([np.vstack(Js) * w[:, None], lam * np.eye(len(q))])
    b = np.concatenate([np.concatenate(xs) * w, np.zeros(len(q))])
    conditioning = (np.linalg.norm(A, 2) / lam) ** 2 * np.finfo(float).eps  # LS sensitivity
    assert_close(q, np.linalg.lstsq(A, b, rcond=None)[0], max(1e-9, 10 * conditioning))


@SETTINGS
@given(matrices(), st.floats(0.05, 2.0), seeds)
def test_pwdls_inverse_matches_printed_formula(J_E, lam, seed):
    p = np.random.default_rng(seed).uniform(0.2, 5.0, len(J_E))
    printed = J_E.T @ np.linalg.inv(J_E @ J_E.T + lam**2 * np.diag(p))
    assert_close(pwdls_inverse(J_E, p, lam, form="m"), printed)
    assert_close(pwdls_inverse(J_E, p, lam, form="n"), printed)


def planar_points_jacobian(q: np.ndarray, lengths: np.ndarray) -> list[np.ndarray]:
    """2 × n Jacobians of the ends of the last three links of a planar arm (Fig. 14's control points)."""
    th = np.cumsum(q)
    def at(link):
        J = np.zeros((2, len(q)))
        for j in range(link + 1):
            J[0, j] = -np.sum(lengths[j : link + 1] * np.sin(th[j : link + 1]))
            J[1, j] = np.sum(lengths[j : link + 1] * np.cos(th[j : link + 1]))
        return J
    return [at(len(q) - 3), at(len(q) - 2), at(len(q) - 1)]


def test_fig14_n_form_is_stable_for_tiny_damping():
    """Fig. 14: 4-DOF planar arm, three 2-D tasks (m_t = 6 > n = 4), λ = 1e-8: the n form is the
    weighted least-squares solution, finite and accurate."""
    Js = planar_points_jacobian(np.array([0.3, 0.5, -0.4, 0.7]), np.array([0.5, 0.4, 0.3, 0.2]))
    xs = [np.array([1.0, 0.0]), np.array([0.0, 1.0]), np.array([0.5, 0.5])]
    a = 5.0

    def errors(p):
        q = pwdls_solve(Js, xs, p, 1e-8)
        return np.array([np.linalg.norm(J @ q - x) for J, x in zip(Js, xs, strict=True)])

    for p in ([1, 1, 1], [1, a, a**2], [a, 1, a**2], [a, a**2, 1]):
        w = np.sqrt(1.0 / np.repeat(p, 2))
        weighted_ls = np.linalg.lstsq(np.vstack(Js) * w[:, None], np.concatenate(xs) * w, rcond=None)[0]
        assert_close(pwdls_solve(Js, xs, p, 1e-8), weighted_ls, 1e-9)
        A, _ = task_mapping(Js, p, 1e-8)
        assert np.all(np.isfinite(A))
        if p != [1, 1, 1]:  # the task with the smallest p is tracked best, better than with equal p
            top = int(np.argmin(p))
            assert np.argmin(errors(p)) == top
            assert errors(p)[top] < errors([1, 1, 1])[top]


@SETTINGS
@given(stacks(), dampings, st.lists(st.floats(0.1, 10.0), min_size=4, max_size=4))
def test_task_mapping_blocks_reassemble(stack, lam, p):
    Js, _ = stack
    p = p[: len(Js)]
    A, blocks = task_mapping(Js, p, lam)
    J_E = np.vstack(Js)
    assert_close(A, J_E @ pwdls_inverse(J_E, np.repeat(p, [len(J) for J in Js]), lam))
    assert_close(np.block(blocks), A)
    assert [b.shape for b in blocks[0]] == [(len(Js[0]), len(J)) for J in Js]


@SETTINGS
@given(seeds)
def test_task_mapping_not_symmetric_when_priorities_differ(seed):
    rng = np.random.default_rng(seed)
    Js = [rng.standard_normal((2, 4)) for _ in range(3)]  # m_t = 6 > n = 4
    A_equal, _ = task_mapping(Js, [1, 1, 1], 0.1)
    A, _ = task_mapping(Js, [1, 5, 25], 0.1)
    assert_close(A_equal, A_equal.T)
    assert np.abs(A - A.T).max() > 1e-3


# --------------------------------------------------------------------------- bad input
def test_shape_errors_say_expected_and_received():
    J = np.ones((2, 4))
    with pytest.raises(ShapeError, match=r"expected shape .*4.*received \(3, 5\)"):
        nullspace_solve([J, np.ones((3, 5))], [np.ones(2), np.ones(3)])
    with pytest.raises(ShapeError, match=r"velocities\[0\].*expected shape \(2,\), received \(3,\)"):
        nullspace_solve([J], [np.ones(3)])
    with pytest.raises(ShapeError, match="levels"):
        extended_solve([J, J], [np.ones(2)])
    with pytest.raises(ShapeError, match=r"p_rows.*\(2,\).*\(3,\)"):
        pwdls_inverse(J, [1, 1, 1], 0.1)
    with pytest.raises(ShapeError, match="priorities"):
        pwdls_solve([J], [np.ones(2)], [1, 2], 0.1)
    with pytest.raises(ShapeError, match=r"J_pinv.*\(4, 2\)"):
        nullspace_projector(J, np.ones((2, 2)))
    with pytest.raises(ShapeError):
        pinv(np.ones((2, 2, 2)))


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_input_raises(bad):
    J = np.ones((2, 3))
    J[0, 1] = bad
    for call in (lambda: pinv(J), lambda: dls_pinv(J, 0.1), lambda: nullspace_projector(J),
                 lambda: nullspace_solve([J], [np.ones(2)]), lambda: task_mapping([J], [1], 0.1),
                 lambda: nullspace_solve([np.ones((2, 3))], [[1.0, bad]])):
        with pytest.raises(InvalidInputError, match="NaN or inf"):
            call()


def test_invalid_values_raise():
    J, x = np.ones((2, 3)), np.ones(2)
    with pytest.raises(InvalidInputError, match="damping"):
        dls_pinv(J, -0.1)
    with pytest.raises(InvalidInputError, match="damping"):
        nullspace_solve([J], [x], damping=-1.0)
    with pytest.raises(InvalidInputError, match="priorities"):
        pwdls_solve([J], [x], [0.0], 0.1)
    with pytest.raises(InvalidInputError, match="priorities"):
        pwdls_solve([J], [x], [-1.0], 0.1)
    with pytest.raises(InvalidInputError, match="p_rows"):
        pwdls_inverse(J, [1.0, -2.0], 0.1)
    with pytest.raises(InvalidInputError, match="form"):
        pwdls_solve([J], [x], [1.0], 0.1, form="x")
    with pytest.raises(InvalidInputError, match="at least one"):
        nullspace_solve([], [])
    with pytest.raises(InvalidInputError, match="sigma_threshold"):
        adaptive_dls_pinv(J, 0.1, 0.0)
    with pytest.raises(InvalidInputError, match="singular"):  # printed form without damping, m_t > n
        pwdls_inverse(np.ones((3, 2)), [1, 1, 1], 0.0, form="m")
    with pytest.raises(TaskqpError):
        pinv("not a matrix")


def test_degenerate_sizes():
    assert pinv(np.zeros((0, 3))).shape == (3, 0)
    assert_close(pinv(np.zeros((2, 3))), np.zeros((3, 2)))
    assert_close(nullspace_projector(np.zeros((0, 3))), np.eye(3))
    assert_close(nullspace_solve([np.zeros((0, 3)), np.eye(3)], [[], [1, 2, 3]]), np.array([1.0, 2, 3]))
    assert smallest_singular_value(np.zeros((0, 3))) == 0.0
    assert_close(pinv([1.0, 0.0, 0.0]), np.array([[1.0], [0.0], [0.0]]))  # 1-D = one row
