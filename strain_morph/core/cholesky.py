"""Sparse Cholesky factorization K = L L^T of the symmetric positive definite matrices of one
sparsity pattern.

CHOLMOD's supernodal factorization (SuiteSparse, through cvxopt, whose wheels bundle it with
an optimised BLAS): its dense kernels factor the Newton matrices of a surface morph's tet mesh
about three times faster than SuperLU's LU of the same matrix, and solve with the factors two
to four times faster (half the entries: L alone). The fill-reducing ordering is found once per
pattern (:class:`SparseCholesky`), and each matrix of that pattern is then factored
numerically. Without cvxopt, :data:`AVAILABLE` is False and the callers use their LU.

A matrix that is not positive definite (the exact Hessian far from a minimum) has no
Cholesky factor: :meth:`SparseCholesky.factor` raises :class:`NotPositiveDefinite` and the
caller factors it otherwise. Every solve checks its normwise backward error, so a factor
CHOLMOD accepted on a matrix that is indefinite in all but name is never used silently.
"""

import weakref

import numpy as np
import scipy.sparse as sp

try:
    from cvxopt import cholmod as _cholmod
    from cvxopt import matrix as _matrix
    from cvxopt import spmatrix as _spmatrix
except ImportError:  # the engine works without it, with SuperLU alone
    _cholmod = None

__all__ = ["AVAILABLE", "NotPositiveDefinite", "SparseCholesky"]

#: Whether CHOLMOD can be used here.
AVAILABLE = _cholmod is not None

#: A solve is accepted when |K x - b| <= BACKWARD_ERROR (|K| |x| + |b|) (max norms); a
#: stable Cholesky solve gives about 1e-16.
BACKWARD_ERROR = 1e-10


class NotPositiveDefinite(ArithmeticError, RuntimeError):
    """The matrix has no Cholesky factor (or its factor does not solve it). A RuntimeError as
    well, as SuperLU's error for a singular matrix is: a solver that handles that one (a
    step it cannot take) handles this one too."""


class SparseCholesky:
    """The symbolic analysis of one sparsity pattern: ``factor(K)`` for each matrix of it.

    K : (n, n) sparse, symmetric, CSC (or CSR: the same arrays for a symmetric matrix); the
    matrices factored later have its pattern (the same ``indices`` and ``indptr``). Raises
    :class:`RuntimeError` when CHOLMOD is not available.
    """

    def __init__(self, K):
        if not AVAILABLE:
            raise RuntimeError("CHOLMOD (cvxopt) is not installed")
        K = sp.csc_matrix(K)
        n = K.shape[0]
        # the lower triangle's entries, as positions in K.data (the pattern is fixed), in
        # CHOLMOD's column-major order
        where = sp.csc_matrix((np.arange(1, K.nnz + 1, dtype=float), K.indices, K.indptr),
                              shape=K.shape)
        lower = sp.tril(where, format="csc")
        lower.sort_indices()
        self._source = lower.data.astype(np.int64) - 1
        cols = np.repeat(np.arange(n), np.diff(lower.indptr))
        _cholmod.options["supernodal"] = 2
        self._A = _spmatrix(_matrix(np.ones(len(self._source))), _matrix(lower.indices.astype(int)),
                            _matrix(cols.astype(int)), (n, n))
        # symbolic factors free for a numeric factorization: the first, and those of factors
        # no longer referenced (CHOLMOD factors in place, so a factor still in use keeps its own)
        self._free = [_cholmod.symbolic(self._A)]

    def factor(self, K):
        """The factor of K (CSC or CSR with the analysed pattern): an object whose ``solve(b)``
        ((n,) or (n, k) float) returns K^-1 b. Raises :class:`NotPositiveDefinite`."""
        self._A.V = _matrix(np.ascontiguousarray(K.data[self._source], float))
        F = self._free.pop() if self._free else _cholmod.symbolic(self._A)
        try:
            _cholmod.numeric(self._A, F)
        except ArithmeticError as e:
            self._free.append(F)
            raise NotPositiveDefinite(str(e)) from None
        factor = _Factor(F, K)
        weakref.finalize(factor, self._free.append, F)
        return factor


class _Factor:
    """One numeric Cholesky factor of K (see :meth:`SparseCholesky.factor`)."""

    def __init__(self, F, K):
        self._F, self._K = F, K
        # a bound on the max norm of K: its largest entry times its longest row
        self._norm = (float(np.abs(K.data).max(initial=0.0))
                      * float(np.diff(K.indptr).max(initial=0)))

    def solve(self, b):
        b = np.asarray(b, float)
        X = _matrix(np.array(b, float, order="F", copy=True))
        try:
            _cholmod.solve(self._F, X)
        except ArithmeticError as e:
            raise NotPositiveDefinite(str(e)) from None
        x = np.array(X).reshape(b.shape)
        r = self._K @ x - b
        bound = BACKWARD_ERROR * (self._norm * np.abs(x).max(initial=0.0)
                                  + np.abs(b).max(initial=0.0))
        if not np.abs(r).max(initial=0.0) <= bound:
            raise NotPositiveDefinite("the Cholesky factor does not solve the matrix")
        return x

