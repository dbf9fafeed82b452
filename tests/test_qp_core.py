"""Array-level QP layer: backends agree, the fast workspace equals the generic path, the weighted QP
equals its closed form, the hierarchy equals the minimum-norm lexicographic solution, priorities hold."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.linalg import null_space

from taskqp.exceptions import (
    BackendNotInstalledError,
    InfeasibleError,
    InvalidInputError,
    ShapeError,
    UnknownNameError,
)
from taskqp.solvers import backends as bk
from taskqp.solvers.backends import DEFAULT_BACKEND, available_backends, get_backend
from taskqp.solvers.hqp import HARD_LEVEL, Level, solve_hierarchy
from taskqp.solvers.qp import LinearConstraints, LSQTerm, solve_weighted

BACKENDS = available_backends()
DIRECT = [b for b in ("daqp", "proxqp") if b in BACKENDS]
EXACT = "quadprog" if "quadprog" in BACKENDS else "daqp"  # an exact active-set reference (generic path)
HYP = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# ---------------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------------
def random_qp(rng: np.random.Generator, n: int, m_in: int, m_eq: int) -> dict:
    """A feasible strictly convex QP: every constraint holds at a random interior point x_f."""
    M = rng.standard_normal((n + 2, n))
    H = M.T @ M + 0.1 * np.eye(n)
    g = 3.0 * rng.standard_normal(n)
    x_f = rng.uniform(-0.4, 0.4, n)
    C = rng.standard_normal((m_in, n))
    v = C @ x_f
    u = v + rng.uniform(0.0, 0.5, m_in)
    l = v - rng.uniform(0.0, 0.5, m_in)
    l[rng.random(m_in) < 0.5] = -np.inf  # one-sided rows
    A_eq = rng.standard_normal((m_eq, n))
    b_eq = A_eq @ x_f
    lb = -0.5 * np.ones(n)
    ub = 0.5 * np.ones(n)
    ub[rng.random(n) < 0.2] = np.inf  # partly infinite box
    return {"H": H, "g": g, "C": C, "u": u, "l": l, "lb": lb, "ub": ub,
            "A_eq": A_eq if m_eq else None, "b_eq": b_eq if m_eq else None}


def lexicographic_min_norm(levels: list[tuple[np.ndarray, np.ndarray, np.ndarray]], n: int) -> np.ndarray:
    """Independent reference: successive null-space bases (scipy) and least squares."""
    x = np.zeros(n)
    Z = np.eye(n)
    for A, b, w in levels:
        if Z.shape[1] == 0:
            break
        sw = np.sqrt(w)
        WA = sw[:, None] * A
        B = WA @ Z
        if np.linalg.norm(B) <= 1e-9 * np.linalg.norm(WA):  # level fully dependent on higher ones
            continue
        z = np.linalg.lstsq(B, sw * (b - A @ x), rcond=1e-9)[0]
        x = x + Z @ z
        Z = Z @ null_space(B, rcond=1e-9)
    return x


def random_levels(rng: np.random.Generator, n: int, n_levels: int
                  ) -> tuple[list[tuple[np.ndarray, np.ndarray, np.ndarray]], float]:
    """Random equality levels: full rank, rank deficient, and (partly) dependent on higher levels.

    Returns the levels and the smallest singular value above the rank threshold met by the reference
    (to skip ill-conditioned draws whose answer depends on the tolerance).
    """
    levels = []
    stacked: list[np.ndarray] = []
    for _ in range(n_levels):
        m = int(rng.integers(1, n + 1))
        kind = rng.choice(["full", "lowrank", "dependent", "mixed"]) if stacked else rng.choice(
            ["full", "lowrank"])
        if kind == "full":
            A = rng.standard_normal((m, n))
        elif kind == "lowrank":
            rk = int(rng.integers(1, max(1, min(m, n) - 1) + 1))
            A = rng.standard_normal((m, rk)) @ rng.standard_normal((rk, n))
        else:
            P = np.vstack(stacked)
            A = rng.standard_normal((m, P.shape[0])) @ P
            if kind == "mixed" and m > 1:
                A[: m // 2] = rng.standard_normal((m // 2, n))
        b = rng.standard_normal(m)
        w = rng.uniform(0.5, 2.0, m) if rng.random() < 0.5 else np.ones(m)
        levels.append((A, b, w))
        stacked.append(A)
    # conditioning of the reference: smallest kept singular value of every projected level
    smin = np.inf
    Z = np.eye(n)
    for A, _, w in levels:
        if Z.shape[1] == 0:
            break
        WA = np.sqrt(w)[:, None] * A
        B = WA @ Z
        s = np.linalg.svd(B, compute_uv=False)
        scale = max(np.linalg.norm(WA), 1e-300)
        kept = s[s > 1e-9 * max(s.max(initial=0.0), 1e-300)] if np.linalg.norm(B) > 1e-9 * scale else []
        gap = s[(s > 1e-12 * scale) & (s <= 1e-9 * max(s.max(initial=0.0), 1e-300))]
        if len(gap):
            smin = 0.0  # a singular value between the two tolerances: ambiguous draw
        if len(kept):
            smin = min(smin, float(np.min(kept)) / scale)
            Z = Z @ null_space(B, rcond=1e-9)
    return levels, smin


def as_levels(levels: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> list[Level]:
    return [Level([LSQTerm(A, b, w)], name=f"L{k}") for k, (A, b, w) in enumerate(levels)]


# ---------------------------------------------------------------------------------------------------
# backends
# ---------------------------------------------------------------------------------------------------
def test_registry_lists_and_default() -> None:
    assert DEFAULT_BACKEND in BACKENDS
    assert set(BACKENDS) <= {"proxqp", "daqp", "osqp", "clarabel", "quadprog"}
    assert get_backend(None).name == DEFAULT_BACKEND
    assert get_backend(get_backend("daqp")) is get_backend("daqp")


def test_unknown_backend_lists_names() -> None:
    with pytest.raises(UnknownNameError) as err:
        get_backend("gurobi_but_misspelt")
    for name in ("proxqp", "daqp", "osqp", "clarabel", "quadprog"):
        assert name in str(err.value)


def test_missing_backend_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    real = importlib.util.find_spec
    monkeypatch.setattr(bk, "_BACKENDS", {})
    monkeypatch.setattr(bk.importlib.util, "find_spec",
                        lambda name, *a: None if name == "quadprog" else real(name, *a))
    with pytest.raises(BackendNotInstalledError, match=r"pip install taskqp\[quadprog\]"):
        get_backend("quadprog")
    assert "quadprog" not in available_backends()


@pytest.mark.parametrize("seed", range(8))
def test_all_backends_agree(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 10))
    p = random_qp(rng, n, int(rng.integers(0, 25)), int(rng.integers(0, max(1, n // 2))))
    results = {name: get_backend(name).solve(**p) for name in BACKENDS}
    ref = results["daqp"]
    for name, res in results.items():
        assert res.status == "optimal", (name, res.info)
        np.testing.assert_allclose(res.x, ref.x, atol=1e-6, err_msg=name)
        assert res.objective == pytest.approx(ref.objective, abs=1e-6)
        assert np.all(p["C"] @ res.x <= p["u"] + 1e-6)
        assert np.all(res.x <= p["ub"] + 1e-6) and np.all(res.x >= p["lb"] - 1e-6)


@pytest.mark.parametrize("name", BACKENDS)
def test_solve_once_equals_generic(name: str) -> None:
    rng = np.random.default_rng(11)
    for _ in range(4):
        p = random_qp(rng, 7, 20, 0)
        del p["A_eq"], p["b_eq"]
        once = get_backend(name).solve_once(**p)
        assert once.ok, once.info
        np.testing.assert_allclose(once.x, get_backend("daqp").solve(**p).x, atol=1e-6)
    with pytest.raises(InvalidInputError):
        get_backend(name).solve_once(np.eye(2), np.zeros(2), lb=[1.0, 0.0], ub=[0.0, 0.0])


@pytest.mark.parametrize("name", BACKENDS)
def test_workspace_equals_generic_over_changing_problems(name: str) -> None:
    """Same size, data changing every step, rows switched off (relaxed to ±inf) and back on."""
    rng = np.random.default_rng(42)
    n, m_in, m_eq = 7, 20, 1
    ws = get_backend(name).workspace(n, m_in, m_eq, box=True)
    base = random_qp(rng, n, m_in, m_eq)
    for step in range(25 if name in DIRECT else 6):
        p = {k: (None if v is None else v.copy()) for k, v in base.items()}
        p["H"] = p["H"] + 0.05 * step * np.eye(n)
        p["g"] = p["g"] + 0.3 * np.sin(step + np.arange(n))
        off = rng.random(m_in) < 0.3  # inactive rows at this step
        p["u"][off] = np.inf
        p["l"][off] = -np.inf
        ref = get_backend("daqp").solve(**p)
        res = ws.solve(**p)
        assert ref.status == res.status == "optimal", (step, res.info)
        np.testing.assert_allclose(res.x, ref.x, atol=1e-6, err_msg=f"{name} step {step}")
        base["C"] = base["C"] + 0.02 * rng.standard_normal(base["C"].shape)
        x_f = np.linalg.lstsq(base["A_eq"], base["b_eq"], rcond=None)[0]
        v = base["C"] @ x_f  # keep the data feasible at the equality point
        base["u"] = np.maximum(base["u"], v + 1e-3)
        base["l"] = np.minimum(base["l"], v - 1e-3)


@pytest.mark.parametrize("name", DIRECT)
def test_workspace_recovers_after_infeasible_step(name: str) -> None:
    rng = np.random.default_rng(7)
    n = 5
    p = random_qp(rng, n, 6, 0)
    ws = get_backend(name).workspace(n, 6, 0, box=True)
    assert ws.solve(**p).ok
    bad = dict(p)
    bad["C"] = p["C"].copy()
    bad["C"][0] = np.eye(n)[0]
    bad["l"] = p["l"].copy()
    bad["u"] = p["u"].copy()
    bad["l"][0], bad["u"][0] = 2.0, 3.0  # x_0 >= 2 against ub = 0.5
    bad["ub"] = 0.5 * np.ones(n)
    res = ws.solve(**bad)
    assert res.status == "infeasible"
    assert np.all(np.isfinite(res.x)) and np.allclose(res.x, 0.0)
    again = ws.solve(**p)
    assert again.ok
    np.testing.assert_allclose(again.x, get_backend("daqp").solve(**p).x, atol=1e-6)


def test_workspace_shape_errors() -> None:
    ws = get_backend("daqp").workspace(3, 2, 0)
    with pytest.raises(ShapeError):
        ws.solve(np.eye(4), np.zeros(4), np.zeros((2, 4)))
    with pytest.raises(ShapeError):
        ws.solve(np.eye(3), np.zeros(3), np.zeros((3, 3)))
    with pytest.raises(InvalidInputError):
        ws.solve(np.eye(3), np.zeros(3), np.zeros((2, 3)), u=[0.0, 0.0], l=[1.0, 0.0])


def test_generic_bad_input() -> None:
    be = get_backend("daqp")
    with pytest.raises(ShapeError):
        be.solve(np.eye(3), np.zeros(2))
    with pytest.raises(InvalidInputError):
        be.solve(np.eye(2), np.zeros(2), lb=[1.0, 0.0], ub=[0.0, 0.0])
    with pytest.raises(InvalidInputError):
        be.solve(np.eye(2), [np.nan, 0.0])


@pytest.mark.parametrize("name", BACKENDS)
def test_infeasible_never_nan(name: str) -> None:
    n = 3
    C = np.array([[1.0, 0.0, 0.0]])
    res = get_backend(name).solve(np.eye(n), np.ones(n), C, u=[np.inf], l=[2.0], lb=-np.ones(n),
                                  ub=np.ones(n))
    assert res.status == "infeasible"
    np.testing.assert_array_equal(res.x, np.zeros(n))


# ---------------------------------------------------------------------------------------------------
# weighted QP (one level)
# ---------------------------------------------------------------------------------------------------
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 14), n_terms=st.integers(1, 4),
       lam=st.sampled_from([1e-3, 0.05, 0.5]))
@HYP
def test_weighted_equals_closed_form(seed: int, n: int, n_terms: int, lam: float) -> None:
    rng = np.random.default_rng(seed)
    terms = []
    for _ in range(n_terms):
        m = int(rng.integers(1, 8))
        w = float(rng.uniform(0.1, 5.0)) if rng.random() < 0.5 else rng.uniform(0.1, 5.0, m)
        terms.append(LSQTerm(rng.standard_normal((m, n)), rng.standard_normal(m), w))
    N = lam**2 * np.eye(n)
    r = np.zeros(n)
    for t in terms:
        W = np.diag(np.broadcast_to(t.weight, (t.m,)))
        N += t.A.T @ W @ t.A
        r += t.A.T @ W @ t.b
    expected = np.linalg.solve(N, r)
    free = solve_weighted(terms, n, lam)
    assert free.info["path"] == "closed_form"
    np.testing.assert_allclose(free.x, expected, atol=1e-8 * (1 + np.abs(expected).max()))
    # the same problem through the QP solver, with constraints that do not bind
    big = 10.0 * (1.0 + np.abs(expected).max())
    G = rng.standard_normal((3, n))
    loose = LinearConstraints(G, -np.abs(G).sum(1) * big, np.abs(G).sum(1) * big, -big * np.ones(n),
                              big * np.ones(n))
    qp = solve_weighted(terms, n, lam, loose)
    # the unconstrained minimiser satisfies the loose rows: it is the QP's solution, no solver call
    assert qp.status == "optimal" and qp.info["path"] == "closed_form"
    solver = get_backend("daqp").solve(2 * N, -2 * r, G, loose.upper, loose.lower, loose.lb, loose.ub)
    np.testing.assert_allclose(solver.x, expected, atol=1e-6 * (1 + np.abs(expected).max()))
    assert qp.objective == pytest.approx(free.objective, rel=1e-6, abs=1e-6)
    np.testing.assert_allclose(qp.x, expected, atol=1e-6 * (1 + np.abs(expected).max()))


@pytest.mark.parametrize("seed", range(5))
def test_single_term_equals_dls(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n, m, lam = 7, 6, 0.1
    J = rng.standard_normal((m, n))
    xd = rng.standard_normal(m)
    dls = J.T @ np.linalg.solve(J @ J.T + lam**2 * np.eye(m), xd)
    np.testing.assert_allclose(solve_weighted([LSQTerm(J, xd)], n, lam).x, dls, atol=1e-10)


def test_weighted_workspace_and_binding_constraints() -> None:
    rng = np.random.default_rng(3)
    n = 7
    J = rng.standard_normal((6, n))
    c = LinearConstraints(rng.standard_normal((4, n)), -0.05, 0.05, -0.2 * np.ones(n), 0.2 * np.ones(n),
                          names=[f"c{i}" for i in range(4)])
    ws = get_backend("daqp").workspace(n, c.m, 0, True)
    for step in range(5):
        xd = 3.0 * rng.standard_normal(6)
        a = solve_weighted([LSQTerm(J, xd), LSQTerm(np.eye(n), np.zeros(n), 0.01)], n, 1e-3, c,
                           workspace=ws)
        b = solve_weighted([LSQTerm(J, xd), LSQTerm(np.eye(n), np.zeros(n), 0.01)], n, 1e-3, c,
                           backend="proxqp")
        assert a.ok and b.ok, step
        np.testing.assert_allclose(a.x, b.x, atol=1e-6)
        assert np.all(np.abs(c.G @ a.x) <= 0.05 + 1e-7) and np.all(np.abs(a.x) <= 0.2 + 1e-7)
    with pytest.raises(ShapeError):
        solve_weighted([LSQTerm(J, xd)], n, 1e-3, c, workspace=get_backend("daqp").workspace(n, 2, 0))


def test_weighted_infeasible_names_rows() -> None:
    n = 4
    c = LinearConstraints(np.array([[1.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]), [1.5, -0.1], [np.inf, 0.1],
                          -0.5 * np.ones(n), 0.5 * np.ones(n), names=["sum01", "x2 band"],
                          bound_names=["q0", "q1", "q2", "q3"])
    res = solve_weighted([LSQTerm(np.eye(n), np.ones(n))], n, 1e-3, c)
    assert res.status == "infeasible"
    assert set(res.info["rows"]) == {"sum01", "q0", "q1"}
    np.testing.assert_array_equal(res.x, np.zeros(n))
    assert np.all(np.isfinite(res.info["least_violating"]))


def test_linear_constraints_stack_and_validation() -> None:
    a = LinearConstraints(np.ones((1, 3)), [-1.0], [1.0], [-1, -1, -1], [1, 1, 1], names=["a"])
    b = LinearConstraints(np.eye(3)[:2], None, [0.5, 0.5], [-2, -0.5, -2], [0.3, 2, 2], names=["b0", "b1"])
    s = LinearConstraints.stack([a, None, b])
    assert s.names == ["a", "b0", "b1"] and s.m == 3
    np.testing.assert_array_equal(s.lb, [-1, -0.5, -1])
    np.testing.assert_array_equal(s.ub, [0.3, 1, 1])
    assert LinearConstraints.stack([], n=3).is_empty
    with pytest.raises(InvalidInputError, match="b0"):
        LinearConstraints(np.eye(3)[:2], [1.0, 0.0], [0.0, 0.0], names=["b0", "b1"])
    with pytest.raises(InvalidInputError):
        LinearConstraints(np.eye(2), lb=[0.0, 1.0], ub=[0.0, 0.0])
    with pytest.raises(ShapeError):
        LinearConstraints(np.eye(2), [0.0, 0.0, 0.0])
    with pytest.raises(ShapeError):
        LinearConstraints.stack([a, LinearConstraints.empty(4)])


def test_lsq_term_validation() -> None:
    with pytest.raises(ShapeError):
        LSQTerm(np.zeros((2, 3)), np.zeros(3))
    with pytest.raises(ShapeError):
        LSQTerm(np.zeros((2, 3)), np.zeros(2), np.ones(3))
    with pytest.raises(InvalidInputError):
        LSQTerm(np.zeros((2, 3)), np.zeros(2), -1.0)
    with pytest.raises(ShapeError):
        solve_weighted([LSQTerm(np.zeros((2, 3)), np.zeros(2))], 4, 0.1)
    with pytest.raises(InvalidInputError):
        solve_weighted([LSQTerm(np.zeros((2, 3)), np.zeros(2))], 3, -0.1)


# ---------------------------------------------------------------------------------------------------
# hierarchy
# ---------------------------------------------------------------------------------------------------
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 9), n_levels=st.integers(1, 4),
       lam=st.sampled_from([0.0, 1e-7]))
@HYP
def test_hierarchy_equals_min_norm_lexicographic(seed: int, n: int, n_levels: int, lam: float) -> None:
    rng = np.random.default_rng(seed)
    levels, smin = random_levels(rng, n, n_levels)
    assume(smin > 1e-2)
    ref = lexicographic_min_norm(levels, n)
    res = solve_hierarchy(as_levels(levels), n, damping=lam)
    assert res.status == "optimal"
    assert all(p == "closed_form" for p in res.info["paths"] if p != "fixed")
    np.testing.assert_allclose(res.x, ref, atol=1e-6 * (1.0 + np.abs(ref).max()))


@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 9), n_levels=st.integers(1, 4),
       lam=st.sampled_from([1e-3, 1e-2, 0.3]))
@HYP
def test_hierarchy_qp_path_equals_closed_form(seed: int, n: int, n_levels: int, lam: float) -> None:
    """Non-binding hard constraints force the QP path: the answer must not change."""
    rng = np.random.default_rng(seed)
    levels, smin = random_levels(rng, n, n_levels)
    assume(smin > 1e-2)
    closed = solve_hierarchy(as_levels(levels), n, damping=lam)
    big = 1e3 * (1.0 + np.abs(closed.x).max())
    hard = LinearConstraints(rng.standard_normal((2, n)), -big * n, big * n, -big * np.ones(n),
                             big * np.ones(n))
    qp = solve_hierarchy(as_levels(levels), n, damping=lam, hard=hard)
    assert qp.status == "optimal"
    assert all(p == "qp" for p in qp.info["paths"] if p != "fixed")
    np.testing.assert_allclose(qp.x, closed.x, atol=1e-6 * (1.0 + np.abs(closed.x).max()))
    np.testing.assert_allclose(qp.residuals, closed.residuals, atol=1e-6 * (1.0 + max(closed.residuals)))


def test_hierarchy_exact_two_task_solution() -> None:
    """Two full-rank tasks with n ≥ m1 + m2: both are met exactly, minimum norm (the EX solution)."""
    rng = np.random.default_rng(0)
    n = 7
    J1, J2 = rng.standard_normal((3, n)), rng.standard_normal((2, n))
    x1, x2 = rng.standard_normal(3), rng.standard_normal(2)
    J1p = np.linalg.pinv(J1)
    N1 = np.eye(n) - J1p @ J1
    ex = J1p @ x1 + np.linalg.pinv(J2 @ N1) @ (x2 - J2 @ J1p @ x1)
    res = solve_hierarchy([Level([LSQTerm(J1, x1)]), Level([LSQTerm(J2, x2)])], n, damping=0.0)
    np.testing.assert_allclose(res.x, ex, atol=1e-10)
    assert max(res.residuals) < 1e-10


@pytest.mark.parametrize("seed", range(10))
@pytest.mark.parametrize("with_hard", [False, True])
def test_high_level_inequality_never_violated(seed: int, with_hard: bool) -> None:
    rng = np.random.default_rng(seed)
    n = 7
    x_f = rng.uniform(-0.2, 0.2, n)
    G0 = rng.standard_normal((5, n))
    u0 = G0 @ x_f + rng.uniform(0.0, 0.2, 5)
    level0 = Level(inequalities=LinearConstraints(G0, None, u0, names=[f"avoid{i}" for i in range(5)]))
    J, xd = rng.standard_normal((6, n)), 5.0 * rng.standard_normal(6)  # pushes against the rows
    level1 = Level([LSQTerm(J, xd)])
    level2 = Level([LSQTerm(np.eye(n), -rng.standard_normal(n))])
    hard = LinearConstraints.empty(n) if not with_hard else LinearConstraints(
        np.zeros((0, n)), lb=-np.ones(n), ub=np.ones(n))
    res = solve_hierarchy([level0, level1, level2], n, damping=1e-3, hard=hard)
    assert res.status == "optimal"
    # level 0 alone trades a violation of order λ² against λ²‖x‖² (its rows are soft at that level);
    # the lower levels never add to it
    alone = solve_hierarchy([level0], n, damping=1e-3, hard=hard)
    assert alone.violations[0] < 1e-5
    assert np.all(G0 @ res.x <= np.maximum(u0, G0 @ alone.x) + 1e-9)
    assert res.violations[0] <= alone.violations[0] + 1e-9
    # level 1 is exactly the weighted QP with the level-0 rows as constraints
    cons = LinearConstraints(G0, None, u0, hard.lb, hard.ub)
    two = solve_hierarchy([level0, level1], n, damping=1e-3, hard=hard)
    wqp = solve_weighted([LSQTerm(J, xd)], n, 1e-3, cons)
    np.testing.assert_allclose(two.x, wqp.x, atol=1e-6)
    assert res.residuals[1] == pytest.approx(two.residuals[1], abs=1e-6)


@pytest.mark.parametrize("seed", range(10))
def test_infeasible_lower_level_does_not_disturb_higher(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 6
    A0, b0 = rng.standard_normal((3, n)), rng.standard_normal(3)
    top = Level([LSQTerm(A0, b0)])
    # the lower level wants A0[0] x >= b0[0] + 1 and A0[1] x = b0[1] - 2: both contradict the top level
    bad_ineq = Level(inequalities=LinearConstraints(A0[:1], [b0[0] + 1.0], None, names=["impossible"]))
    bad_eq = Level([LSQTerm(A0[1:2], [b0[1] - 2.0], 10.0)])
    tail = Level([LSQTerm(rng.standard_normal((4, n)), rng.standard_normal(4))])
    hard = LinearConstraints(np.zeros((0, n)), lb=-10 * np.ones(n), ub=10 * np.ones(n))
    for h in (None, hard):
        alone = solve_hierarchy([top], n, damping=1e-4, hard=h)
        full = solve_hierarchy([top, bad_ineq, bad_eq, tail], n, damping=1e-4, hard=h)
        assert full.status == "optimal"
        assert full.residuals[0] == pytest.approx(alone.residuals[0], abs=1e-8)
        np.testing.assert_allclose(A0 @ full.x, A0 @ alone.x, atol=1e-7)
        assert full.violations[1] == pytest.approx(1.0, abs=1e-6)  # the impossible row took the slack
        assert full.active[1] == ["impossible"]


def test_lower_level_inequality_slack_is_kept_by_even_lower_levels() -> None:
    """A soft level that cannot be met keeps its optimal violation; lower levels cannot worsen it."""
    n = 3
    hard = LinearConstraints(np.zeros((0, n)), lb=-np.ones(n), ub=np.ones(n))
    want = Level(inequalities=LinearConstraints(np.array([[1.0, 1.0, 1.0]]), [5.0], None, names=["far"]))
    pull = Level([LSQTerm(np.eye(n), -np.ones(n))])
    res = solve_hierarchy([want, pull], n, damping=1e-6, hard=hard)
    np.testing.assert_allclose(res.x, np.ones(n), atol=1e-6)  # as close to the row as the box allows
    assert res.violations[0] == pytest.approx(2.0, abs=1e-5)


def test_hard_infeasible_reports_rows_and_zero_fallback() -> None:
    n = 4
    hard = LinearConstraints(np.array([[1.0, 0.0, 0.0, 0.0]]), [1.0], None, -0.5 * np.ones(n),
                             0.5 * np.ones(n), names=["collision"], bound_names=["q0", "q1", "q2", "q3"])
    levels = [Level([LSQTerm(np.eye(2, n), np.ones(2))])]
    res = solve_hierarchy(levels, n, damping=1e-3, hard=hard)
    assert res.status == "infeasible"
    assert res.failed_level == HARD_LEVEL
    assert set(res.failed_rows) == {"collision", "q0"}
    np.testing.assert_array_equal(res.x, np.zeros(n))
    assert res.problem is not None and res.problem.H.shape[0] == n
    with pytest.raises(InfeasibleError) as err:
        res.raise_for_status()
    assert err.value.rows == res.failed_rows and err.value.level == HARD_LEVEL


def test_hierarchy_only_hard_constraints_and_rank_zero_levels() -> None:
    n = 3
    hard = LinearConstraints(np.array([[1.0, 1.0, 0.0]]), [1.0], None)
    res = solve_hierarchy([], n, damping=1e-3, hard=hard)
    np.testing.assert_allclose(res.x, [0.5, 0.5, 0.0], atol=1e-6)
    # a full-rank first level fixes x; later levels are "fixed" and only reported
    A = np.eye(n)
    res = solve_hierarchy([Level([LSQTerm(A, [1.0, 2.0, 3.0])]), Level([LSQTerm(A, np.zeros(n))])], n,
                          damping=0.0)
    np.testing.assert_allclose(res.x, [1.0, 2.0, 3.0], atol=1e-12)
    assert res.info["paths"][1] == "fixed" and res.residuals[1] == pytest.approx(np.sqrt(14.0))


def test_hierarchy_cache_reuses_workspaces() -> None:
    rng = np.random.default_rng(5)
    n = 7
    cache = bk.WorkspaceCache("daqp")
    hard = LinearConstraints(np.zeros((0, n)), lb=-0.3 * np.ones(n), ub=0.3 * np.ones(n))
    for _ in range(5):
        levels = [Level([LSQTerm(rng.standard_normal((3, n)), rng.standard_normal(3))]),
                  Level([LSQTerm(np.eye(n), np.zeros(n))])]
        a = solve_hierarchy(levels, n, 1e-3, hard, cache=cache)
        b = solve_hierarchy(levels, n, 1e-3, hard, backend="clarabel")
        np.testing.assert_allclose(a.x, b.x, atol=1e-6)
    assert len(cache._slots) == 2


def test_hierarchy_bad_input() -> None:
    with pytest.raises(ShapeError):
        solve_hierarchy([Level([LSQTerm(np.eye(3), np.zeros(3))])], 4)
    with pytest.raises(ShapeError):
        solve_hierarchy([], 3, hard=LinearConstraints.empty(4))
    with pytest.raises(InvalidInputError):
        solve_hierarchy([], 3, damping=float("nan"))
    with pytest.raises(UnknownNameError):
        solve_hierarchy([], 3, hard=LinearConstraints(np.ones((1, 3)), [0.0], [1.0]), backend="nope")


@pytest.mark.parametrize("lam", [0.0, 1e-6, 1e-5])
def test_hierarchy_tiny_damping_with_constraints_stays_optimal(lam: float) -> None:
    """A nearly singular level Hessian at tiny damping must not be reported as infeasible."""
    rng = np.random.default_rng(0)
    n, m = 7, 20
    J = rng.standard_normal((6, n))
    hard = LinearConstraints(rng.standard_normal((m, n)), None, rng.uniform(0.1, 1.0, m), -0.5 * np.ones(n),
                             0.5 * np.ones(n))
    levels = [Level([LSQTerm(J, 3.0 * rng.standard_normal(6))]), Level([LSQTerm(np.eye(n), np.zeros(n))])]
    ref = solve_hierarchy(levels, n, 1e-4, hard, backend="clarabel")
    for name in DIRECT:
        res = solve_hierarchy(levels, n, lam, hard, backend=name)
        assert res.status == "optimal", (name, res.info)
        np.testing.assert_allclose(res.x, ref.x, atol=1e-5)


def textbook_lexicographic(levels: list[dict], n: int, lam: float, lb: np.ndarray, ub: np.ndarray,
                           backend: str) -> np.ndarray:
    """Independent reference for hierarchies with inequalities: each level a QP in (x, s) with the
    higher equality rows passed to the solver as equality constraints (needs full-row-rank levels)."""
    eqA: list[np.ndarray] = []
    eqb: list[np.ndarray] = []
    prevG: list[np.ndarray] = []
    prevlo: list[np.ndarray] = []
    prevhi: list[np.ndarray] = []
    x = np.zeros(n)
    for lv in levels:
        A, b, G, lo, hi = lv["A"], lv["b"], lv["G"], lv["lo"], lv["hi"]
        ns = G.shape[0]
        nv = n + ns
        H = np.zeros((nv, nv))
        H[:n, :n] = 2.0 * (A.T @ A + lam**2 * np.eye(n))
        H[n:, n:] = 2.0 * np.eye(ns)
        g = np.concatenate([-2.0 * A.T @ b, np.zeros(ns)])
        rows = [np.hstack([Gj, np.zeros((Gj.shape[0], ns))]) for Gj in prevG]
        rows.append(np.hstack([G, -np.eye(ns)]))
        C = np.vstack(rows)
        l = np.concatenate([*prevlo, lo])
        u = np.concatenate([*prevhi, hi])
        A_eq = np.hstack([np.vstack(eqA), np.zeros((sum(a.shape[0] for a in eqA), ns))]) if eqA else None
        b_eq = np.concatenate(eqb) if eqA else None
        for name in (backend, "daqp"):  # quadprog gives up on degenerate active sets (> n active rows)
            res = get_backend(name).solve(H, g, C, u, l, np.concatenate([lb, np.full(ns, -np.inf)]),
                                          np.concatenate([ub, np.full(ns, np.inf)]), A_eq, b_eq)
            if res.ok:
                break
        assert res.ok, res.info
        x = res.x[:n]
        if A.shape[0]:
            eqA.append(A)
            eqb.append(A @ x)
        v = G @ x
        prevG.append(G)
        prevlo.append(np.minimum(lo, v - 1e-9))  # 1e-9 margin: degenerate active sets upset quadprog
        prevhi.append(np.maximum(hi, v + 1e-9))
    return x


@pytest.mark.parametrize("seed", range(15))
def test_hierarchy_with_inequalities_matches_textbook_qp(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 9))
    budget = n - 1  # total equality rows stay below n: the textbook equality constraints keep full rank
    levels = []
    for _ in range(int(rng.integers(2, 4))):
        m = int(rng.integers(0, min(3, budget) + 1))
        budget -= m
        ns = int(rng.integers(0, 4))
        G = rng.standard_normal((ns, n))
        mid = G @ rng.uniform(-0.3, 0.3, n) + rng.normal(0.0, 0.5, ns)  # some rows unreachable
        levels.append({"A": rng.standard_normal((m, n)), "b": 2.0 * rng.standard_normal(m), "G": G,
                       "lo": mid - rng.uniform(0.0, 0.2, ns), "hi": mid + rng.uniform(0.0, 0.2, ns)})
    lb, ub = -np.ones(n), np.ones(n)
    lam = 1e-2
    ref = textbook_lexicographic(levels, n, lam, lb, ub, EXACT)
    ours = solve_hierarchy(
        [Level([LSQTerm(lv["A"], lv["b"])], LinearConstraints(lv["G"], lv["lo"], lv["hi"])) for lv in levels],
        n, lam, LinearConstraints(np.zeros((0, n)), lb=lb, ub=ub))
    assert ours.status == "optimal"
    np.testing.assert_allclose(ours.x, ref, atol=1e-5)
