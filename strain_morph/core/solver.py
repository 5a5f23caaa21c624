"""From a strain field to positions, paper 5.3 (eq. 5-8).

Minimise, over the free vertex coordinates X of a tet mesh,

    W(X) = 1/2 sum_e V_e |eps(X)_e - eps*_e|^2                       (eq. 5)

whose gradient is eq. (7), ``phi = sum_e V_e B_e^T (eps(X)_e - eps*_e)``, with B
the strain matrix of eq. (8), plus a volume term

    beta/2 sum_e V_e (log det F_e - log J*_e)^2

with J*_e the volume ratio asked of the tet: given with the target (its seventh column: the
morphs interpolate every tet's volume ratio linearly between the keys, so that the volume
the tets enclose changes at a constant rate), else that of the strain, sqrt(det(I + 2 eps*)).
W alone has no barrier: where
the interpolated strains are incompatible it can trade crushing a few tets flat for
fitting the rest (seen on surface morphs of curling animals, half-way). The log
makes a crushed tet infinitely expensive; beta = 1 (``volume_weight``) weighs a
relative volume error like a strain of the same size. Its gradient is
``beta V_e (log J - log J*) F^-T g_k`` and its Hessian is added to the matrix below.
Each Newton-type iteration solves

    (sum_e V_e [B_e^T B_e + (G_e S_e G_e^T) (x) I3]) dX = -phi

where the first term is Gauss-Newton and the second the geometric term
(S = the strain residual as a tensor): the exact Hessian of W. Where that
step is not a descent direction (far from a minimum the Hessian can be
indefinite), the geometric term is projected onto its positive part, which
makes the matrix positive semi-definite; with fresh factors every iteration, so
is it where the exact Hessian is not positive definite (its factorization says
so): the step of an indefinite matrix, solved exactly, may still descend but
points along its negative directions (cat-0 -> cat-7 at resolution 40: 90 Newton
iterations instead of 131). The six gauge constraints of 5.1
are identity rows. Assembly is one vectorised pass over all elements into the
CSR layout of the 3x3 vertex blocks, built once (``block_pattern``).

Linear solves (``linear_solve``): fresh sparse factors (CHOLMOD's Cholesky where it is
installed, beside an interface in a child process where its factorization is long; else an
LU) where that is cheap, else a Krylov method (GCROT, directions carried from one solve to
the next) preconditioned by reused factors turned by each vertex's rotation.

Path tangents (:meth:`tangent`): along the path of minima X(t) the gradient stays
zero, so K dX/dt = -d phi/dt, one more solve with the last matrix of a frame.

Line search: backtracking from a full step, accepting a step only when no
tetrahedron inverts (det F > 0 everywhere) and W decreases (Armijo).

Convergence: the Newton decrement ``-phi . dX`` (twice the decrease of W the
quadratic model predicts) is compared with

    tol = ftol * E + wtol * W,     E = 1/2 sum_e V_e (|eps*_e|^2 + beta (log J*_e)^2)

(ftol = 1e-10 of the energy scale of the target, W's value at the rest shape; wtol, a
fraction of the energy still left, which is not zero where the interpolated
strains are incompatible, is 0 by default: stopping on it moved frames by about
1e-3 of the diagonal on surface morphs, ten times what a converged frame may
move). Iterations stop when the decrement
is below tol, when the largest coordinate update is below ``xtol * L``
(L = bounding-box diagonal of the rest shape; xtol = 1e-7: the grid points of the
continuation feed a Hermite extrapolation that multiplies their error about five times, and
a Krylov step can be small while the error along a soft mode is not: with 1e-6 the frames of
a thick twisted rod ended 1e-4 of the diagonal from a strict solve and the extrapolation
missed so often that the solve took 1.4 times as long), or when an accepted step
decreased W by less than ``ftol * E``. With ``look > 0``, after a full Newton
step the next decrement is first estimated with the factors at hand,
``phi . P phi`` (P = the turned factored inverse); when that is below
``look * tol`` the frame is done without assembling and solving once more,
which is the usual case with the warm start of the continuation.
"""

from dataclasses import dataclass

import numpy as np

from .block_pattern import BlockPattern
from .cholesky import NotPositiveDefinite
from .errors import Cancelled, MorphError
from .linear_solve import KRYLOV_RECYCLE, LinearSolver
from .strain import (
    deformation_gradient,
    det3,
    inv3,
    not_metric,
    psd_part,
    shape_gradients,
    signed_volumes,
    strain_jacobian,
    strain_of,
    voigt_to_tensor,
    volume_ratio,
)


@dataclass
class SolveInfo:
    """What one call of :meth:`StrainSolver.solve` did."""

    iterations: int
    energy: float
    converged: bool
    min_volume_ratio: float
    factorizations: int
    krylov_iterations: int


class StrainSolver:
    """Newton-type solver for eq. (6) on one tet mesh with fixed gauge dofs.

    rest : (n, 3) float, the reference (canonical source) positions;
    tets : (m, 4) int, positively oriented in ``rest``;
    fixed : (f,) int, flat indices ``3 * vertex + axis`` held fixed (the six
    constraints of 5.1 per connected piece).
    xtol, ftol, wtol, look : the convergence test of the module docstring;
    max_iter : Newton iterations per call; modes : matrices tried in turn until
    one gives a descent direction; reuse : keep factors across iterations;
    krylov_max, krylov_rtol, gmres_rtol : GMRES restart length, the residual
    that is good enough for a step, and GMRES's own target; factor_dtype :
    precision of the reused factors (single precision halves their cost);
    volume_weight : beta of the volume term (module docstring), 0 for the paper's W alone;
    predictor : how the continuation of :func:`~.pipeline.morph_tets` uses this solver:
    "tangent" (path tangents from :meth:`tangent`, a Hermite predictor, frames between grid
    points interpolated where the path is smooth) or "secant" (extrapolation through the
    last three solutions, every frame solved);
    krylov_restarts : GMRES cycles of ``krylov_max`` iterations at most, each from the true
    residual (``linear_solve``; after one cycle a step is off by about 0.4% along the soft
    modes, after two by 1e-7);
    refresh : factor the current matrix when GMRES needed more iterations than this (0: only
    when it fails);
    krylov_recycle : directions carried from one Krylov solve with reused factors to the next
    (``linear_solve.KRYLOV_RECYCLE``: GCROT(m, k) instead of GMRES; 0: restarted GMRES);
    step_stop : the decrement rule ends a solve only when the Newton step also moves no
    coordinate by more than ``step_stop * xtol * L``, and the ``xtol`` rule only when the
    decrement is within 100 times ``tol`` (0: each rule alone). From a good prediction the
    first step is small in every coordinate while the decrement says 1e-4 of the diagonal
    is still to go along a soft mode.
    direct_ratio : above ``linear.reuse_min_size`` unknowns, systems whose LU costs at most this many
    solves with its factors (in flops) get a fresh LU every iteration; a reused one needs
    16-30 GMRES iterations per step and a new factorization every second step or so, and the
    factorization's dense kernels do about five times more flops per second than a
    triangular solve (an LU of 104 solves' flops took 41 ms against 2.2 ms for a solve), so
    a fresh LU is the cheaper up to about 180 (0: always reuse);
    grid_step : the continuation grid's first and smallest step in t (``continuation.MAX_STEP``
    by default; coarser is faster and may follow another path where the morph has several);
    max_step : its largest, taken where the path is smooth (with ``predictor="tangent"`` and
    direct linear solves, see :attr:`direct`; not less than ``grid_step``);
    cholesky : factor with CHOLMOD where it is installed (``linear_solve``; False: SuperLU
    alone, the same steps to rounding); cholesky_max_flops : the largest Cholesky
    factorization it makes in this process, larger ones in a child process (None: no bound;
    ``linear_solve.CHOLESKY_MAX_FLOPS`` beside an interface that waits on Python's lock, which
    CHOLMOD holds while it works).
    """

    def __init__(self, rest, tets, fixed, *, xtol=1e-7, ftol=1e-10, wtol=0.0, max_iter=30,
                 modes=("newton", "projected"), reuse=True, krylov_max=40, krylov_rtol=1e-3,
                 gmres_rtol=3e-5, factor_dtype=np.float32, look=0.0, volume_weight=1.0,
                 predictor="tangent", krylov_restarts=2, refresh=20,
                 step_stop=10.0, direct_ratio=200.0, grid_step=1.0 / 24, max_step=0.25,
                 cholesky=True, cholesky_max_flops=None, krylov_recycle=KRYLOV_RECYCLE):
        if predictor not in ("tangent", "secant"):
            raise ValueError(f"predictor must be 'tangent' or 'secant', not {predictor!r}")
        self.predictor, self.step_stop = predictor, float(step_stop)
        if not 0.0 < float(grid_step) <= 1.0:
            raise ValueError(f"grid_step must be in (0, 1], not {grid_step!r}")
        self.grid_step = float(grid_step)
        if not 0.0 < float(max_step) <= 1.0:
            raise ValueError(f"max_step must be in (0, 1], not {max_step!r}")
        self.max_step = max(float(max_step), self.grid_step)
        self.tangent_rtol = 1e-8
        self.rest = np.asarray(rest, float)
        self.volume_weight = float(volume_weight)
        self.tets = np.asarray(tets, np.int64)
        n, m = len(self.rest), len(self.tets)
        self.G = shape_gradients(self.rest, self.tets)  # (m, 4, 3)
        self.vol = signed_volumes(self.rest, self.tets)  # (m,) > 0
        self.sG = self.G * np.sqrt(self.vol)[:, None, None]  # so that B^T B carries V_e
        self.total_volume = float(self.vol.sum())
        self.L = float(np.linalg.norm(np.ptp(self.rest, axis=0)))
        self.xtol, self.ftol, self.wtol, self.max_iter = xtol, ftol, wtol, max_iter
        self.look, self.modes = look, tuple(modes)

        self.dof = (3 * self.tets[:, :, None] + np.arange(3)).reshape(m, 12)
        self.fixed = np.unique(np.asarray(fixed, np.int64))
        self.pattern = BlockPattern(self.tets, n, self.fixed)
        self.linear = LinearSolver(
            self.tets, self.vol, n, self.fixed, reuse=reuse, krylov_max=krylov_max,
            krylov_rtol=krylov_rtol, gmres_rtol=gmres_rtol, factor_dtype=factor_dtype,
            krylov_restarts=krylov_restarts, refresh=refresh, direct_ratio=direct_ratio,
            points=self.rest, use_cholesky=cholesky, cholesky_max_flops=cholesky_max_flops,
            krylov_recycle=krylov_recycle)
        self._last = None  # (F, K) of the last matrix assembled by solve()
        self._factored_before = -1  # factorizations when the last solve() began
        self._work = None

    @property
    def factorizations(self):
        """LU factorizations so far."""
        return self.linear.factorizations

    @property
    def direct(self):
        """Whether every Newton step gets a fresh LU of its matrix, so that its cost does not
        grow with the distance from the last factored state (decided at the first
        factorization; False before it)."""
        return bool(self.linear.direct)

    # -- one vectorised pass over all elements ---------------------------------
    @staticmethod
    def residual(F, target):
        """The residual (m, 7) of W at the deformation gradients F (m, 3, 3): the strain
        residual eps(F) - eps* (six columns) and the volume residual log det F - log J*.

        target : (m, 7), the strain eps* and the volume ratio J* > 0, or (m, 6), the strain
        alone (J* then that of the strain, ``strain.volume_ratio``)."""
        target = np.asarray(target, float)
        r = np.empty((len(F), 7))
        r[:, :6] = strain_of(F) - target[:, :6]
        J = target[:, 6] if target.shape[1] == 7 else volume_ratio(target)
        r[:, 6] = np.log(np.maximum(det3(F), 1e-300)) - np.log(np.maximum(J, 1e-300))
        return r

    def energy_terms(self, X, target):
        """F (m,3,3), the residual r (m,7) of :meth:`residual` and W for positions X (n,3)."""
        F = deformation_gradient(self.G, X[self.tets])
        r = self.residual(F, target)
        W = 0.5 * float(self.vol @ np.einsum("ec,ec->e", r[:, :6], r[:, :6]))
        if self.volume_weight:
            W += 0.5 * self.volume_weight * float(self.vol @ (r[:, 6] * r[:, 6]))
        return F, r, W

    def volume_ratios(self, X):
        """det F of every element: deformed over rest volume, (m,)."""
        return det3(deformation_gradient(self.G, X[self.tets]))

    def _gradient(self, F, GS, r, GFi=None):
        grad = (GS @ np.swapaxes(F, 1, 2)) * self.vol[:, None, None]  # eq. (7): V_e F S g_k
        if self.volume_weight:  # beta V_e (log J - log J*) F^-T g_k, rows G F^-1
            GFi = self.G @ inv3(F) if GFi is None else GFi
            grad += (self.volume_weight * self.vol * r[:, 6])[:, None, None] * GFi
        phi = np.bincount(self.dof.ravel(), grad.ravel(), 3 * len(self.rest))
        phi[self.fixed] = 0.0
        return phi

    def gradient(self, F, r):
        """Gradient phi (3n,) of W, eq. (7), zero at the fixed dofs; r from :meth:`residual`."""
        return self._gradient(F, self.G @ voigt_to_tensor(r[:, :6]), r)

    def linearize(self, F, r, mode="newton"):
        """Gradient phi (3n,) of eq. (7) and the matrix of one Newton-type step (CSR, 3n x 3n).

        r : the residual (:meth:`residual`); mode : "newton" (exact Hessian of W),
        "projected" (geometric term projected to be positive semi-definite) or
        "gauss-newton". Fixed dofs get identity rows and columns and a zero gradient.
        """
        m = len(self.tets)
        S = voigt_to_tensor(r[:, :6])  # strain residual as a stress-like tensor
        GS = self.G @ S
        GFi = self.G @ inv3(F) if self.volume_weight else None  # d log det F / dx_k
        phi = self._gradient(F, GS, r, GFi)
        rows = 7 if self.volume_weight else 6
        if self._work is None:  # reused buffers: fresh 100 MB arrays cost page faults every call
            self._work = (np.empty((6, 4, 3, m)), np.empty((m, rows, 12)), np.empty((m, 12, 12)),
                          np.empty((m, 12, 12)))
        Bs, B, Ke, tmp = self._work
        strain_jacobian(F, self.sG, out=Bs)  # eq. (8), scaled by sqrt(V_e), element axis last
        B[:, :6] = np.moveaxis(Bs.reshape(6, 12, m), -1, 0)  # (m, 6, 12), contiguous for matmul
        if self.volume_weight:  # beta V_e [b b^T + (log J - log J*) d2 log J], b = G F^-1
            b = GFi.reshape(m, 12)
            # a seventh row sqrt(beta V_e) b: B^T B then carries beta V_e b b^T as well
            np.multiply(np.sqrt(self.volume_weight * self.vol)[:, None], b, out=B[:, 6])
        np.matmul(np.swapaxes(B, 1, 2), B, out=Ke)  # Gauss-Newton part (m, 12, 12)
        if self.volume_weight and mode == "newton":
            # d2 log J / dx_ka dx_lc = -(G F^-1)_kc (G F^-1)_la: the entry [k, a, l, c] of
            # -beta V_e (log J - log J*) b_kc b_la, one broadcast product
            bt = GFi.reshape(m, 4, 3)
            scaled = (self.volume_weight * self.vol * r[:, 6])[:, None, None] * bt
            np.multiply(bt[:, :, None, None, :], scaled.transpose(0, 2, 1)[:, None, :, :, None],
                        out=tmp.reshape(m, 4, 3, 4, 3))
            Ke -= tmp
        if mode != "gauss-newton":
            if mode == "projected":
                GS = self.G @ psd_part(S)
            geo = (GS @ np.swapaxes(self.G, 1, 2)) * self.vol[:, None, None]  # (m, 4, 4)
        return phi, self.pattern.assemble(Ke, None if mode == "gauss-newton" else geo)

    # -- linear algebra ---------------------------------------------------------
    def reset_preconditioner(self):
        """Forget reused factors (call when the matrix changes a lot)."""
        self.linear.reset()

    def save_state(self):
        """The reused factors and last matrix, for :meth:`restore_state` (a side solve then
        leaves the solver as it found it)."""
        return self.linear.state(), self._last

    def restore_state(self, state):
        linear, self._last = state
        self.linear.restore(linear)

    # -- path following -----------------------------------------------------------
    def tangent(self, target0, target1, dt, X=None):
        """dX/dt (n, 3) along the path of minimisers X(t) of W, where the strain field goes
        from ``target0`` to ``target1`` (m, 6) in the time ``dt``.

        Differentiating phi(X(t), t) = 0: K dX/dt = -d phi/dt, with K the Hessian at X and
        d phi/dt = (phi(X; target1) - phi(X; target0)) / dt (exact for W alone, whose
        gradient is linear in the target; a difference quotient with the volume term). The
        targets are (m, 7) or (m, 6) as in :meth:`residual`.
        X : positions; None for the result of the last :meth:`solve`, whose last matrix is
        reused. Fixed dofs get a zero rate.
        """
        if X is None and self._last is not None:
            F, K = self._last
        else:
            F, r, _ = self.energy_terms(np.asarray(X, float), target0)
            K = self.linearize(F, r, self.modes[0])[1]
        rhs = (self.gradient(F, self.residual(F, target0))
               - self.gradient(F, self.residual(F, target1))) / dt
        if not np.any(rhs):
            return np.zeros((len(self.rest), 3))
        lin = self.linear
        saved = lin.gmres_rtol, lin.krylov_rtol, lin.krylov_restarts
        # the soft modes of K carry most of dX/dt: a tighter Krylov target than a step's, and
        # no inexact answer accepted (stale factors are replaced instead): a tangent off by
        # 1e-3 moves the Hermite prediction a grid step ahead by about 1e-4 of the diagonal
        lin.gmres_rtol, lin.krylov_rtol = self.tangent_rtol, 100 * self.tangent_rtol
        lin.krylov_restarts = max(3, lin.krylov_restarts)
        try:
            if X is not None or self.factorizations == self._factored_before:
                lin.factor_at(K, F)  # factors older than the last solve: of another frame
            v, _ = lin.solve(K, rhs, F)
        except RuntimeError:  # a singular matrix (after an unconverged solve): no rate; the
            lin.reset()       # prediction of the next point then misses and the frames
            return np.zeros((len(self.rest), 3))  # before it are solved, not interpolated
        finally:
            lin.gmres_rtol, lin.krylov_rtol, lin.krylov_restarts = saved
        v[self.fixed] = 0.0  # exactly: an iterative solve leaves rounding in the identity rows
        return v.reshape(-1, 3)

    # -- Newton iterations ------------------------------------------------------
    def solve(self, target, X0, *, cancel=None):
        """Positions minimising W for the target ``target``: (m, 7) strains and volume ratios,
        or (m, 6) strains (:meth:`residual`).

        X0 : (n, 3) start (warm start; must have no inverted element), with the
        fixed coordinates already at their values. Returns (X (n, 3), SolveInfo).
        Raises :class:`Cancelled` when ``cancel`` is set (checked every iteration), and
        :class:`MorphError` when the volume term is on and a tet is asked no positive volume
        ratio, or (without one given) a strain that is no deformation's (``strain.not_metric``:
        it has no volume ratio J*, and the term would drive its tetrahedron flat).
        """
        target = np.asarray(target, float)
        if self.volume_weight:
            if target.shape[1] == 7:
                bad = ~(target[:, 6] > 0.0)
                what = "volume ratio asked of tetrahedron {} is not positive"
            else:
                bad, what = not_metric(target), ("strain asked of tetrahedron {} is no "
                                                 "deformation's (det(I + 2 eps) <= 0)")
            if np.any(bad):
                raise MorphError("the " + what.format(int(np.argmax(bad))))
        X = np.array(X0, float)
        F, r, W = self.energy_terms(X, target)
        # the energy scale: W at the rest shape (F = I), strain and volume parts
        scale = self.energy_terms(self.rest, target)[2] + 1e-30
        f0 = self._factored_before = self.factorizations
        krylov_total = 0
        converged = False
        it = 0
        for it in range(1, self.max_iter + 1):
            if cancel is not None and cancel.is_set():
                raise Cancelled("cancelled during the strain solve")
            step = None
            for mode in self.modes:
                phi, K = self.linearize(F, r, mode)
                self._last = (F, K)
                try:
                    # with direct solves an indefinite matrix gives no step while a positive
                    # definite one is still to try (its LU's step is a poor descent direction)
                    step, ncg = self.linear.solve(K, -phi, F, definite=mode != self.modes[-1])
                except NotPositiveDefinite:
                    decrement = np.nan
                    continue
                except RuntimeError:  # a singular matrix (a tet all but flat): no step from it
                    self.linear.reset()
                    decrement = np.nan
                    continue
                step[self.fixed] = 0.0  # exactly, as in tangent()
                krylov_total += ncg
                decrement = -float(phi @ step)
                if np.isfinite(decrement) and decrement > 0:
                    break
            if not (np.isfinite(decrement) and decrement > 0):
                converged = not np.any(phi)
                break
            if decrement <= self.ftol * scale + self.wtol * W and (
                    not self.step_stop or np.abs(step).max() <= self.step_stop * self.xtol * self.L):
                converged = True
                break
            dX = step.reshape(-1, 3)
            alpha, accepted = 1.0, False
            while alpha > 1e-10:
                Xn = X + alpha * dX
                Fn, rn, Wn = self.energy_terms(Xn, target)
                if det3(Fn).min() > 0.0 and Wn <= W - 1e-4 * alpha * decrement:
                    accepted = True
                    break
                alpha *= 0.5
            if not accepted:  # no descent left at machine precision: as good as it gets
                converged = decrement <= 1e-6 * scale
                break
            decrease = W - Wn
            X, F, r, W = Xn, Fn, rn, Wn
            small = alpha * np.abs(step).max() <= self.xtol * self.L
            if small and self.step_stop and decrement > 100 * (self.ftol * scale + self.wtol * W):
                small = False  # a small step the energy says is not the last (a soft mode)
            if small or decrease <= self.ftol * scale:
                converged = True
                break
            if self.look and alpha == 1.0 and mode == "newton" and self.linear.lu is not None:
                # cheap look ahead: the next Newton decrement, estimated with the
                # factors at hand instead of a new matrix and Krylov solve
                phi = self.gradient(F, r)
                estimate = float(phi @ self.linear.preconditioner(F)(phi))
                if 0.0 < estimate <= self.look * (self.ftol * scale + self.wtol * W):
                    converged = True
                    break
        ratio = float(det3(F).min())
        return X, SolveInfo(iterations=it, energy=W, converged=converged,
                            min_volume_ratio=ratio, factorizations=self.factorizations - f0,
                            krylov_iterations=krylov_total)
