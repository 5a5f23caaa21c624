"""The linear solves of the strain solver (strain_morph/core/linear_solve.py)."""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from strain_morph.core.linear_solve import OrderedLU, factor_cost, factor_cost_bound


def test_factor_cost_of_a_dense_matrix():
    """A dense n x n LU takes sum_j 2 (n-1-j)^2 + (n-1-j) flops, a solve with it 2 n (n+1)."""
    n = 30
    A = np.eye(n) * n + np.ones((n, n))
    lu = spla.splu(sp.csc_matrix(A), permc_spec="NATURAL", diag_pivot_thresh=0.0)
    j = np.arange(n)
    expected = float(np.sum(2 * (n - 1 - j) ** 2 + (n - 1 - j))) / (2 * n * (n + 1))
    assert factor_cost(lu) == pytest.approx(expected, rel=1e-12)


def test_factor_cost_bound_from_the_entries_alone():
    """The bound from the entries SuperLU stores never exceeds the cost, also where relaxed
    supernodes store explicit zeros (a tridiagonal matrix in its natural order stores 288
    entries for 198); on a 3-D grid of tets it is within a factor of a few."""
    n = 50
    tri = sp.diags([-np.ones(n - 1), 3 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1]).tocsc()
    K, _, _ = _block_system((12, 6, 6))
    dense = sp.csc_matrix(np.eye(30) * 30 + np.ones((30, 30)))
    for A, spec in [(tri, "NATURAL"), (tri, "MMD_AT_PLUS_A"), (K.tocsc(), "MMD_AT_PLUS_A"),
                    (dense, "NATURAL")]:
        lu = OrderedLU._splu(A, spec)
        bound, cost = factor_cost_bound(lu, OrderedLU.RELAX), factor_cost(lu)
        assert 0.0 <= bound <= cost * (1 + 1e-12)
        if A is K:
            assert cost <= 5.0 * bound
    assert OrderedLU._splu(tri, "NATURAL").nnz == 288


def test_a_costly_first_factorization_decides_without_building_its_factors(monkeypatch):
    """On a thick box with a low ``direct_ratio`` the bound decides (the factors are reused):
    SuperLU's L and U are never built as matrices, which holds Python's lock; with a high
    one the exact cost is needed and measured."""
    from strain_morph.core import linear_solve
    from strain_morph.core.linear_solve import LinearSolver
    K, P, T = _block_system((40, 6, 6))
    built = []
    real = linear_solve.factor_cost
    monkeypatch.setattr(linear_solve, "factor_cost", lambda lu: built.append(1) or real(lu))
    F = np.broadcast_to(np.eye(3), (len(T), 3, 3)).copy()
    b = np.random.default_rng(0).normal(size=K.shape[0])
    for direct_ratio, exact in [(0.5, False), (1e9, True)]:
        built.clear()
        solver = LinearSolver(T, np.ones(len(T)), len(P), np.zeros(0, np.int64), reuse=True,
                              krylov_max=40, krylov_rtol=1e-3, gmres_rtol=1e-10,
                              factor_dtype=np.float32, krylov_restarts=2, refresh=20,
                              direct_ratio=direct_ratio, points=P, use_cholesky=False)
        x, _ = solver.solve(K, b, F)
        assert bool(built) == exact and solver.direct == (direct_ratio > 1.0)
        np.testing.assert_allclose(K @ x, b, atol=1e-6 * np.linalg.norm(b))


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


def _block_system(shape):
    """A box's 3x3-block SPD matrix (a vertex Laplacian times I3 plus I), its tets and points."""
    from strain_morph.core.meshes import box_tets
    P, T = box_tets(shape, (shape[0] / 6.0, 1.0, 1.0))
    n = len(P)
    rows, cols = np.repeat(T, 4, axis=1).ravel(), np.tile(T, (1, 4)).ravel()
    A = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    L = sp.diags(np.asarray(A.sum(axis=1)).ravel() + 1.0) - A
    return sp.kron(L, sp.eye(3)).tocsr(), P, T


@pytest.mark.parametrize("direct_ratio, use_cholesky, tried",
                         [(100.0, False, False), (0.5, False, True), (0.5, True, True)])
def test_nested_dissection_only_where_the_lu_is_costly(monkeypatch, direct_ratio, use_cholesky,
                                                       tried):
    """A thin bar's minimum-degree LU is cheap: it is factored afresh every time and nested
    dissection is not computed; where the LU costs more solves than ``direct_ratio`` it is
    tried: for SuperLU the ordering that fills least is kept, and CHOLMOD is given it to weigh
    against its own. Either way the system is solved."""
    from strain_morph.core import cholesky, linear_solve
    from strain_morph.core.linear_solve import LinearSolver
    if use_cholesky and not cholesky.AVAILABLE:
        pytest.skip("cvxopt is not installed")
    K, P, T = _block_system((40, 6, 6))
    assert K.shape[0] > 3000
    calls, given = [], []
    real = linear_solve.nested_dissection
    monkeypatch.setattr(linear_solve, "nested_dissection",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    real_cholesky = cholesky.SparseCholesky
    monkeypatch.setattr(cholesky, "SparseCholesky",
                        lambda K, order=None, **kw: given.append(order) or real_cholesky(K, order, **kw))
    solver = LinearSolver(T, np.ones(len(T)), len(P), np.zeros(0, np.int64), reuse=True,
                          krylov_max=40, krylov_rtol=1e-3, gmres_rtol=1e-10,
                          factor_dtype=np.float32, krylov_restarts=2, refresh=20,
                          direct_ratio=direct_ratio, points=P, use_cholesky=use_cholesky)
    b = np.random.default_rng(0).normal(size=K.shape[0])
    F = np.broadcast_to(np.eye(3), (len(T), 3, 3)).copy()
    x, _ = solver.solve(K, b, F)
    assert bool(calls) == tried and solver.direct == (direct_ratio > 1.0)
    np.testing.assert_allclose(K @ x, b, atol=1e-6 * np.linalg.norm(b))
    solver.factor_at(K * 1.5, F)  # a second factorization: CHOLMOD's, given the dissection
    if use_cholesky:
        (order,) = given
        assert sorted(order) == list(range(K.shape[0])) and not np.array_equal(order, np.arange(K.shape[0]))
    else:
        assert given == []
    x, _ = solver.solve(K * 1.5, b, F)
    np.testing.assert_allclose(1.5 * (K @ x), b, atol=1e-6 * np.linalg.norm(b))


def test_recycled_directions_cut_the_krylov_iterations_of_a_sequence():
    """A sequence of systems as along a morph's path: matrices K0 + s diag(w) that drift from
    the factored K0, and right-hand sides that shrink tenfold from one to the next (Newton
    steps) while their direction drifts a little. Restarted GMRES starts each from zero;
    GCROT(m, k) starts from the best combination of the directions it carried from the solves
    before and needs a fraction of the iterations. Both meet their tolerance; a side solve
    between saving and restoring the state leaves the carried directions as they were."""
    from strain_morph.core.linear_solve import LinearSolver
    K0, P, T = _block_system((40, 6, 6))
    n = K0.shape[0]
    rng = np.random.default_rng(1)
    w = sp.diags(rng.uniform(0.0, 1.0, n))
    b, c = rng.normal(size=n), rng.normal(size=n)
    F = np.broadcast_to(np.eye(3), (len(T), 3, 3)).copy()
    counts = {}
    for recycle in (0, 10):
        solver = LinearSolver(T, np.ones(len(T)), len(P), np.zeros(0, np.int64), reuse=True,
                              krylov_max=40, krylov_rtol=1e-3, gmres_rtol=1e-8,
                              factor_dtype=np.float64, krylov_restarts=2, refresh=0,
                              direct_ratio=0.5, points=P, use_cholesky=False,
                              krylov_recycle=recycle)
        solver.solve(K0, b, F)  # factors K0; the solves below reuse them
        assert solver.direct is False
        counts[recycle] = []
        for j in range(1, 7):
            K = (K0 + (0.5 + 0.02 * j) * w).tocsr()
            rhs = 0.1 ** j * (b + 0.01 * j * c)
            x, count = solver.solve(K, rhs, F)
            counts[recycle].append(count)
            assert np.linalg.norm(K @ x - rhs) <= 1e-7 * np.linalg.norm(rhs)
        if recycle:
            saved = solver.state()
            carried = [u.copy() for _, u in solver._recycled]
            solver.solve((K0 + 3.0 * sp.eye(n)).tocsr(), b, F)
            solver.restore(saved)
            assert len(solver._recycled) == len(carried) > 0
            for (_, u), v in zip(solver._recycled, carried):
                np.testing.assert_array_equal(u, v)
    assert sum(counts[10][1:]) <= 0.5 * sum(counts[0][1:]), counts
