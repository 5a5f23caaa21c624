"""Sparse Cholesky factors by CHOLMOD (strain_morph/core/cholesky.py)."""

import gc

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from strain_morph.core import cholesky
from strain_morph.core.linear_solve import OrderedLU
from strain_morph.core.meshes import box_tets, orient_tets, twist
from strain_morph.core.solver import StrainSolver
from strain_morph.core.strain import green_strain

pytestmark = pytest.mark.skipif(not cholesky.AVAILABLE, reason="cvxopt is not installed")


def grid_laplacian(k, shift=1.0):
    """The 7-point Laplacian of a k^3 grid plus shift I: symmetric positive definite (CSC)."""
    one = sp.diags([-np.ones(k - 1), 2 * np.ones(k), -np.ones(k - 1)], [-1, 0, 1])
    eye = sp.identity(k)
    L = (sp.kron(sp.kron(one, eye), eye) + sp.kron(sp.kron(eye, one), eye)
         + sp.kron(sp.kron(eye, eye), one))
    return (L + shift * sp.identity(k ** 3)).tocsc()


def test_factor_solves_like_a_direct_solve_for_one_and_several_right_hand_sides():
    K = grid_laplacian(9)
    rng = np.random.default_rng(1)
    b, B = rng.standard_normal(K.shape[0]), rng.standard_normal((K.shape[0], 3))
    factor = cholesky.SparseCholesky(K).factor(K)
    x = factor.solve(b)
    assert x.shape == b.shape
    np.testing.assert_allclose(x, spla.spsolve(K, b), rtol=0, atol=1e-12 * np.abs(x).max())
    X = factor.solve(B)
    assert X.shape == B.shape
    np.testing.assert_allclose(K @ X, B, rtol=0, atol=1e-12 * np.abs(B).max())


def test_factors_of_one_pattern_stay_apart_and_released_ones_are_reused():
    """CHOLMOD factors in place: two live factors of the same pattern each solve their own
    matrix, and a factor no longer referenced gives its storage to the next one."""
    K1 = grid_laplacian(7, shift=1.0)
    K2 = sp.csc_matrix((3.0 * K1.data + 0.5 * (K1.data > 0), K1.indices, K1.indptr), shape=K1.shape)
    analysis = cholesky.SparseCholesky(K1)
    b = np.arange(K1.shape[0], dtype=float)
    f1, f2 = analysis.factor(K1), analysis.factor(K2)
    np.testing.assert_allclose(K1 @ f1.solve(b), b, atol=1e-10 * np.abs(b).max())
    np.testing.assert_allclose(K2 @ f2.solve(b), b, atol=1e-10 * np.abs(b).max())
    free = len(analysis._free)
    del f1
    gc.collect()
    assert len(analysis._free) == free + 1
    f3 = analysis.factor(K1)
    assert len(analysis._free) == free
    np.testing.assert_allclose(K1 @ f3.solve(b), b, atol=1e-10 * np.abs(b).max())
    np.testing.assert_allclose(K2 @ f2.solve(b), b, atol=1e-10 * np.abs(b).max())


def test_a_matrix_that_is_not_positive_definite_is_refused():
    K = grid_laplacian(6).tolil()
    K[40, 40] = -5.0  # one negative pivot: symmetric, indefinite
    K = K.tocsc()
    with pytest.raises(cholesky.NotPositiveDefinite):
        factor = cholesky.SparseCholesky(K).factor(K)
        factor.solve(np.ones(K.shape[0]))


def test_the_strain_solver_takes_the_same_steps_with_cholesky_as_with_lu():
    """A twisted bar solved with CHOLMOD factors and with SuperLU's: the same iterations and
    the same positions to rounding."""
    P, T = box_tets((12, 3, 3), (6.0, 1.0, 1.0))
    T = orient_tets(P, T)
    fixed = [0, 1, 2, 3 * 12 + 1, 3 * 12 + 2, 3 * 13 + 2]  # a corner, the far end, a side
    target = 0.5 * green_strain(P, T, twist(P, 1.5))
    with_cholesky = StrainSolver(P, T, fixed, cholesky=True)
    with_lu = StrainSolver(P, T, fixed, cholesky=False)
    X_c, info_c = with_cholesky.solve(target, P)
    X_l, info_l = with_lu.solve(target, P)
    assert info_c.converged and info_l.converged
    assert info_c.iterations == info_l.iterations > 1
    assert isinstance(with_cholesky.linear.lu, cholesky._Factor)
    assert isinstance(with_lu.linear.lu, OrderedLU)
    assert np.abs(X_c - X_l).max() <= 1e-10 * np.ptp(P)


def test_an_indefinite_newton_matrix_is_solved_by_lu():
    """Far from a minimum the exact Hessian can be indefinite: it has no Cholesky factor, and
    the linear solve falls back to an LU of the same matrix."""
    P, T = box_tets((6, 2, 2), (3.0, 1.0, 1.0))
    T = orient_tets(P, T)
    fixed = [0, 1, 2, 3 * 6 + 1, 3 * 6 + 2, 3 * 7 + 2]
    s = StrainSolver(P, T, fixed)
    X = twist(P, 1.0)
    F, r, _ = s.energy_terms(X, np.zeros((len(T), 6)))
    phi, K = s.linearize(F, r, "projected")
    for _ in range(2):  # the first factorization chooses the ordering; the second is CHOLMOD's
        s.linear.solve(K, phi, F)
        K = K.copy()
    assert isinstance(s.linear.lu, cholesky._Factor)
    free = np.setdiff1d(np.arange(K.shape[0]), fixed)
    shift = np.zeros(K.shape[0])
    shift[free[::7]] = 10.0 * np.abs(K.diagonal()).max()  # negative pivots, same pattern
    nnz = K.nnz
    K.setdiag(K.diagonal() - shift)  # the diagonal entries exist: the pattern is kept
    assert K.nnz == nnz
    with pytest.raises(cholesky.NotPositiveDefinite):
        cholesky.SparseCholesky(K).factor(K).solve(phi)
    x, _ = s.linear.solve(K, phi, F)
    assert isinstance(s.linear.lu, OrderedLU)
    np.testing.assert_allclose(K @ x, phi, rtol=0, atol=1e-10 * np.abs(phi).max())


@pytest.mark.parametrize("max_flops, kind", [(1.0, OrderedLU), (np.inf, cholesky._Factor)])
def test_only_factorizations_that_hold_the_interpreter_briefly_are_cholmods(max_flops, kind):
    """CHOLMOD holds Python's lock while it factors: a system whose Cholesky factorization
    would take more than ``cholesky_max_flops`` keeps SuperLU's LU. Either way it is solved."""
    from strain_morph.core.linear_solve import LinearSolver
    from test_linear_solve import _block_system
    K, P, T = _block_system((40, 6, 6))
    n = len(P)
    solver = LinearSolver(T, np.ones(len(T)), n, np.zeros(0, np.int64), reuse=True,
                          krylov_max=40, krylov_rtol=1e-3, gmres_rtol=1e-10,
                          factor_dtype=np.float32, krylov_restarts=2, refresh=20,
                          direct_ratio=1e9, points=P, cholesky_max_flops=max_flops)
    F = np.broadcast_to(np.eye(3), (len(T), 3, 3)).copy()
    b = np.random.default_rng(0).normal(size=K.shape[0])
    for _ in range(2):  # the first factorization chooses; the second is CHOLMOD's or an LU
        x, _ = solver.solve(K, b, F)
        K = K.copy()
    assert isinstance(solver.lu, kind)
    np.testing.assert_allclose(K @ x, b, atol=1e-10 * np.linalg.norm(b))
