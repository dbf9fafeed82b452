"""A solvable QP is solved: a hierarchy level the default backend (daqp) fails on is retried with more
regularization, then with the other installed backends, before "failed" is reported (``info["retried"]``).

Random 3-level hierarchies on n = 7 variables: inequality rows at the first two levels, a posture-like last
level, hard rows and bounds around a point inside them (so every problem is feasible). With the project's tight
daqp tolerance (primal_tol 1e-12) daqp reports about half of the second levels infeasible although they are not
(their slacks make them feasible by construction); the retries must leave no "failed", and the level residuals
must be lexicographically as low as those of the numpy oracle solved with clarabel.
"""

from __future__ import annotations

import numpy as np
from hqp_oracle import Level as OracleLevel
from hqp_oracle import solve_hierarchy as oracle_hierarchy

from taskqp.solvers.hqp import Level, solve_hierarchy
from taskqp.solvers.qp import LinearConstraints, LSQTerm

N = 7


def random_problem(seed: int) -> tuple[list[tuple[np.ndarray, np.ndarray, float, LinearConstraints | None]],
                                       LinearConstraints]:
    rng = np.random.default_rng(seed)
    x0 = rng.uniform(-0.5, 0.5, N)
    levels = []
    for k, (m, ns) in enumerate([(3, 3), (2, 3), (N, 0)]):
        A = rng.standard_normal((m, N)) if k < 2 else np.eye(N)
        b = 2.0 * rng.standard_normal(m)
        ineq = None
        if ns:
            G = rng.standard_normal((ns, N))
            mid = G @ rng.uniform(-1.0, 1.0, N)
            ineq = LinearConstraints(G, mid - rng.uniform(0.0, 0.3, ns), mid + rng.uniform(0.0, 0.3, ns))
        levels.append((A, b, 1.0 if k < 2 else 1e-2, ineq))
    Gh = rng.standard_normal((4, N))
    hard = LinearConstraints(Gh, Gh @ x0 - rng.uniform(0.0, 0.5, 4), Gh @ x0 + rng.uniform(0.0, 0.5, 4),
                             -np.ones(N), np.ones(N))
    return levels, hard


def test_random_three_level_hierarchies_are_never_failed() -> None:
    retried = 0
    for seed in range(280, 320):
        levels, hard = random_problem(seed)
        ours = solve_hierarchy([Level([LSQTerm(A, b, w)], c) for A, b, w, c in levels], N, 1e-3, hard)
        assert ours.status == "optimal", (seed, ours.info.get("retried"))
        tried = ours.info.get("retried", [])
        if tried:
            retried += 1
            assert tried[-1]["ok"] and all(not t["ok"] for t in tried[:-1])  # the ladder stops at the first success
        assert np.all(hard.violation(ours.x)[0] <= 1e-7) and np.all(np.abs(ours.x) <= 1.0 + 1e-9)
        ref = oracle_hierarchy([OracleLevel([LSQTerm(A, b, w)], c) for A, b, w, c in levels], N, 1e-3, hard,
                               backend="clarabel")
        assert ref.ok
        ours_lex = [v for pair in zip(ours.violations, ours.residuals, strict=True) for v in pair]
        ref_lex = [v for pair in zip(ref.violations, ref.residuals, strict=True) for v in pair]
        for a, b in zip(ours_lex, ref_lex, strict=True):  # level by level: slack first, then residual
            tol = 1e-4 * (1.0 + b)
            if a < b - tol:
                break
            assert a <= b + tol, (seed, ours_lex, ref_lex)
    assert retried >= 5  # the default backend did fail on some of them: the retries were exercised
