"""A consistent target tet mesh: volumetric as-rigid-as-possible fit to a target surface.

The source tet mesh carries the source surface through an embedding (each surface
vertex ``i`` is ``sum_k bary[i, k] * X[tets[tet_index[i], k]]``). We look for target
positions ``Y`` of all tet vertices so that the embedded surface lands on the target
surface while every tetrahedron moves as rigidly as possible::

    E(Y, R) = sum_e vol_e |F_e(Y) - R_e|^2  +  sum_i w_i |(B Y)_i - target_i|^2

``F_e = sum_k y_k grad N_k^T`` is the deformation gradient of tet ``e``, ``R_e`` a
rotation, ``B`` the (n, p) embedding matrix. Local/global iterations (Sorkine and
Alexa 2007, volumetric): rotations by the polar decomposition (``strain.polar_rotation``),
positions by one sparse LU factor of ``L + B^T W B`` reused across iterations, the iterates
mixed by Anderson acceleration (``anderson``: the same fixed points in fewer iterations, and
nearer them where the stop rule ends the plain iteration early). The surface
weights are soft: where the coarse tets cannot follow the target the fit leaves a residual,
which ``map_back`` carries in a local frame that turns with the tets
(``strain.vertex_rotations``).

Inverted or crushed tetrahedra in the fit are counted; the surface weights around them
are lowered round by round (the fit gets more rigid there, the residual takes over).
Tets still inverted after the last round are repaired by :func:`untangle`, which moves
only the vertices around them; ``info["inverted"]`` says how many are left after that.
"""

import numpy as np
from dataclasses import dataclass

from scipy.optimize import minimize
from scipy.sparse import coo_matrix, csr_matrix, diags
from scipy.sparse.linalg import splu

from .anderson import Anderson
from .embedding import embedding_matrix
from .errors import Cancelled, MorphError
from .strain import (cofactor3, det3, deformation_gradient, polar_rotation, shape_gradients,
                     signed_volumes)

@dataclass(frozen=True)
class FitSettings:
    """Settings of :func:`fit_target` (frozen: the content cache keys on it).

    surface_weight : the surface term relative to the rigidity term: with 1, all surface
    points off by one mean tet edge cost as much as 100% strain in every tet. Soft on
    purpose: the tet mesh carries the shape at its own scale and the surface layer
    (``surface_layer``) what the tets cannot follow; tighter fits crush and shear tets at
    joints and in thin parts, which the strain solve then cannot interpolate well.
    outside_falloff : surface weight falloff with a point's extrapolation (-min barycentric).
    max_iterations, min_iterations, tolerance : local/global iterations of the first round,
    and the relative energy change that ends a round; round_iterations : of each later round.
    max_rounds, weight_drop, rings : rounds of weight lowering near inverted tets, each
    dividing the surface weights within ``rings`` vertex rings of them by ``weight_drop``.
    min_volume_ratio : a fitted tet counts as inverted below this volume ratio.
    lift_ratio : after the rounds, tets at or below this volume ratio of their source tet
    (inverted ones included) are lifted above it by :func:`untangle` with this floor, which
    moves only the vertices around them: a tet crushed flat asks the strain solve for a
    near-singular strain, while the surface layer carries what the lifted tets no longer fit.
    untangle_rings : vertex rings around those tets that :func:`untangle` may move at first.
    anderson_window : local/global steps mixed by Anderson acceleration (``anderson``; 0: the
    plain iteration).
    """

    surface_weight: float = 0.1
    outside_falloff: float = 4.0
    max_iterations: int = 60
    min_iterations: int = 6
    round_iterations: int = 20
    tolerance: float = 1e-5
    max_rounds: int = 8
    weight_drop: float = 8.0
    rings: int = 1
    min_volume_ratio: float = 0.1
    lift_ratio: float = 0.2
    untangle_rings: int = 1
    anderson_window: int = 5


def tet_rotations(rest, tets, positions):
    """Rotation part of each tet's deformation from ``rest`` to ``positions``.

    rest : (p, 3); tets : (m, 4); positions : (p, 3) or (k, p, 3).
    Returns (m, 3, 3) or (k, m, 3, 3): the polar rotation of F.
    """
    G = shape_gradients(rest, tets)
    pos = np.asarray(positions, dtype=float)
    if pos.ndim == 2:
        return polar_rotation(deformation_gradient(G, pos[tets]))
    F = np.einsum("tekj,ekl->tejl", pos[:, tets], G)
    return polar_rotation(F)


def _laplacian(G, vol, tets, p):
    """Sum_e vol_e G_e G_e^T assembled into (p, p) (the rigidity term's quadratic form)."""
    K = np.einsum("e,eai,ebi->eab", vol, G, G)  # (m, 4, 4)
    rows = np.repeat(tets, 4, axis=1).ravel()
    cols = np.tile(tets, (1, 4)).ravel()
    return coo_matrix((K.ravel(), (rows, cols)), shape=(p, p)).tocsc()


def _rhs_rigid(G, vol, R, tets, p):
    """Sum_e vol_e G_e R_e^T scattered to vertices: (p, 3)."""
    contrib = (G @ np.swapaxes(R, 1, 2)) * vol[:, None, None]  # (m, 4, 3): vol_e G_e R_e^T
    out = np.zeros((p, 3))
    for c in range(3):
        out[:, c] = np.bincount(tets.ravel(), weights=contrib[:, :, c].ravel(), minlength=p)
    return out


def _tet_neighbourhood(tets, mask_tets, p, rings):
    """Tets within ``rings`` vertex-rings of the tets in ``mask_tets`` (bool (m,))."""
    m = len(tets)
    inc = csr_matrix((np.ones(4 * m), (np.repeat(np.arange(m), 4), tets.ravel())), shape=(m, p))
    sel = mask_tets.astype(float)
    for _ in range(rings):
        v = inc.T @ sel
        sel = (inc @ (v > 0).astype(float)) > 0
        sel = sel.astype(float)
    return sel > 0


def _shares(point_weights, n):
    """(n,) the points' weights scaled to a mean of 1 (all 1 without weights or with none
    positive)."""
    if point_weights is None:
        return np.ones(n)
    w = np.asarray(point_weights, float)
    if w.shape != (n,) or not np.all(np.isfinite(w)) or np.any(w < 0):
        raise MorphError("point weights must be (n,) finite and non-negative")
    total = float(w.sum())
    return w * (n / total) if total > 0 else np.ones(n)


def _initial_rotations(src, dst, tet_index, bary, tets, p, vertex_adj, shares, smoothing=6):
    """Per-tet rotation guesses by shape matching the surface points near each tet.

    Sums of (1, s, y, s y^T) over the surface points are gathered at the tet vertices
    (weighted by barycentric coordinates and the points' ``shares`` (n,) of the surface),
    diffused over the vertex graph so the
    interior gets its neighbours' estimate, and turned into rotations (Kabsch).
    """
    n = len(src)
    w = np.clip(np.asarray(bary, float), 0.0, None) * shares[:, None]
    S = csr_matrix((w.ravel(), (tets[tet_index].ravel(), np.repeat(np.arange(n), 4))), shape=(p, n))
    feats = np.concatenate([np.ones((n, 1)), src, dst, (src[:, :, None] * dst[:, None, :]).reshape(n, 9)], axis=1)
    acc = S @ feats  # (p, 16)
    deg = np.asarray(vertex_adj.sum(axis=1)).ravel()
    Pm = diags(1.0 / np.maximum(deg, 1.0)) @ vertex_adj
    for _ in range(smoothing):
        acc = 0.5 * acc + 0.5 * (Pm @ acc)
    T = acc[tets].sum(axis=1)  # (m, 16)
    wsum = np.maximum(T[:, 0], 1e-300)
    cs = T[:, 1:4] / wsum[:, None]
    cy = T[:, 4:7] / wsum[:, None]
    H = T[:, 7:].reshape(-1, 3, 3) - wsum[:, None, None] * cs[:, :, None] * cy[:, None, :]
    # Kabsch: the rotation R maximizing tr(R^T H^T) i.e. closest rotation to H^T
    R = polar_rotation(np.swapaxes(H, 1, 2))
    R[T[:, 0] <= 0] = np.eye(3)
    return R


def _unfold_rotations(R, F, sign, inc):
    """Local step for inverted tets: the rotation of their non-inverted neighbours.

    The closest rotation to an inverted F keeps a fold in place (a local minimum of ARAP);
    the neighbours' rotation pulls the tet back to the right orientation.
    """
    det = det3(F) * sign
    bad = det <= 0
    if not np.any(bad):
        return R
    good = (~bad).astype(float)
    per_vertex = inc.T @ (R.reshape(-1, 9) * good[:, None])       # (p, 9)
    near = (inc @ per_vertex)[bad]                                 # sum over tets sharing a vertex
    ok = np.abs(near).sum(axis=1) > 0
    R = R.copy()
    idx = np.flatnonzero(bad)[ok]
    R[idx] = polar_rotation(near[ok].reshape(-1, 3, 3))
    return R


def fit_target(tet_points, tets, tet_index, bary, target_surface, *, settings=None, progress=None,
               cancel=None, pinned=None, point_weights=None):
    """Target positions of all tet vertices: the embedded surface on the target, interior ARAP.

    tet_points : (p, 3) float, source tet vertices; tets : (m, 4) int;
    tet_index : (n,) int and bary : (n, 4) float, the embedding of the n surface vertices
    (it reproduces the source surface from tet_points); target_surface : (n, 3) float;
    settings : :class:`FitSettings` (default: its defaults); pinned : (p,) bool or None, tet
    vertices kept exactly at their source positions (where the target surface is the source's);
    point_weights : (n,) float >= 0 or None, each surface point's share of the surface (the
    vertex areas, ``meshes.vertex_areas``): the surface term is then an integral over the
    surface, whatever its tessellation; None: every point counts the same.
    progress(fraction, message) is called once per iteration; cancel (threading.Event)
    is checked once per iteration and raises Cancelled.

    Returns (target_tet_points (p, 3), info) with info keys "iterations", "rounds",
    "inverted" (tets with volume ratio <= 0 in the result), "inverted_initial" (after the
    first round, before any weight was lowered), "min_volume_ratio",
    "residual_max" / "residual_rms" (distance of the embedded surface to the target, in
    units of the target's bounding-box diagonal), "relaxed_points" (surface points whose
    weight was lowered), "untangled" (tets still inverted after the last round, which
    :func:`untangle` then repaired; "inverted" counts what even that left), "lifted" (tets
    at a volume ratio in (0, ``lift_ratio``] after the last round, lifted with them),
    "repaired_tets" (indices of the tets whose shape the repair changed: their target
    shape is made up, not fitted, so the strain solve should not aim at it).
    """
    cfg = settings if settings is not None else FitSettings()
    X0 = np.asarray(tet_points, dtype=float)
    tets = np.asarray(tets, dtype=np.int64)
    tet_index = np.asarray(tet_index, dtype=np.int64)
    bary = np.asarray(bary, dtype=float)
    Y = np.asarray(target_surface, dtype=float)
    p, m, n = len(X0), len(tets), len(Y)
    if tet_index.shape != (n,) or bary.shape != (n, 4):
        raise MorphError("the embedding does not match the target surface's vertex count")
    if not np.all(np.isfinite(Y)):
        raise MorphError("the target surface has NaN or infinite coordinates")

    vol0 = signed_volumes(X0, tets)
    sign = np.where(vol0 < 0, -1.0, 1.0)
    avol = np.abs(vol0)
    G = shape_gradients(X0, tets)
    B = embedding_matrix(tet_index, bary, tets, p)
    src = B @ X0

    edges = X0[tets[:, [1, 2, 3, 2, 3, 3]]] - X0[tets[:, [0, 0, 0, 1, 1, 2]]]
    h = float(np.mean(np.linalg.norm(edges, axis=2)))
    # all points off by h together cost cfg.surface_weight times the volume (strain 1 everywhere)
    base = cfg.surface_weight * avol.sum() / max(n, 1) / h**2
    diag_len = float(np.linalg.norm(Y.max(0) - Y.min(0))) or 1.0

    adj = coo_matrix((np.ones(12 * m), (np.repeat(tets, 3, axis=1).ravel(),
                                        tets[:, [1, 2, 3, 0, 2, 3, 0, 1, 3, 0, 1, 2]].ravel())),
                     shape=(p, p)).tocsr()
    adj.data[:] = 1.0
    # tiny pull to the start so pieces without surface points stay determined
    reg = 1e-9 * avol.sum() / p / h**2

    inc = csr_matrix((np.ones(4 * m), (np.repeat(np.arange(m), 4), tets.ravel())), shape=(m, p))
    # points far outside their tet (thin parts the tets do not cover) act on it with a long
    # lever: weight them down with the square of their extrapolation
    outside = np.clip(-bary.min(axis=1), 0.0, None)
    shares = _shares(point_weights, n)
    weights = base * shares / (1.0 + (cfg.outside_falloff * outside) ** 2)
    scale_energy = avol.sum()
    R = _initial_rotations(src, Y, tet_index, bary, tets, p, adj, shares)
    relaxed = np.zeros(n, bool)
    total_iter = 0
    inverted_initial = None
    X = X0.copy()
    n_rounds = 1 + cfg.max_rounds
    # rigidity weight per tet: the volume of a regular tet of its mean edge length, so that
    # slivers (tiny volume, normal size) resist being flipped as much as their neighbours
    tw = np.linalg.norm(edges, axis=2).mean(axis=1) ** 3 / (6.0 * np.sqrt(2.0))
    tw *= avol.sum() / tw.sum()
    held = np.zeros(p, bool) if pinned is None else np.asarray(pinned, bool)
    free = np.flatnonzero(~held)
    mixing = Anderson(cfg.anderson_window)
    for rnd in range(n_rounds):
        w_now = weights
        A = (_laplacian(G, tw, tets, p) + B.T @ diags(w_now) @ B + reg * diags(np.ones(p))).tocsc()
        rhs_c = B.T @ (w_now[:, None] * Y)
        if np.any(held):  # the held vertices' part moved to the right-hand side
            A_free = A.tocsr()[free]
            rhs_c[free] -= A_free[:, np.flatnonzero(held)] @ X0[held]
            A = A_free[:, free].tocsc()
        lu = splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                  options={"SymmetricMode": True})

        def local(X):
            """The local step at X: (rotations, energy)."""
            F = deformation_gradient(G, X[tets])
            R = _unfold_rotations(polar_rotation(F), F, sign, inc)
            r = B @ X - Y
            D = (F - R).reshape(m, 9)
            return R, float(tw @ np.einsum("ei,ei->e", D, D) + np.sum(w_now * np.sum(r * r, 1)))

        prev = None
        mixing.reset()
        for it in range(cfg.max_iterations if rnd == 0 else cfg.round_iterations):
            if cancel is not None and cancel.is_set():
                raise Cancelled("cancelled while fitting the target tet mesh")
            rhs = _rhs_rigid(G, tw, R, tets, p) + rhs_c + reg * X
            if np.any(held):
                image = X0.copy()
                image[free] = lu.solve(rhs[free])
            else:
                image = lu.solve(rhs)
            mixed = mixing.step(X, image)
            R, energy = local(mixed)
            if mixed is not image and prev is not None and energy > prev:
                mixing.reset()      # the mixed iterate raised the energy: the plain image
                mixed = image
                R, energy = local(image)
            X = mixed
            total_iter += 1
            if progress is not None:
                progress(min(1.0, (rnd + min(1.0, (it + 1) / cfg.min_iterations)) / 3),
                         f"fitting target tet mesh (round {rnd + 1}, iteration {it + 1})")
            if it + 1 >= cfg.min_iterations and prev is not None and \
                    abs(prev - energy) <= cfg.tolerance * energy + 1e-14 * scale_energy:
                break
            prev = energy
        ratio = signed_volumes(X, tets) * sign / avol
        bad = ratio <= cfg.min_volume_ratio
        if inverted_initial is None:
            inverted_initial = int(np.sum(ratio <= 0))
        if not np.any(bad) or rnd == n_rounds - 1:
            break
        near = _tet_neighbourhood(tets, bad, p, rings=cfg.rings)
        pts = near[tet_index]
        relaxed |= pts
        weights[pts] /= cfg.weight_drop
    ratio = signed_volumes(X, tets) * sign / avol
    folded = int(np.sum(ratio <= 0))
    low = ratio <= cfg.lift_ratio
    repaired = []
    if np.any(low):  # what lowering the weights left folded or crushed: untangle, surface aside
        X_fit = X
        X, _ = untangle(X, X0, tets, low, rings=cfg.untangle_rings, floor=cfg.lift_ratio,
                        fixed=held)
        ratio = signed_volumes(X, tets) * sign / avol
        moved = np.any(X != X_fit, axis=1)
        repaired = np.flatnonzero(moved[tets].any(axis=1) | (ratio <= 0)).tolist()
    res = np.linalg.norm(B @ X - Y, axis=1) / diag_len
    if progress is not None:
        progress(1.0, f"fitted the target tet mesh ({total_iter} iterations)")
    info = {
        "iterations": total_iter,
        "rounds": rnd + 1,
        "inverted": int(np.sum(ratio <= 0)),
        "inverted_initial": inverted_initial,
        "min_volume_ratio": float(ratio.min()),
        "residual_max": float(res.max()) if n else 0.0,
        "residual_rms": float(np.sqrt(np.mean(res**2))) if n else 0.0,
        "relaxed_points": int(relaxed.sum()),
        "untangled": folded,
        "lifted": int(np.sum(low)) - folded,
        "repaired_tets": repaired,
    }
    return X, info


#: Rounds of :func:`untangle`; each doubles the vertex rings around the folded tets that move.
ROUNDS = 4
#: Updates of the regularisation per round of :func:`untangle` (one minimisation each).
UPDATES = 10


def untangle(X, rest, tets, bad, *, rings=1, rounds=ROUNDS, max_iter=300, floor=0.0,
             fixed=None):
    """Move the vertices around the tets in ``bad`` until none of them is inverted.

    X : (p, 3) positions with some inverted tets; rest : (p, 3) the source tet
    vertices (the shape of each tet in ``rest`` is its ideal shape); tets : (m, 4);
    bad : (m,) bool, the tets to repair; fixed : (p,) bool or None, vertices that never move.
    The other vertices of the tets within ``rings - 1`` vertex rings of ``bad`` move, all
    others stay. They minimise the regularised distortion of the tets they touch of
    Garanzha et al. 2021 ("Foldover-free maps in 50 lines of code"), the sum over those
    tets of ::

        |F_e|^2 / (3 chi(J_e)^(2/3))  +  (J_e^2 + 1) / (2 chi(J_e)),
        chi(J) = (J + sqrt(J^2 + eps^2)) / 2,

    J_e = det F_e relative to the source orientation (both terms are 1 for a rotation).
    A tet counts as folded while J_e <= ``floor`` (0: inverted or flat; a positive floor
    also lifts crushed tets, the barrier keeping every unfolded tet unfolded).
    For eps > 0 chi is positive whatever the sign of J, so the minimisation can pass
    through inverted states; each update sets eps = sqrt(1e-12 + 0.04 min(J_min, 0)^2)
    and minimises again (L-BFGS), so eps shrinks with the worst fold and the volume
    term becomes a barrier; once nothing is inverted one more minimisation with the
    barrier on lifts the flattest tets. Every tet counts the same, however small:
    validity is a property of each tet. The least folded state reached is kept
    (fewest tets with J <= 0 anywhere, then the worst tet the least far below the
    floor, then fewest at or below it), so the result is never more folded than
    ``X``; tets folded on the way join ``bad``, and while any stays folded the moving
    region grows round by round (0, 1, 3, 7 more rings with the default ``rounds``).
    Returns (X (p, 3), number of tets (anywhere) still with J <= 0).
    """
    X = np.array(X, float)
    rest = np.asarray(rest, float)
    tets = np.asarray(tets, np.int64)
    p = len(X)
    G = shape_gradients(rest, tets)
    sign = np.sign(signed_volumes(rest, tets))
    target = np.asarray(bad, bool).copy()

    def jacobians(Y):
        return det3(deformation_gradient(G, Y[tets])) * sign

    def folding(J):  # fewest inverted tets, then the worst tet the least far below the floor
        return int(np.sum(J <= 0)), float(max(floor - J.min(), 0.0)), int(np.sum(J <= floor))

    best = (folding(jacobians(X)), X.copy())
    for rnd in range(rounds):
        target |= jacobians(X) <= floor  # and any tet folded on the way
        if not np.any(jacobians(X)[target] <= floor):
            break
        grow = rings - 1 + (2 ** rnd - 1)
        region = _tet_neighbourhood(tets, target, p, rings=grow) if grow > 0 else target
        is_free = np.zeros(p, bool)
        is_free[tets[region]] = True
        if fixed is not None:
            is_free &= ~np.asarray(fixed, bool)
        free = np.flatnonzero(is_free)
        if len(free) == 0:
            break
        touched = np.flatnonzero(is_free[tets].any(axis=1))
        energy = _Distortion(X, free, tets[touched], G[touched], sign[touched])
        barrier = False
        for _ in range(UPDATES):
            J_min = float(jacobians(X)[touched].min())
            if J_min > 0 and barrier:
                break  # with nothing inverted eps stays put: one minimisation is all it takes
            barrier = J_min > 0
            energy.eps = np.sqrt(1e-12 + 0.04 * min(J_min, 0.0) ** 2)
            res = minimize(energy, X[free].ravel(), jac=True, method="L-BFGS-B",
                           options={"maxiter": max_iter})
            if not np.isfinite(res.fun):
                break
            X[free] = res.x.reshape(-1, 3)
            best = min(best, (folding(jacobians(X)), X.copy()), key=lambda b: b[0])
        X = best[1].copy()
    return X, int(np.sum(jacobians(X) <= 0))


class _Distortion:
    """The regularised distortion of :func:`untangle` as a function of the free vertices'
    coordinates z (3 k,): (energy, gradient (3 k,)). X : (p, 3) the other vertices'
    positions; free : (k,) the free vertices; T : (t, 4) the tets they touch, Gt (t, 4, 3)
    their shape gradients, st (t,) their source orientations; ``eps`` the regularisation."""

    def __init__(self, X, free, T, Gt, st):
        self.X, self.free, self.T, self.Gt, self.st = X, free, T, Gt, st
        self.eps = 0.0

    def __call__(self, z):
        Y = self.X.copy()
        Y[self.free] = z.reshape(-1, 3)
        F = deformation_gradient(self.Gt, Y[self.T])
        J = det3(F) * self.st
        root = np.sqrt(J * J + self.eps ** 2)
        # (J + root) / 2, written for J < 0 without the cancellation that would round it to 0
        chi = 0.5 * (J + root)
        neg = J < 0
        chi[neg] = 0.5 * self.eps ** 2 / (root[neg] - J[neg])
        if np.any(chi <= 0):
            return np.inf, np.zeros_like(z)
        dchi = chi / root
        scale = chi ** (-2.0 / 3.0)
        shape = np.einsum("eij,eij->e", F, F) * scale / 3.0
        volume = 0.5 * (J * J + 1.0) / chi
        dJ = (J - (2.0 / 3.0 * shape + volume) * dchi) / chi
        dF = (2.0 / 3.0) * scale[:, None, None] * F + (dJ * self.st)[:, None, None] * cofactor3(F)
        gk = np.einsum("eij,ekj->eki", dF, self.Gt)  # dE/dx_k = dE/dF g_k
        grad = np.zeros(Y.shape)
        for c in range(3):
            grad[:, c] = np.bincount(self.T.ravel(), gk[:, :, c].ravel(), len(Y))
        return float(np.sum(shape + volume)), grad[self.free].ravel()

