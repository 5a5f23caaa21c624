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


def _factor_entries(factor):
    from cvxopt import cholmod
    return len(cholmod.getfactor(factor._backend._factors[factor._key]).V)


def test_an_order_given_is_weighed_against_minimum_degree():
    """On a thick box of tets (10^3 cells) geometric nested dissection fills less than
    CHOLMOD's minimum degree and is kept; a random order fills far more and is not used: the
    factor is then minimum degree's, entry for entry as without an order."""
    from strain_morph.core.nested_dissection import nested_dissection
    P, T = box_tets((10, 10, 10), (1.0, 1.0, 1.0))
    n = len(P)
    rows, cols = np.repeat(T, 4, axis=1).ravel(), np.tile(T, (1, 4)).ravel()
    A = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    K = sp.kron(sp.diags(np.asarray(A.sum(axis=1)).ravel() + 1.0) - A, sp.eye(3)).tocsc()
    vertices = nested_dissection(P, T)
    orders = {"own": None, "nested": (3 * vertices[:, None] + np.arange(3)).ravel(),
              "random": np.random.default_rng(4).permutation(3 * n)}
    b = np.random.default_rng(3).standard_normal(3 * n)
    entries = {}
    for name, order in orders.items():
        factor = cholesky.SparseCholesky(K, order).factor(K)
        np.testing.assert_allclose(K @ factor.solve(b), b, atol=1e-10 * np.abs(b).max())
        entries[name] = _factor_entries(factor)
    assert entries["nested"] < 0.9 * entries["own"]
    assert entries["random"] == entries["own"]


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
    free = len(analysis._backend._free)
    del f1
    gc.collect()
    assert len(analysis._backend._free) == free + 1
    f3 = analysis.factor(K1)
    assert len(analysis._backend._free) == free
    np.testing.assert_allclose(K1 @ f3.solve(b), b, atol=1e-10 * np.abs(b).max())
    np.testing.assert_allclose(K2 @ f2.solve(b), b, atol=1e-10 * np.abs(b).max())


def test_a_matrix_that_is_not_positive_definite_is_refused():
    K = grid_laplacian(6).tolil()
    K[40, 40] = -5.0  # one negative pivot: symmetric, indefinite
    K = K.tocsc()
    with pytest.raises(cholesky.NotPositiveDefinite):
        factor = cholesky.SparseCholesky(K).factor(K)
        factor.solve(np.ones(K.shape[0]))


def test_the_strain_solver_takes_the_same_steps_with_cholesky_as_with_lu(monkeypatch):
    """A twisted bar solved with CHOLMOD factors and with SuperLU's: the same iterations and
    the same positions to rounding, also where an exact Hessian on the way is indefinite and
    refused for the projected one (CHOLMOD finds no factor, the LU a negative pivot)."""
    from strain_morph.core import linear_solve
    P, T = box_tets((12, 3, 3), (6.0, 1.0, 1.0))
    T = orient_tets(P, T)
    fixed = [0, 1, 2, 3 * 12 + 1, 3 * 12 + 2, 3 * 13 + 2]  # a corner, the far end, a side
    target = 0.5 * green_strain(P, T, twist(P, 1.5))
    real, refused = linear_solve.LinearSolver.solve, []

    def spy(self, K, rhs, F, definite=False):
        try:
            return real(self, K, rhs, F, definite)
        except cholesky.NotPositiveDefinite:
            refused.append(self._cholesky is not False)
            raise

    monkeypatch.setattr(linear_solve.LinearSolver, "solve", spy)
    with_cholesky = StrainSolver(P, T, fixed, cholesky=True)
    with_lu = StrainSolver(P, T, fixed, cholesky=False)
    X_c, info_c = with_cholesky.solve(target, P)
    X_l, info_l = with_lu.solve(target, P)
    assert refused.count(True) == refused.count(False) >= 1
    assert info_c.converged and info_l.converged
    assert info_c.iterations == info_l.iterations > 1
    assert isinstance(with_cholesky.linear.lu, cholesky._Factor)
    assert isinstance(with_lu.linear.lu, OrderedLU)
    assert np.abs(X_c - X_l).max() <= 1e-10 * np.ptp(P)


def test_an_indefinite_newton_matrix_is_solved_by_lu():
    """Far from a minimum the exact Hessian can be indefinite: it has no Cholesky factor, and
    the linear solve falls back to an LU of the same matrix; asked for a positive definite
    one (a Newton step with another matrix still to try) it refuses instead, with CHOLMOD (the
    factors at hand kept) and with SuperLU alone (a negative pivot)."""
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
    held = s.linear.lu
    with pytest.raises(cholesky.NotPositiveDefinite):  # asked for a definite one: no LU
        s.linear.solve(K, phi, F, definite=True)
    assert s.linear.lu is held
    lu_only = StrainSolver(P, T, fixed, cholesky=False).linear
    with pytest.raises(cholesky.NotPositiveDefinite):  # a negative pivot of its LU
        lu_only.solve(K, phi, F, definite=True)
    x, _ = lu_only.solve(K, phi, F)
    np.testing.assert_allclose(K @ x, phi, rtol=0, atol=1e-10 * np.abs(phi).max())
    x, _ = s.linear.solve(K, phi, F)
    assert isinstance(s.linear.lu, OrderedLU)
    np.testing.assert_allclose(K @ x, phi, rtol=0, atol=1e-10 * np.abs(phi).max())


def _bar_solver(max_flops):
    from strain_morph.core.linear_solve import LinearSolver
    from test_linear_solve import _block_system
    K, P, T = _block_system((40, 6, 6))
    solver = LinearSolver(T, np.ones(len(T)), len(P), np.zeros(0, np.int64), reuse=True,
                          krylov_max=40, krylov_rtol=1e-3, gmres_rtol=1e-10,
                          factor_dtype=np.float32, krylov_restarts=2, refresh=20,
                          direct_ratio=1e9, points=P, cholesky_max_flops=max_flops)
    return solver, K, np.broadcast_to(np.eye(3), (len(T), 3, 3)).copy()


def test_long_factorizations_are_made_in_a_child_process_with_the_same_answer():
    """CHOLMOD holds Python's lock while it factors: a system whose Cholesky factorization
    would take more than ``cholesky_max_flops`` is factored in a child process; the answer
    is the same as in this process."""
    from strain_morph.core.cholesky_child import CholeskyProcess
    b = np.random.default_rng(0).normal(size=3 * 41 * 7 * 7)
    answers = {}
    for max_flops, backend in [(1.0, CholeskyProcess), (np.inf, cholesky._InProcess)]:
        solver, K, F = _bar_solver(max_flops)
        for _ in range(2):  # the first factorization chooses; the second is CHOLMOD's
            x, _ = solver.solve(K, b, F)
            K = K.copy()
        assert isinstance(solver.lu, cholesky._Factor) and isinstance(solver.lu._backend, backend)
        np.testing.assert_allclose(K @ x, b, atol=1e-10 * np.linalg.norm(b))
        answers[backend] = x
    np.testing.assert_allclose(*answers.values(), rtol=0, atol=1e-12 * np.abs(b).max())


def test_a_factorization_in_a_child_process_leaves_the_lock_free():
    """While the child factors, a thread of this process keeps running: its longest wait is a
    small part of the factorization (in this process, cvxopt holds the lock and the thread
    waits for the whole factorization)."""
    import threading
    import time
    from test_linear_solve import _block_system
    K, P, T = _block_system((40, 16, 16))
    for child in (True, False):
        analysis = cholesky.SparseCholesky(K, child=child)
        analysis.factor(K)  # warm: the child's first factorization is not what is measured
        backend, values = analysis._backend, K.data[analysis._source]
        wait, stop = [0.0, None], threading.Event()

        def count():
            while not stop.is_set():
                now = time.perf_counter()
                if wait[1] is not None:
                    wait[0] = max(wait[0], now - wait[1])
                wait[1] = now

        thread = threading.Thread(target=count)
        thread.start()
        try:
            time.sleep(0.01)
            wait[0] = 0.0
            start = time.perf_counter()
            backend.release(backend.factor(values))
            took, longest = time.perf_counter() - start, wait[0]
        finally:
            stop.set()
            thread.join()
        if child:
            assert longest < 0.5 * took
        else:
            assert longest > 0.8 * took


def test_a_child_process_that_is_gone_leaves_the_lu():
    """The child killed between factorizations: its factor fails with CholeskyFailed, and the
    linear solver solves with an LU instead."""
    solver, K, F = _bar_solver(1.0)
    b = np.random.default_rng(1).normal(size=K.shape[0])
    for _ in range(2):
        solver.solve(K, b, F)
        K = K.copy()
    backend = solver.lu._backend
    with pytest.raises(cholesky.CholeskyFailed):
        backend._proc.kill()
        backend._proc.wait()
        solver.lu.solve(b)
    x, _ = solver.solve(K, b, F)  # a new matrix: the factor the child no longer has fails
    assert isinstance(solver.lu, OrderedLU)
    np.testing.assert_allclose(K @ x, b, atol=1e-10 * np.linalg.norm(b))


def test_a_child_process_without_cvxopt_leaves_the_lu(monkeypatch):
    """A child whose interpreter cannot import cvxopt: ChildFailed, and the linear solver
    factors with LUs."""
    from strain_morph.core import cholesky_child
    monkeypatch.setattr(cholesky_child, "_CHILD_CODE",
                        cholesky_child._CHILD_CODE.replace("from cvxopt import", "from no_cvxopt import"))
    with pytest.raises(cholesky_child.ChildFailed):
        cholesky_child.CholeskyProcess(np.zeros(1), np.zeros(1), 1)
    solver, K, F = _bar_solver(1.0)
    b = np.random.default_rng(2).normal(size=K.shape[0])
    for _ in range(2):
        x, _ = solver.solve(K, b, F)
        K = K.copy()
    assert isinstance(solver.lu, OrderedLU) and solver._cholesky is False
    np.testing.assert_allclose(K @ x, b, atol=1e-10 * np.linalg.norm(b))
