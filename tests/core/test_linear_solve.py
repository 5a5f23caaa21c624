"""The linear solves of the strain solver (strain_morph/core/linear_solve.py)."""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from strain_morph.core.linear_solve import OrderedLU, factor_cost


def test_factor_cost_of_a_dense_matrix():
    """A dense n x n LU takes sum_j 2 (n-1-j)^2 + (n-1-j) flops, a solve with it 2 n (n+1)."""
    n = 30
    A = np.eye(n) * n + np.ones((n, n))
    lu = spla.splu(sp.csc_matrix(A), permc_spec="NATURAL", diag_pivot_thresh=0.0)
    j = np.arange(n)
    expected = float(np.sum(2 * (n - 1 - j) ** 2 + (n - 1 - j))) / (2 * n * (n + 1))
    assert factor_cost(lu) == pytest.approx(expected, rel=1e-12)


def test_factors_reuse_the_first_ordering():
    """Later factorizations reuse the first one's fill-reducing ordering: the same fill, and
    solves as exact as with the ordering computed afresh."""
    rng = np.random.default_rng(3)
    n = 60
    A = sp.random(n, n, density=0.08, random_state=rng)
    pattern = (A + A.T + sp.eye(n)).tocsc()
    pattern.data[:] = 1.0

    def spd(seed):
        M = pattern.copy()
        M.data = np.random.default_rng(seed).uniform(0.1, 1.0, M.nnz)
        M = (M + M.T) * 0.5
        return (M + sp.diags(np.asarray(abs(M).sum(axis=1)).ravel() + 1.0)).tocsc()

    first, ordering = OrderedLU.first(spd(0))
    K = spd(1)
    assert np.array_equal(K.indices, spd(0).indices)  # one sparsity pattern, as in the solver
    again = OrderedLU.ordered(K, ordering)
    fresh, _ = OrderedLU.first(K)
    assert again.L.nnz + again.U.nnz == fresh.L.nnz + fresh.U.nnz
    b = rng.normal(size=n)
    np.testing.assert_allclose(K @ again.solve(b), b, atol=1e-12)
    np.testing.assert_allclose(again.solve(b), fresh.solve(b), atol=1e-12)
