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

cvxopt holds Python's lock while CHOLMOD works; with ``child=True`` the factors are made and
kept in a child process instead (``cholesky_child``), the lock free meanwhile.
"""

import weakref

import numpy as np
import scipy.sparse as sp

from .cholesky_child import ChildFailed, CholeskyProcess

try:
    from cvxopt import cholmod as _cholmod
    from cvxopt import matrix as _matrix
    from cvxopt import spmatrix as _spmatrix
except ImportError:  # the engine works without it, with SuperLU alone
    _cholmod = None

__all__ = ["AVAILABLE", "CholeskyFailed", "NotPositiveDefinite", "SparseCholesky"]

#: Whether CHOLMOD can be used here.
AVAILABLE = _cholmod is not None

#: A solve is accepted when |K x - b| <= BACKWARD_ERROR (|K| |x| + |b|) (max norms); a
#: stable Cholesky solve gives about 1e-16.
BACKWARD_ERROR = 1e-10


class CholeskyFailed(ArithmeticError, RuntimeError):
    """No Cholesky factor for this matrix here: the caller factors it otherwise. A
    RuntimeError as well, as SuperLU's error for a singular matrix is: a solver that handles
    that one (a step it cannot take) handles this one too."""


class NotPositiveDefinite(CholeskyFailed):
    """The matrix has no Cholesky factor (or its factor does not solve it)."""


class SparseCholesky:
    """The symbolic analysis of one sparsity pattern: ``factor(K)`` for each matrix of it.

    K : (n, n) sparse, symmetric, CSC (or CSR: the same arrays for a symmetric matrix); the
    matrices factored later have its pattern (the same ``indices`` and ``indptr``).
    order : (n,) int or None, a fill-reducing elimination order to weigh against CHOLMOD's
    own (approximate minimum degree): CHOLMOD keeps whichever of the two fills less, so a
    poor order costs nothing but its analysis. child : factor and solve in a child process
    that holds the factors (``cholesky_child``), so that Python's lock stays free while
    CHOLMOD works. Raises :class:`CholeskyFailed` when CHOLMOD is not available (here, or
    in a child).
    """

    def __init__(self, K, order=None, child=False):
        if not AVAILABLE:
            raise CholeskyFailed("CHOLMOD (cvxopt) is not installed")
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
        if child:
            try:
                self._backend = CholeskyProcess(lower.indices, cols, n, order)
            except ChildFailed as e:
                raise CholeskyFailed(str(e)) from None
        else:
            self._backend = _InProcess(lower.indices, cols, n, order)

    def factor(self, K):
        """The factor of K (CSC or CSR with the analysed pattern): an object whose ``solve(b)``
        ((n,) or (n, k) float) returns K^-1 b. Raises :class:`NotPositiveDefinite`, or
        :class:`CholeskyFailed` when a child process that factors is gone."""
        values = np.ascontiguousarray(K.data[self._source], float)
        backend = self._backend
        try:
            key = backend.factor(values)
        except ArithmeticError as e:
            raise NotPositiveDefinite(str(e)) from None
        except ChildFailed as e:
            raise CholeskyFailed(str(e)) from None
        factor = _Factor(backend, key, K)
        weakref.finalize(factor, backend.release, key)
        return factor


class _InProcess:
    """CHOLMOD in this process: the pattern's symbolic factors, keyed numeric factors."""

    def __init__(self, rows, cols, n, order):
        _cholmod.options["supernodal"] = 2
        self._A = _spmatrix(_matrix(np.ones(len(rows))), _matrix(np.asarray(rows).astype(int)),
                            _matrix(np.asarray(cols).astype(int)), (n, n))
        self._order = None if order is None else _matrix(np.asarray(order).astype(int))
        # symbolic factors free for a numeric factorization: the first, and those of factors
        # released (CHOLMOD factors in place, so a factor still in use keeps its own)
        self._free = [self._symbolic()]
        self._factors = {}

    def _symbolic(self):
        if self._order is None:
            return _cholmod.symbolic(self._A)
        return _cholmod.symbolic(self._A, p=self._order)

    def factor(self, values):
        self._A.V = _matrix(values)
        F = self._free.pop() if self._free else self._symbolic()
        try:
            _cholmod.numeric(self._A, F)
        except ArithmeticError:
            self._free.append(F)
            raise
        key = object()
        self._factors[key] = F
        return key

    def solve(self, key, b):
        X = _matrix(np.array(b, float, order="F", copy=True))
        _cholmod.solve(self._factors[key], X)
        return np.array(X).reshape(np.shape(b))

    def release(self, key):
        self._free.append(self._factors.pop(key))


class _Factor:
    """One numeric Cholesky factor of K (see :meth:`SparseCholesky.factor`)."""

    def __init__(self, backend, key, K):
        self._backend, self._key, self._K = backend, key, K
        # a bound on the max norm of K: its largest entry times its longest row
        self._norm = (float(np.abs(K.data).max(initial=0.0))
                      * float(np.diff(K.indptr).max(initial=0)))

    def solve(self, b):
        b = np.asarray(b, float)
        try:
            x = self._backend.solve(self._key, b)
        except ArithmeticError as e:
            raise NotPositiveDefinite(str(e)) from None
        except ChildFailed as e:
            raise CholeskyFailed(str(e)) from None
        r = self._K @ x - b
        bound = BACKWARD_ERROR * (self._norm * np.abs(x).max(initial=0.0)
                                  + np.abs(b).max(initial=0.0))
        if not np.abs(r).max(initial=0.0) <= bound:
            raise NotPositiveDefinite("the Cholesky factor does not solve the matrix")
        return x
