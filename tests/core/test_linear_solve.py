"""The linear solves of the strain solver (strain_morph/core/linear_solve.py)."""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from strain_morph.core.linear_solve import factor_cost


def test_factor_cost_of_a_dense_matrix():
    """A dense n x n LU takes sum_j 2 (n-1-j)^2 + (n-1-j) flops, a solve with it 2 n (n+1)."""
    n = 30
    A = np.eye(n) * n + np.ones((n, n))
    lu = spla.splu(sp.csc_matrix(A), permc_spec="NATURAL", diag_pivot_thresh=0.0)
    j = np.arange(n)
    expected = float(np.sum(2 * (n - 1 - j) ** 2 + (n - 1 - j))) / (2 * n * (n + 1))
    assert factor_cost(lu) == pytest.approx(expected, rel=1e-12)
