"""Embed points (a dense surface) in a tet mesh by barycentric coordinates.

Every query point gets the tetrahedron that contains it, or, for points outside the tet mesh
(fTetWild's boundary lies within an envelope of the input surface, not on it), the tetrahedron
nearest to it. Its barycentric coordinates are never clamped, so ::

    (bary[:, :, None] * tet_points[tets[tet_index]]).sum(1) == points

up to rounding, and the same coordinates applied to deformed tet positions carry the points along
(``apply_embedding``): dense surfaces ride on coarse tets.

Search: a k-d tree over tet centroids gives candidate tets in rounds of growing size; a point is
settled once no tet outside its candidates can be nearer than the best one found (any tet within
distance d of a point has its centroid within d + r_max, r_max the largest centroid-to-vertex
distance).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .errors import MorphError

__all__ = ["embed_points", "apply_embedding"]

_FIRST_ROUND = 8          # candidate tets per point in the first round (x4 each further round)
_MAX_PAIRS = 2_000_000    # point-tet pairs tested at once (bounds memory)
_INSIDE_TOL = 1e-12


def embed_points(points, tet_points, tets):
    """Barycentric coordinates of points in a tet mesh.

    Parameters
    ----------
    points : (n, 3) float
        Query points.
    tet_points : (p, 3) float
        Tet-mesh vertex positions.
    tets : (m, 4) int
        Tetrahedra (indices into ``tet_points``); orientation does not matter.

    Returns
    -------
    tet_index : (n,) int64
        The containing tetrahedron, or the nearest one for points outside the tet mesh.
    bary : (n, 4) float64
        Barycentric coordinates in ``tets[tet_index]``; they sum to 1 and reproduce the points
        exactly; some are negative for points outside.
    """
    points = np.asarray(points, dtype=np.float64)
    tet_points = np.asarray(tet_points, dtype=np.float64)
    tets = np.asarray(tets)
    if points.ndim != 2 or points.shape[1] != 3:
        raise MorphError(f"points must have shape (n, 3), got {points.shape}")
    if tet_points.ndim != 2 or tet_points.shape[1] != 3:
        raise MorphError(f"tet_points must have shape (p, 3), got {tet_points.shape}")
    if tets.ndim != 2 or tets.shape[1] != 4 or len(tets) == 0:
        raise MorphError(f"tets must be a non-empty (m, 4) array, got {tets.shape}")
    tets = tets.astype(np.int64)
    if tets.min() < 0 or tets.max() >= len(tet_points):
        raise MorphError("tets refer to vertices that tet_points does not have")
    if not (np.isfinite(points).all() and np.isfinite(tet_points).all()):
        raise MorphError("points and tet vertices must be finite (no NaN or infinity)")
    n = len(points)
    if n == 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 4))

    x = tet_points[tets]                                  # (m, 4, 3)
    centroids = x.mean(axis=1)
    r_max = float(np.sqrt(((x - centroids[:, None]) ** 2).sum(-1)).max())
    inverse, singular = _inverse_edge_matrices(x)
    tree = cKDTree(centroids)

    best_tet = np.full(n, -1, dtype=np.int64)
    best_dist = np.full(n, np.inf)
    todo = np.arange(n)
    m = len(tets)
    k = _FIRST_ROUND
    while len(todo):
        k = min(k, m)
        chunk = max(1, _MAX_PAIRS // k)
        settled = np.zeros(len(todo), dtype=bool)
        for s in range(0, len(todo), chunk):
            idx = todo[s:s + chunk]
            if k == m:
                cand = np.broadcast_to(np.arange(m), (len(idx), m))
                radius = np.full(len(idx), np.inf)
            else:
                dist_c, cand = tree.query(points[idx], k=k)
                cand = cand.reshape(len(idx), k)
                radius = dist_c.reshape(len(idx), k)[:, -1]
            d = _distance_to_tets(points[idx], cand, x, inverse, singular)
            j = np.argmin(d, axis=1)
            rows = np.arange(len(idx))
            best_dist[idx] = d[rows, j]
            best_tet[idx] = cand[rows, j]
            # settled: no tet beyond the k-th centroid can be nearer than the best one found
            settled[s:s + chunk] = best_dist[idx] + r_max <= radius
        todo = todo[~settled]
        k *= 4

    bary = _barycentric(points, best_tet, x, inverse, singular)
    return best_tet, bary


def apply_embedding(tet_index, bary, tets, positions):
    """Positions of embedded points for given tet-vertex positions.

    tet_index : (n,) int, bary : (n, 4) float (from ``embed_points``), tets : (m, 4) int,
    positions : (p, 3) or (k, p, 3) float tet-vertex positions. Returns (n, 3) or (k, n, 3).
    """
    positions = np.asarray(positions, dtype=np.float64)
    corners = np.asarray(tets)[np.asarray(tet_index)]      # (n, 4)
    return np.einsum("nj,...njd->...nd", np.asarray(bary, dtype=np.float64),
                     positions[..., corners, :])


# --------------------------------------------------------------------------------------------


def _inverse_edge_matrices(x):
    """Inverse of [x1-x0, x2-x0, x3-x0] per tet (m, 3, 3), and a mask of singular tets."""
    a, b, c = x[:, 1] - x[:, 0], x[:, 2] - x[:, 0], x[:, 3] - x[:, 0]
    rows = np.stack([np.cross(b, c), np.cross(c, a), np.cross(a, b)], axis=1)   # (m, 3, 3)
    det = np.einsum("ij,ij->i", a, rows[:, 0])
    scale = np.maximum.reduce([np.linalg.norm(v, axis=1) for v in (a, b, c)]) ** 3
    singular = np.abs(det) <= 1e-14 * scale
    safe = np.where(singular, 1.0, det)
    return rows / safe[:, None, None], singular


def _distance_to_tets(p, cand, x, inverse, singular):
    """Distance from p (q, 3) to each candidate tet cand (q, k): 0 inside. Returns (q, k)."""
    q, k = cand.shape
    pp = np.broadcast_to(p[:, None, :], (q, k, 3))
    xc = x[cand]                                           # (q, k, 4, 3)
    lam = np.einsum("qkij,qkj->qki", inverse[cand], pp - xc[:, :, 0])
    l0 = 1.0 - lam.sum(-1)
    inside = (np.minimum(l0, lam.min(-1)) >= -_INSIDE_TOL) & ~singular[cand]
    dist = np.zeros((q, k))
    out = ~inside
    if out.any():
        po = pp[out]
        xo = xc[out]                                       # (o, 4, 3)
        d2 = np.full(len(po), np.inf)
        for f in ((1, 2, 3), (0, 2, 3), (0, 1, 3), (0, 1, 2)):
            d2 = np.minimum(d2, _point_triangle_dist2(po, xo[:, f[0]], xo[:, f[1]], xo[:, f[2]]))
        dist[out] = np.sqrt(d2)
    return dist


def _barycentric(p, tet_index, x, inverse, singular):
    xt = x[tet_index]
    inv = inverse[tet_index]
    r = p - xt[:, 0]
    lam = np.einsum("nij,nj->ni", inv, r)
    # one step of iterative refinement: recompute the residual of the reconstruction
    e = np.stack([xt[:, 1] - xt[:, 0], xt[:, 2] - xt[:, 0], xt[:, 3] - xt[:, 0]], axis=2)
    res = r - np.einsum("nij,nj->ni", e, lam)
    lam = lam + np.einsum("nij,nj->ni", inv, res)
    bary = np.column_stack([1.0 - lam.sum(1), lam])
    bad = singular[tet_index]
    if bad.any():
        # a degenerate tet can still be the nearest one: use its nearest vertex
        nearest = np.argmin(((xt[bad] - p[bad, None]) ** 2).sum(-1), axis=1)
        b = np.zeros((bad.sum(), 4))
        b[np.arange(len(b)), nearest] = 1.0
        bary[bad] = b
    return bary


def _point_triangle_dist2(p, a, b, c):
    """Squared distance from points p to triangles (a, b, c), all (o, 3) (Ericson 5.1.5)."""
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        # default: interior of the face
        denom = va + vb + vc
        v = vb / denom
        w = vc / denom
        closest = a + ab * v[:, None] + ac * w[:, None]
        # edge bc
        m = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        closest = np.where(m[:, None], b + (c - b) * t[:, None], closest)
        # edge ac
        m2 = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        t = d2 / (d2 - d6)
        closest = np.where(m2[:, None], a + ac * t[:, None], closest)
        # edge ab
        m3 = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        t = d1 / (d1 - d3)
        closest = np.where(m3[:, None], a + ab * t[:, None], closest)
    # vertex regions
    closest = np.where(((d6 >= 0) & (d5 <= d6))[:, None], c, closest)
    closest = np.where(((d3 >= 0) & (d4 <= d3))[:, None], b, closest)
    closest = np.where(((d1 <= 0) & (d2 <= 0))[:, None], a, closest)
    diff = p - closest
    d2out = np.einsum("ij,ij->i", diff, diff)
    # degenerate triangles (zero area) produce NaN above: fall back to the nearest vertex
    bad = ~np.isfinite(d2out)
    if bad.any():
        d2out[bad] = np.min([((p[bad] - v_) ** 2).sum(-1) for v_ in (a[bad], b[bad], c[bad])],
                            axis=0)
    return d2out
