"""Automatic choice of the reference points A, B, C (paper 5.1).

The paper puts A at the volume centroid and B, C along the principal axes. The
rigid motion factored out of the morph is then the motion of that triangle, so
whatever part is longest decides it: when only a tail curls, the still body turns.
Given the target, :func:`choose_anchors` takes the frame from the part that
deforms least instead: the largest part of the mesh that one rigid motion carries
onto its target (:func:`still_tets`), and applies the paper's rule inside it.
"""

import numpy as np
from scipy.spatial import cKDTree

from .errors import MorphError
from .rigid_frame import COLLINEAR_SINE
from .strain import inv3, polar_rotation, signed_volumes

#: A tet moves rigidly with a candidate motion when each of its vertices lands within
#: this fraction of the tet's size (rms edge length) of its target (see :func:`still_tets`).
STILL_TOLERANCE = 0.02
#: The tolerances tried in turn until a still part holds vertices with all their tets in it:
#: strains of 2%, 4% and 8%; a body strained more everywhere has no still part.
STILL_TOLERANCES = (STILL_TOLERANCE, 2 * STILL_TOLERANCE, 4 * STILL_TOLERANCE)
#: Candidate rigid motions tried: one per tet of a spatially spread subset.
CANDIDATES = 256
#: Tets on which the candidates are first ranked (a strided sample of larger meshes).
SAMPLE = 4096
#: Refinement rounds of the best candidates (fit to their support, support again).
REFINE_ROUNDS = 3
REFINED = 8


def choose_anchors(rest, tets, target=None):
    """Reference vertices A, B, C for the canonical frames of 5.1.

    rest : (n, 3) float; tets : (m, 4) int (orientation does not matter);
    target : (n, 3) float, the same vertices in the target shape, or None.
    Returns (a, b, c) vertex indices, deterministic for the same input.

    Without ``target``, the paper's rule on the whole mesh (:func:`paper_anchors`).
    With ``target``, the same rule restricted to the tets that one rigid motion
    carries onto their target (:func:`still_tets`): the frame then follows the part
    that deforms least, and vertices that are identical in both shapes stay still
    in between. A, B and C are taken among the vertices all of whose tets are in that
    part, which must hold three such vertices off one line; if it does not at a strain
    tolerance of 2%, 4% and then 8% are tried (a still part seen through the noise of a
    fitted target can be a thin layer at 2%). Failing that (the whole body deforms, no
    part of it moves rigidly), the rule falls back to the whole mesh.
    """
    rest = np.asarray(rest, float)
    tets = np.asarray(tets, np.int64)
    if target is None:
        return paper_anchors(rest, tets)
    target = np.asarray(target, float)
    if target.shape != rest.shape:
        raise MorphError(f"target must have the shape of rest {rest.shape}, got {target.shape}")
    for tolerance in STILL_TOLERANCES:
        still = still_tets(rest, tets, target, tolerance)
        # A, B and C where every tet around them is still: a reference point on the border of
        # the still part is tied to it by nothing rigid, and the still part would turn about it
        around = np.zeros(len(rest), bool)
        around[tets[~still].ravel()] = True
        inner = np.unique(tets[still])
        inner = inner[~around[inner]]
        if len(inner) >= 3 and not collinear(rest[inner]):
            return paper_anchors(rest, tets[still], target, among=inner)
    # no part holds three vertices with all their tets moving rigidly: the whole body
    # deforms, and the whole mesh is as good a reference as any
    return paper_anchors(rest, tets, target)


def paper_anchors(points, tets, target=None, among=None):
    """A near the volume centroid, B and C far along the first two principal axes.

    points : (n, 3) float; tets : (m, 4) int; target : (n, 3) or None, only used to
    keep C away from the line AB in the target as well.
    A is the vertex nearest the volume-weighted centroid; B the vertex with the
    largest |offset| along the first principal axis of the volume; C the one
    nearest A among those within 5% of the largest |offset| along the second. If C
    is (nearly) on the line AB, C is the vertex farthest from that line instead.
    The vertices considered are those of ``tets``, or ``among`` (indices) when given.
    """
    points = np.asarray(points, float)
    tets = np.asarray(tets, np.int64)
    used = np.unique(tets) if among is None else np.unique(np.asarray(among, np.int64))
    vol = np.abs(signed_volumes(points, tets))
    cent = points[tets].mean(axis=1)
    w = vol / vol.sum() if vol.sum() > 0 else np.full(len(tets), 1.0 / len(tets))
    mean = w @ cent
    d = cent - mean
    cov = (d * w[:, None]).T @ d
    # per-tet second moment about its centroid would add a term; the centroid cloud is enough
    _, vecs = np.linalg.eigh(cov)
    e1, e2 = vecs[:, 2], vecs[:, 1]
    P = points[used]
    a = int(used[np.argmin(np.linalg.norm(P - mean, axis=1))])
    b = int(used[np.argmax(np.abs((P - mean) @ e1))])
    if b == a:  # a piece too small for its axes (one tet): B is the vertex farthest from A
        b = int(used[np.argmax(np.linalg.norm(P - points[a], axis=1))])
    along2 = np.abs((P - mean) @ e2)
    # of the vertices about as far along the second axis as the farthest (a tie on
    # a flat side), the one nearest A: a C far along the body from A would turn
    # about the line AB as the body twists, and the frame degenerates when it crosses
    near = np.flatnonzero(along2 >= 0.95 * along2.max())
    c = int(used[near[np.argmin(np.linalg.norm(P[near] - points[a], axis=1))]])
    shapes = [points] if target is None else [points, np.asarray(target, float)]
    if c in (a, b) or min(_sine(X, a, b, c) for X in shapes) < 10 * COLLINEAR_SINE:
        u = points[b] - points[a]
        u /= np.linalg.norm(u)
        off = P - points[a]
        dist = np.linalg.norm(off - np.outer(off @ u, u), axis=1)
        c = int(used[np.argmax(dist)])
    return a, b, c


def nearest_anchors(positions, points, candidates=None, k=8):
    """Vertices of ``points`` that stand in for three reference positions A, B, C.

    positions : (3, 3) float, A, B, C (e.g. vertices of a tet mesh); points : (n, 3);
    candidates : indices of ``points`` allowed (default all). Returns (a, b, c), distinct.
    A and B are the nearest candidates to their positions; C is, of the ``k`` candidates
    nearest its position, the one farthest from the line through A and B: positions off a
    line, inside a body near a flat side of it, would otherwise all land on that side's
    vertices along one line.
    """
    points = np.asarray(points, float)
    cand = np.arange(len(points)) if candidates is None else np.asarray(candidates, np.int64)
    tree = cKDTree(points[cand])
    out = []
    for j, pos in enumerate(np.asarray(positions, float)):
        _, idx = tree.query(pos, k=min(len(cand), k))
        near = [int(cand[i]) for i in np.atleast_1d(idx) if int(cand[i]) not in out]
        if j == 2:
            u = points[out[1]] - points[out[0]]
            u /= np.linalg.norm(u)
            off = points[near] - points[out[0]]
            near = [near[int(np.argmax(np.linalg.norm(off - np.outer(off @ u, u), axis=1)))]]
        out.append(near[0])
    return tuple(out)


def collinear(P):
    """Whether the points P (k, 3) lie on one line (within rounding)."""
    d = P - P[0]
    s = np.linalg.svd(d, compute_uv=False)
    return s.size < 2 or s[1] <= 1e-9 * max(s[0], 1e-300)


def _sine(X, a, b, c):
    ab, ac = X[b] - X[a], X[c] - X[a]
    return np.linalg.norm(np.cross(ab, ac)) / max(np.linalg.norm(ab) * np.linalg.norm(ac), 1e-300)


def still_tets(rest, tets, target, tolerance=STILL_TOLERANCE):
    """The largest set of tets that one rigid motion carries onto their target.

    rest, target : (n, 3) float; tets : (m, 4) int. Returns (m,) bool.

    Candidate motions: the rotation of the polar decomposition of one tet's
    deformation gradient with its centroid matched, for up to :data:`CANDIDATES`
    tets spread over the volume (farthest-point order from the centroid). A tet
    supports a motion when every one of its vertices lands within ``tolerance``
    times the tet's rms edge length of its target. The motion with the largest
    supporting volume wins (ties: the lower mean residual); the best few are
    refined by the least-squares rigid fit of their support.

    Why a fraction of each tet's size: residuals below ``tolerance * h`` at the four
    corners of a tet mean a deformation gradient within about ``tolerance`` (times a
    shape factor of the tet) of the candidate's rotation, i.e. a strain of that order.
    The test is thus a bound on strain, which does not depend on the model's scale or
    units, nor on the resolution of the tet mesh. 2% is a strain too small to see, and
    about the noise a fitted target tet mesh leaves in a part that is still on the
    surface; the choice is not critical (the bundled trunk's still base stays as still
    with anything from 0.5% to 10%). The reference points, chosen inside the support,
    then stray from one rigid motion by at most that fraction of a tet size, which is
    what bounds how far identical vertices move in between.
    """
    rest = np.asarray(rest, float)
    target = np.asarray(target, float)
    tets = np.asarray(tets, np.int64)
    used, local = np.unique(tets, return_inverse=True)
    local = local.reshape(tets.shape)
    X, Y = rest[used], target[used]
    PX, PY = X[local], Y[local]
    vol = np.abs(signed_volumes(X, local))
    edges = PX[:, [1, 2, 3, 2, 3, 3]] - PX[:, [0, 0, 0, 1, 1, 2]]
    h = np.sqrt(np.mean(np.einsum("mei,mei->me", edges, edges), axis=1))
    limit = tolerance * h

    solid = np.flatnonzero(vol > 1e-9 * h**3)  # a flat tet has no deformation gradient
    if len(solid) == 0:
        return np.zeros(len(tets), bool)
    # candidates and their first ranking on an evenly strided sample of the tets (all of
    # them on meshes of up to SAMPLE tets); the best few are then measured on every tet
    sample = solid[::-(-len(solid) // SAMPLE)]
    cand = sample[_spread(PX[sample].mean(axis=1), vol[sample], CANDIDATES)]
    R, d = _tet_motions(PX[cand], PY[cand])
    near, loc = np.unique(local[sample], return_inverse=True)
    score, resid, _ = _support(X[near], Y[near], loc.reshape(-1, 4), vol[sample], limit[sample], R, d)
    order = np.lexsort((np.arange(len(score)), resid, -score))[:REFINED]
    R, d = R[order], d[order]
    score, resid, mask = _support(X, Y, local, vol, limit, R, d)
    for _ in range(REFINE_ROUNDS):
        Rn, dn = _fit_motions(X, Y, local, vol, mask, R, d)
        sn, rn, mn = _support(X, Y, local, vol, limit, Rn, dn)
        better = (sn > score) | ((sn == score) & (rn < resid))
        if not np.any(better):
            break
        R[better], d[better], score[better], resid[better] = Rn[better], dn[better], sn[better], rn[better]
        mask[better] = mn[better]
    best = np.lexsort((np.arange(len(score)), resid, -score))[0]
    if score[best] <= 0:
        return np.zeros(len(tets), bool)
    return mask[best]


def _spread(centres, vol, k):
    """Indices of up to k tets in farthest-point order, from the tet nearest the centroid."""
    m = len(centres)
    if m <= k:
        return np.arange(m)
    w = vol / vol.sum() if vol.sum() > 0 else np.full(m, 1.0 / m)
    first = int(np.argmin(np.linalg.norm(centres - w @ centres, axis=1)))
    pick = np.empty(k, np.int64)
    pick[0] = first
    dist = np.linalg.norm(centres - centres[first], axis=1)
    for i in range(1, k):
        pick[i] = int(np.argmax(dist))
        dist = np.minimum(dist, np.linalg.norm(centres - centres[pick[i]], axis=1))
    return pick


def _tet_motions(PX, PY):
    """Rigid motion (R, d) of each tet: polar rotation of its deformation gradient, centroids matched."""
    DX = PX[:, 1:] - PX[:, :1]
    DY = PY[:, 1:] - PY[:, :1]
    F = np.swapaxes(inv3(DX) @ DY, 1, 2)  # DY^T = F DX^T
    R = polar_rotation(F)
    d = PY.mean(axis=1) - np.einsum("kij,kj->ki", R, PX.mean(axis=1))
    return R, d


def _chunks(k, size):
    step = max(1, int(4_000_000 // max(size, 1)))
    return [slice(i, min(i + step, k)) for i in range(0, k, step)]


def _ratios(X, Y, local, limit, R, d):
    """(k, m) largest vertex residual of each tet over its limit, per motion."""
    out = np.empty((len(R), len(local)))
    for s in _chunks(len(R), 4 * len(local) + 3 * len(X)):
        res = np.linalg.norm(X @ np.swapaxes(R[s], 1, 2) + d[s, None] - Y, axis=2)
        out[s] = res[:, local].max(axis=2) / limit
    return out


def _support(X, Y, local, vol, limit, R, d):
    """Per motion: supporting volume, mean residual ratio over the support, and the support."""
    ratio = _ratios(X, Y, local, limit, R, d)
    mask = ratio <= 1.0
    score = mask @ vol
    resid = np.where(score > 0, (np.where(mask, ratio, 0.0) @ vol) / np.maximum(score, 1e-300), np.inf)
    return score, resid, mask


def _fit_motions(X, Y, local, vol, mask, R, d):
    """Least-squares rigid motion of each support (vertices weighted by their tets' volume)."""
    R, d = R.copy(), d.copy()
    for k in range(len(R)):
        if not np.any(mask[k]):
            continue
        w = np.bincount(local[mask[k]].ravel(), np.repeat(vol[mask[k]], 4), minlength=len(X))
        W = w.sum()
        if W <= 0:
            continue
        cx, cy = w @ X / W, w @ Y / W
        H = ((Y - cy) * w[:, None]).T @ (X - cx)
        R[k] = polar_rotation(H)  # the rotation maximising tr(R^T H) (Kabsch)
        d[k] = cy - R[k] @ cx
    return R, d
