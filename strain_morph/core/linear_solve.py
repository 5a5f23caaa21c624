"""The linear solves of the strain solver: K x = rhs for the Newton matrices K (3n x 3n) of
one tet mesh, which change little from one iteration and one frame to the next.

Small systems get a sparse LU (SuperLU) every iteration, and so do larger ones whose LU is
cheap: the first factorization measures its cost in flops against one solve with its
factors (:func:`factor_cost`), and when it costs at most ``direct_ratio`` solves (thin,
elongated tet meshes fill in little) a fresh LU every iteration is cheaper than the GMRES
iterations a reused one needs. Otherwise a single-precision LU of one Newton matrix is
reused, turned by each vertex's rotation since it was factored (the strain Hessian of a
piece that turned rigidly is the old one turned), as the preconditioner of GMRES on later
iterations and frames; when GMRES needs more than ``krylov_max`` iterations the current
matrix is factored instead, and when it needed more than ``refresh`` the current matrix is
factored for the solves to come. GMRES runs ``krylov_restarts`` cycles, each from the true
residual: within one cycle the rounding of the single-precision factors makes GMRES's own
residual estimate drift, and a step it accepts can be off by 0.4% along the soft modes (a
slight sideways bend of a twisted rod), which is what decides where a frame ends up.

With factors of an earlier matrix the Krylov method is GCROT(m, k) (Hicken and Zingg 2010;
flexible, each cycle from the true residual too), which carries ``krylov_recycle`` directions
from one solve to the next (Parks et al. 2006, "Recycling Krylov subspaces for sequences of
linear systems"): the solutions and the latest corrections of the solves before. Each solve starts from the best combination of them for its own matrix (their
images under it made again), so what the stale factors leave slow to converge, mostly the same
soft modes from one Newton step and one frame to the next, is not searched for again: on the
19k rod a third of the preconditioner solves, the same Newton iterations and factorizations.

The matrices of one mesh share one sparsity pattern, so the fill-reducing ordering is chosen
at the first factorization only: minimum degree on K + K^T, or, for large systems whose LU is
too costly to repeat, geometric nested dissection (``nested_dissection``, from the rest
positions) where that fills less;
later ones factor the matrix permuted by it, which saves SuperLU a quarter of its time.

Where CHOLMOD is installed (``cholesky``), the factors after the first are its supernodal
Cholesky factors in double precision instead of LUs, fresh or reused: about three times faster
to make than a double-precision LU (twice than a single-precision one) and faster to solve
with, the same steps to rounding. A Newton matrix that is not positive definite (the exact
Hessian far from a minimum) gets its LU as before, unless the caller asks for a positive
definite one (``solve(..., definite=True)``: with direct solves the strain solver then takes the
projected matrix instead); without CHOLMOD the LU's pivots say so (their signs are the
matrix's inertia), so both take the same steps. CHOLMOD (through cvxopt) holds Python's
lock while it works: beside an interface that must keep redrawing, systems whose factorization
would hold it long (``cholesky_max_flops``, :data:`CHOLESKY_MAX_FLOPS` for an interface) are
factored and solved in a child process that holds their factors (``cholesky_child``; a
millisecond more per request), and get SuperLU's LU where no child can run CHOLMOD.
"""

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import cholesky
from .nested_dissection import nested_dissection
from .strain import inv3, neighbourhood_rotations


#: The largest Cholesky factorization (in flops) to make by CHOLMOD in this process while an
#: interface waits on Python's lock (cvxopt does not release it while it factors): 3e8 flops
#: take 35-45 ms here, so that on a machine half as fast the interface still redraws within
#: 0.1 s. Larger systems are then factored in a child process. Without an interface there is
#: no bound.
CHOLESKY_MAX_FLOPS = 3e8

#: Directions the Krylov solves with reused factors carry from one solve to the next
#: (GCROT(m, k)'s k; 0: restarted GMRES, nothing carried).
KRYLOV_RECYCLE = 10


def factor_cost(lu):
    """Flops of the factorization ``lu`` (a SuperLU object) over those of one solve with it."""
    L, U = lu.L, lu.U
    below = np.diff(L.indptr) - 1                                    # column counts of L
    right = np.bincount(U.indices, minlength=U.shape[0]) - 1         # row counts of U
    factor = 2.0 * float(below @ right.astype(float)) + float(below.sum())
    return factor / (2.0 * (L.nnz + U.nnz))


def factor_cost_bound(lu, relax):
    """A lower bound on :func:`factor_cost` from the number of entries SuperLU stores
    (``lu.nnz``; nothing built). For factors of a symmetric pattern without pivoting (as
    :class:`OrderedLU` makes them) the counts below L's diagonal and right of U's are the same
    per column, b_j, and sum(b_j^2) >= (sum b_j)^2 / n. The stored entries include the
    explicit zeros of relaxed supernodes (at most ``relax - 1`` per column of L and of U),
    which are taken off."""
    n = lu.shape[0]
    entries = max(float(lu.nnz) - 2.0 * n * (relax - 1), 2.0 * n)
    below = 0.5 * entries - n
    return (2.0 * below * below / n + below) / (2.0 * float(lu.nnz))


class OrderedLU:
    """A sparse LU of K (n x n, CSC) with a fixed symmetric ordering: ``solve(b)`` is K^-1 b.

    ``order`` (n,) : the ordering (from :meth:`first`); ``pattern`` : the permuted pattern
    and where each of its entries comes from in K's data (from :meth:`first`).
    """

    #: SuperLU's relaxation of supernodes (its default; given so that
    #: :func:`factor_cost_bound` knows it)
    RELAX = 10

    def __init__(self, lu, order=None):
        self.lu, self.order = lu, order

    @property
    def L(self):
        """The lower factor (CSC), built on request: SuperLU keeps its own layout."""
        return self.lu.L

    @property
    def U(self):
        """The upper factor (CSC), built on request."""
        return self.lu.U

    @staticmethod
    def _splu(Kc, spec):
        return spla.splu(Kc, permc_spec=spec, diag_pivot_thresh=0.0, relax=OrderedLU.RELAX,
                         options={"SymmetricMode": True})

    @classmethod
    def first(cls, Kc, orders=()):
        """Factor Kc with minimum-degree ordering, and with each of ``orders`` ((n,) int:
        ``Kc[order][:, order]`` is factored); returns (the factors that fill least, their
        reusable ordering)."""
        lu = cls._splu(Kc, "MMD_AT_PLUS_A")
        return cls.fills_least(Kc, (cls(lu), cls._ordering(Kc, np.argsort(lu.perm_c))), orders)

    @classmethod
    def fills_least(cls, Kc, best, orders):
        """(factors, ordering) of Kc that fill least: ``best`` (a pair from :meth:`first`) or
        Kc factored with one of ``orders``."""
        for order in orders:
            ordering = cls._ordering(Kc, np.asarray(order, np.int64))
            candidate = cls.ordered(Kc, ordering)
            if candidate.lu.nnz < best[0].lu.nnz:
                best = candidate, ordering
        return best

    @staticmethod
    def _ordering(Kc, order):
        """(order, the permuted pattern and where each of its entries comes from in Kc)."""
        where = sp.csc_matrix((np.arange(1, Kc.nnz + 1, dtype=float), Kc.indices, Kc.indptr),
                              shape=Kc.shape)[order][:, order].tocsc()
        where.sort_indices()
        return order, (where.data.astype(np.int64) - 1, where.indices, where.indptr)

    @classmethod
    def ordered(cls, Kc, ordering):
        """Factor Kc permuted by an ordering from :meth:`first` (same sparsity pattern)."""
        order, (source, indices, indptr) = ordering
        Kp = sp.csc_matrix((Kc.data[source], indices, indptr), shape=Kc.shape)
        return cls(cls._splu(Kp, "NATURAL"), order)

    def positive_definite(self):
        """Whether the factored (symmetric) matrix is positive definite: with its symmetric
        ordering and no pivoting, U's diagonal is the D of L D L^T, whose signs are those of
        the matrix's eigenvalues (Sylvester's law of inertia). Rows pivoted away from the
        diagonal (a zero pivot) leave no such reading: False."""
        lu = self.lu
        return bool(np.array_equal(lu.perm_r, lu.perm_c) and np.all(lu.U.diagonal() > 0.0))

    def solve(self, b):
        if self.order is None:
            return self.lu.solve(b)
        x = np.empty_like(b)
        x[self.order] = self.lu.solve(b[self.order])
        return x


class LinearSolver:
    """Solves with the Newton matrices of one tet mesh (module docstring).

    tets : (m, 4) int; vol : (m,) rest volumes; n : the vertex count; fixed : (f,) flat
    indices ``3 * vertex + axis`` of the fixed dofs (their vertices are not turned, so their
    identity rows stay decoupled); points : (n, 3) rest positions or None (for the nested
    dissection ordering); the other keywords are :class:`~.solver.StrainSolver`'s.
    ``factorizations`` counts the LU factorizations so far.
    """

    def __init__(self, tets, vol, n, fixed, *, reuse, krylov_max, krylov_rtol, gmres_rtol,
                 factor_dtype, krylov_restarts, refresh, direct_ratio, points=None,
                 use_cholesky=True, cholesky_max_flops=None, krylov_recycle=KRYLOV_RECYCLE):
        self.tets, self.vol, self.n, self.fixed = tets, vol, n, fixed
        self.points = points
        self.reuse, self.factor_dtype = reuse, factor_dtype
        self.krylov_max, self.krylov_rtol, self.gmres_rtol = krylov_max, krylov_rtol, gmres_rtol
        self.krylov_restarts, self.refresh = max(1, int(krylov_restarts)), int(refresh)
        self.krylov_recycle = int(krylov_recycle)
        self._recycled = []  # the (c, u) pairs GCROT(m, k) carries from one solve to the next
        self.reuse_min_size = 3000  # below this a fresh LU is cheaper than Krylov iterations
        self.direct_ratio = float(direct_ratio)
        self._direct = None  # decided at the first factorization of a large system
        # double-precision factors by CHOLMOD where it is installed (cholesky.py)
        self._cholesky = None if use_cholesky and cholesky.AVAILABLE else False
        self.cholesky_max_flops = (np.inf if cholesky_max_flops is None
                                   else float(cholesky_max_flops))
        self._ordering = None  # the fill-reducing ordering, from the first factorization
        self._first_cost = None  # its factor_cost
        self._dissected = None  # the nested dissection order, where it is weighed
        self._cholesky_child = False  # CHOLMOD in a child process (its factorizations long)
        self.lu = None
        self._lu_dtype = self._F_ref_inv = self._lu_of = None
        self.factorizations = 0

    def _factor(self, K, F, dtype=np.float64, definite=False):
        """Factors of K at the state F (``dtype`` for an LU). ``definite``: a K that is not
        positive definite raises :class:`~.cholesky.NotPositiveDefinite` instead (CHOLMOD
        refused it, or an LU has a pivot that is not positive), the factors at hand kept."""
        # K is symmetric, so its CSR arrays are also its CSC arrays
        def Kc():
            return sp.csc_matrix((K.data.astype(dtype), K.indices, K.indptr), shape=K.shape)

        if self._ordering is None:
            self.lu, self._ordering = OrderedLU.first(Kc())
            large = K.shape[0] > self.reuse_min_size
            self._first_cost, lu_flops = self._deciding_cost() if large else (None, None)
            if large and self._cholesky is not False:
                # CHOLMOD holds Python's lock while it factors: beside an interface, only
                # factorizations short enough for it not to notice (a Cholesky factorization
                # takes about half the flops of the LU)
                self._cholesky_child = 0.5 * lu_flops > self.cholesky_max_flops
            if large and self.points is not None and self._first_cost > self.direct_ratio:
                # factors too costly to repeat every iteration (a thick mesh): nested
                # dissection may fill less than minimum degree there (on thin animals it
                # fills twice as much, and is not tried). CHOLMOD weighs it against its own
                # minimum degree (the 19k rod: a third less fill, factorizations twice as
                # fast); for SuperLU the better of the two is kept here
                self._dissected = self._dissection()
                if self._cholesky is False:
                    best = OrderedLU.fills_least(Kc(), (self.lu, self._ordering),
                                                 (self._dissected,))
                    if best[0] is not self.lu:
                        self.lu, self._ordering = best
                        self._first_cost = self._deciding_cost()[0]
            if definite and not self.lu.positive_definite():
                self.lu = None  # the ordering and the decisions made from it stay
                raise cholesky.NotPositiveDefinite("the matrix has a pivot that is not positive")
        else:
            # a Cholesky factor (double precision, faster than a single-precision LU) or an LU
            factor = self._cholesky_of(K)
            if factor is None and definite and self._cholesky is not False:
                raise cholesky.NotPositiveDefinite("CHOLMOD: the matrix is not positive definite")
            dtype = np.float64 if factor is not None else dtype
            if factor is None:
                factor = OrderedLU.ordered(Kc(), self._ordering)
                if definite and not factor.positive_definite():
                    raise cholesky.NotPositiveDefinite("the matrix has a pivot that is not positive")
            self.lu = factor
        self._lu_dtype, self._lu_of = dtype, K
        self._F_ref_inv = inv3(F)
        self.factorizations += 1

    def _deciding_cost(self):
        """(:func:`factor_cost` of the first factors, the flops of their LU factorization), or
        lower bounds on both (:func:`factor_cost_bound`) where they make the same decisions:
        whether the factors are reused (above ``direct_ratio``), and whether CHOLMOD's
        factorizations, about half the LU's flops, go to a child process (above
        ``cholesky_max_flops``). Counting the entries per column builds SuperLU's L and U as
        matrices, which holds Python's lock (1.8 s on the 19k rod)."""
        cost = factor_cost_bound(self.lu.lu, OrderedLU.RELAX)
        flops = cost * 2.0 * self.lu.lu.nnz
        if cost <= self.direct_ratio or (
                self._cholesky is not False and 0.5 * flops <= self.cholesky_max_flops < np.inf):
            cost = factor_cost(self.lu)
            flops = cost * 2.0 * (self.lu.L.nnz + self.lu.U.nnz)
        return cost, flops

    def _cholesky_of(self, Kc):
        """The Cholesky factor of Kc (CSC or symmetric CSR, the mesh's pattern), or None:
        CHOLMOD is not installed or not used, or Kc is not positive definite."""
        if self._cholesky is False:
            return None
        if self._cholesky is None:
            try:
                self._cholesky = cholesky.SparseCholesky(Kc, self._dissected,
                                                         child=self._cholesky_child)
            except cholesky.CholeskyFailed:  # no child process can run CHOLMOD: LUs
                self._cholesky = False
                return None
        try:
            return self._cholesky.factor(Kc)
        except cholesky.CholeskyFailed:
            return None

    def _dissection(self):
        """The dof order (3n,) of geometric nested dissection of the rest mesh."""
        vertices = nested_dissection(self.points, self.tets)
        return (3 * vertices[:, None] + np.arange(3)).ravel()

    def _direct_solve(self, K, F, rhs, definite=False):
        """K^-1 rhs with the double-precision factors of K (made unless at hand); a Cholesky
        factor whose solve fails its backward-error check is replaced by an LU. ``definite``:
        as in :meth:`solve`."""
        if self._lu_of is not K or self._lu_dtype != np.float64:
            self._factor(K, F, definite=definite)
        try:
            return self.lu.solve(rhs)
        except cholesky.CholeskyFailed:
            Kc = sp.csc_matrix((K.data, K.indices, K.indptr), shape=K.shape)
            self.lu = OrderedLU.ordered(Kc, self._ordering)
            self.factorizations += 1
            return self.lu.solve(rhs)

    def turns(self, F):
        """Per-vertex rotations (n, 3, 3) from the factored state to the deformation gradients
        F (m, 3, 3): the neighbourhood rotations (``strain.neighbourhood_rotations``) of the
        change F F_ref^-1; fixed vertices keep the identity."""
        Rv = neighbourhood_rotations(self.tets, F @ self._F_ref_inv, self.vol, self.n)
        Rv[self.fixed // 3] = np.eye(3)
        return Rv

    def solve(self, K, rhs, F, definite=False):
        """Solve K x = rhs (3n,) at the state with deformation gradients F (m, 3, 3);
        returns (x (3n,), Krylov iterations).

        Small systems and those whose LU is cheap (``direct_ratio``): a double-precision LU
        of K (not repeated for the matrix factored last). Others: single-precision factors
        of an earlier matrix, turned by :meth:`turns`, precondition a Krylov solve (GCROT
        with the carried directions, :meth:`_gmres`). When it needs more than ``krylov_max``
        iterations, K is factored and the solve repeated.
        definite : with direct solves, a K that is not positive definite raises
        :class:`~.cholesky.NotPositiveDefinite` instead of being solved by its LU (a Newton
        step from an indefinite Hessian, for which the caller has a positive definite matrix
        to try instead); ignored where factors are reused.
        """
        if self._direct is None and not (self.reuse and K.shape[0] > self.reuse_min_size):
            self._direct = True
        if self._direct:
            return self._direct_solve(K, F, rhs, definite), 0
        if self._direct is None:
            self._factor(K, F, self.factor_dtype)
            self._direct = self._first_cost <= self.direct_ratio
            if self._direct:
                return self.solve(K, rhs, F, definite)
        total = 0
        for attempt in range(2):
            if self.lu is not None:
                x, count, ok = self._gmres(K, rhs, F)
                total += count
                if ok:
                    if self.refresh and count > self.refresh:
                        # stale factors: this matrix preconditions the solves to come better
                        self._factor(K, F, self.factor_dtype)
                    return x, total
            self._factor(K, F, self.factor_dtype)
        return x, total

    @property
    def direct(self):
        """True when every matrix is factored afresh (small systems, cheap LUs), False when
        earlier factors are reused, None before the first factorization decides."""
        return self._direct

    def factor_at(self, K, F):
        """Factors of K itself for the solves to come, unless they are at hand (a solve that
        must be accurate converges in a few GMRES iterations from them, against dozens from
        the factors of an earlier matrix)."""
        if self._direct is False and self._lu_of is not K:
            self._factor(K, F, self.factor_dtype)

    def preconditioner(self, F):
        """v -> the factored matrix's inverse applied to v, turned to the state F."""
        Rv = self.turns(F)
        lu, dtype = self.lu, self._lu_dtype

        def prec(v):
            w = np.einsum("nji,nj->ni", Rv, v.reshape(-1, 3))
            y = lu.solve(w.ravel().astype(dtype)).reshape(-1, 3)
            return np.einsum("nij,nj->ni", Rv, y).ravel()

        return prec

    def _gmres(self, K, rhs, F):
        """The Krylov solve preconditioned by the turned factors; returns (x, preconditioner
        applications, acceptable). With factors of an earlier matrix and ``krylov_recycle``
        vectors: GCROT(m, k), which carries directions from one solve to the next (module
        docstring); otherwise GMRES, restarted (with K's own factors one iteration is exact,
        where a start from carried directions would only add their rounding)."""
        prec = self.preconditioner(F)
        count = [0]

        def counted(v):  # GCROT: one preconditioner application per inner iteration
            count[0] += 1
            return prec(v)

        def cb(_):
            count[0] += 1

        if self.krylov_recycle > 0 and self._lu_of is not K:
            M = spla.LinearOperator(K.shape, matvec=counted, dtype=float)
            # the carried directions' images c = K u are made again for this K (discard_C)
            x, info = spla.gcrotmk(K, rhs, rtol=self.gmres_rtol, atol=0.0,
                                   maxiter=self.krylov_restarts, M=M, m=self.krylov_max,
                                   k=self.krylov_recycle, CU=self._recycled, discard_C=True)
        else:
            M = spla.LinearOperator(K.shape, matvec=prec, dtype=float)
            x, info = spla.gmres(K, rhs, rtol=self.gmres_rtol, restart=self.krylov_max,
                                 maxiter=self.krylov_restarts, M=M, callback=cb,
                                 callback_type="pr_norm")
        if info == 0:  # the residual, computed again from x, within gmres_rtol
            return x, count[0], True
        # an inexact Newton step is enough (the line search checks the decrease of W):
        # accept a descent direction whose residual is a fraction of the right-hand side
        rel = np.linalg.norm(K @ x - rhs) / np.linalg.norm(rhs)
        if self.krylov_restarts > 1:  # a step this far off decides the stop rule wrongly
            return x, count[0], rel <= self.krylov_rtol
        return x, count[0], rel <= self.krylov_rtol or (rel <= 0.1 and x @ rhs > 0)

    def reset(self):
        """Forget reused factors and directions (call when the matrix changes a lot)."""
        self.lu = self._lu_of = None
        self._recycled = []

    def state(self):
        """The factors and recycled directions at hand, for :meth:`restore`."""
        return self.lu, self._lu_dtype, self._F_ref_inv, self._lu_of, _copied(self._recycled)

    def restore(self, state):
        self.lu, self._lu_dtype, self._F_ref_inv, self._lu_of, recycled = state
        self._recycled = _copied(recycled)


def _copied(recycled):
    """A copy of GCROT's carried directions [(c, u)] (it changes them in place); the c are
    made again by every solve."""
    return [(None, u.copy()) for _, u in recycled]
