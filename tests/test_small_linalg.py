"""The compiled small-matrix products and one-sided Jacobi SVD of the hierarchy's level blocks against numpy and
LAPACK: the same singular values, an exact factorisation, orthogonal right factors whose trailing rows span the
null space, and the same numerical rank at the hierarchy's tolerance, on random, rank-deficient and badly scaled
matrices."""

from __future__ import annotations

import numpy as np
import pytest

from taskqp.solvers._small_linalg import matmul, small_svd, tmatvec, weighted_gram


def _matrices() -> list[np.ndarray]:
    rng = np.random.default_rng(11)
    out = []
    for m, n in [(3, 7), (3, 4), (6, 7), (7, 7), (7, 1), (1, 7), (2, 3), (9, 4), (12, 14)]:
        out.append(rng.normal(size=(m, n)))
        low = rng.normal(size=(m, 1)) @ rng.normal(size=(1, n))  # rank 1
        out.append(low)
        scaled = rng.normal(size=(m, n)) * np.logspace(0, -9, n)  # columns from 1 to 1e-9
        out.append(scaled)
    out.append(np.zeros((3, 7)))
    near = rng.normal(size=(3, 7))
    near[2] = near[1] * (1.0 + 1e-13)  # two rows equal to 1e-13: rank 2 at the hierarchy's tolerance
    out.append(near)
    return out


@pytest.mark.parametrize("B", _matrices(), ids=lambda B: f"{B.shape[0]}x{B.shape[1]}")
def test_small_svd_matches_lapack(B: np.ndarray) -> None:
    m, n = B.shape
    k = min(m, n)
    U, s, Vh = np.empty((m, k)), np.empty(k), np.empty((n, n))
    small_svd(B, U, s, Vh)
    s_ref = np.linalg.svd(B, compute_uv=False)
    scale = max(1.0, s_ref[0])
    assert np.all(np.diff(s) <= 1e-15 * scale), "descending"
    assert np.allclose(s, s_ref, rtol=1e-12, atol=1e-14 * scale)
    assert np.allclose(Vh @ Vh.T, np.eye(n), atol=1e-13)
    assert np.allclose((U * s) @ Vh[:k], B, atol=1e-13 * scale)
    tol = 1e-9 * np.linalg.norm(B)
    rank = int(np.sum(s > tol))
    assert rank == int(np.sum(s_ref > tol))
    assert np.allclose(U[:, :rank].T @ U[:, :rank], np.eye(rank), atol=1e-12)
    if rank < n:  # the trailing rows of Vh span the numerical null space: |B v| at most the rank tolerance
        assert np.abs(B @ Vh[rank:].T).max() <= tol + 1e-12 * scale


def test_small_products_match_numpy() -> None:
    rng = np.random.default_rng(5)
    A, B, y, d = rng.normal(size=(3, 7)), rng.normal(size=(7, 4)), rng.normal(size=3), rng.uniform(0.1, 2.0, 3)
    # each on a leading block of its arguments: the first 2 columns of B, the first 2 rows of A
    assert np.allclose(matmul(A, B, 2), A @ B[:, :2], atol=1e-14)
    assert np.allclose(tmatvec(A, y, 2), A[:2].T @ y[:2], atol=1e-14)
    assert np.allclose(weighted_gram(A, d, 2, 0.5), A[:2].T @ np.diag(d[:2]) @ A[:2] + 0.5 * np.eye(7), atol=1e-14)
