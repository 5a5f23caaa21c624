"""Embed points (a dense surface) in a tet mesh by barycentric coordinates.

Every query point gets the tetrahedron that contains it, or, for points outside the tet mesh
(fTetWild's boundary lies within an envelope of the input surface, not on it), the tetrahedron
nearest to it. Its barycentric coordinates are never clamped, so ::

    (bary[:, :, None] * tet_points[tets[tet_index]]).sum(1) == points

up to rounding, and the same coordinates applied to deformed tet positions carry the points along
(``apply_embedding``): dense surfaces ride on coarse tets.

Search (vectorized over points, exact): containment is tested on the tets whose bounding sphere
(centroid, largest centroid-to-corner distance) holds the point, found with k-d trees over the
centroids (nearest 8 first, then by tet size class). For points in no tet, the nearest point of
the tet mesh lies on its boundary surface: the nearest boundary triangle is found the same way
over boundary-triangle centroids, and its tet taken (see ``_nearest_tets`` for the tie rule).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from .checks import check_cells
from .errors import MorphError
from .meshes import unique_rows
from .strain import cofactor3, edge_matrix, inv3

__all__ = ["embed_points", "apply_embedding", "barycentric"]

_FIRST_ROUND = 8          # nearest candidates tried first
_MAX_PAIRS = 200_000      # point-candidate pairs tested at once (bounds memory)
_RADIUS_CLASSES = 4       # tet size classes (bounding radius halving) in the containment search
_TIE = 1.0                # outside points: boundary triangles within (1 + _TIE) x the nearest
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
    tets = check_cells(tets, len(tet_points), 4, name="tets", cell="tetrahedron", distinct=False)
    if not (np.isfinite(points).all() and np.isfinite(tet_points).all()):
        raise MorphError("points and tet vertices must be finite (no NaN or infinity)")
    n = len(points)
    if n == 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 4))

    x = tet_points[tets]                                  # (m, 4, 3)
    inverse, singular = _inverse_edge_matrices(x)
    tet_index = _containing_tets(points, x, inverse, singular)
    outside = np.flatnonzero(tet_index < 0)
    if len(outside):
        tet_index[outside] = _nearest_tets(points[outside], tets, x, inverse, singular)
    bary = _barycentric(points, tet_index, x, inverse, singular)
    return tet_index, bary


def barycentric(points, corners, inverse=None):
    """Barycentric coordinates of points in given tetrahedra (not clamped).

    points : (n, 3); corners : (n, 4, 3); inverse : (n, 3, 3) inverses of the edge
    matrices ``[x1-x0, x2-x0, x3-x0]`` when already at hand. One step of iterative
    refinement follows the solve. Returns (n, 4), rows sum to 1 (not finite for a flat tet).
    """
    E = edge_matrix(corners)
    if inverse is None:
        with np.errstate(divide="ignore", invalid="ignore"):
            inverse = inv3(E)
    r = points - corners[:, 0]
    lam = np.einsum("nij,nj->ni", inverse, r)
    lam += np.einsum("nij,nj->ni", inverse, r - np.einsum("nij,nj->ni", E, lam))
    return np.concatenate([1.0 - lam.sum(axis=1, keepdims=True), lam], axis=1)


def apply_embedding(tet_index, bary, tets, positions):
    """Positions of embedded points for given tet-vertex positions.

    tet_index : (n,) int, bary : (n, 4) float (from ``embed_points``), tets : (m, 4) int,
    positions : (p, 3) or (k, p, 3) float tet-vertex positions. Returns (n, 3) or (k, n, 3).
    """
    positions = np.asarray(positions, dtype=np.float64)
    corners = np.asarray(tets)[np.asarray(tet_index)]      # (n, 4)
    return np.einsum("nj,...njd->...nd", np.asarray(bary, dtype=np.float64),
                     positions[..., corners, :])


def embedding_matrix(tet_index, bary, tets, p):
    """The embedding as a sparse matrix E (n, p), ``E @ positions`` the embedded points of
    tet-vertex positions (p, 3) (:func:`apply_embedding`) in one sparse product.

    tet_index : (n,) int, bary : (n, 4) float (from ``embed_points``), tets : (m, 4) int.
    """
    n = len(tet_index)
    cols = np.asarray(tets)[np.asarray(tet_index)].ravel()
    return sp.csr_matrix((np.asarray(bary, np.float64).ravel(), (np.repeat(np.arange(n), 4), cols)),
                         shape=(n, p))


# --------------------------------------------------------------------------------------------


def _inverse_edge_matrices(x):
    """Inverse of [x1-x0, x2-x0, x3-x0] per tet (m, 3, 3), and a mask of singular tets."""
    edges = x[:, 1:] - x[:, :1]                      # rows x1-x0, x2-x0, x3-x0
    rows = cofactor3(edges)                          # = det * inverse of the edge matrix
    det = np.einsum("ij,ij->i", edges[:, 0], rows[:, 0])
    scale = np.linalg.norm(edges, axis=2).max(axis=1) ** 3
    singular = np.abs(det) <= 1e-14 * scale
    safe = np.where(singular, 1.0, det)
    return rows / safe[:, None, None], singular


def _containing_tets(points, x, inverse, singular):
    """Index of a tet containing each point, -1 where none does. (n,) int64.

    A tet contains p only if p lies in its bounding sphere (centroid c_j, radius r_j = largest
    centroid-to-corner distance). First the ``_FIRST_ROUND`` nearest centroids are tested;
    the remaining points test every tet whose bounding sphere holds them. To keep that candidate
    set small where tet sizes vary, tets are grouped by radius (classes halving from the
    largest), each class with its own k-d tree searched within its largest radius.
    """
    n, m = len(points), len(x)
    centroids = x.mean(axis=1)
    radii = np.sqrt(((x - centroids[:, None]) ** 2).sum(-1)).max(axis=1)
    found = np.full(n, -1, dtype=np.int64)

    k = min(_FIRST_ROUND, m)
    dist_c, cand = cKDTree(centroids).query(points, k=k)
    cand = cand.reshape(n, k)
    hit_rows, hit_tets = _first_containing(points, np.arange(n), cand,
                                           dist_c.reshape(n, k) <= radii[cand],
                                           x, inverse, singular)
    found[hit_rows] = hit_tets
    if k == m:
        return found
    ratio = radii.max() / np.maximum(radii, 1e-300)
    klass = np.minimum(np.floor(np.log2(ratio)), _RADIUS_CLASSES - 1).astype(np.int64)
    for c in range(_RADIUS_CLASSES - 1, -1, -1):          # smallest tets (the most) first
        todo = np.flatnonzero(found < 0)
        sel = np.flatnonzero(klass == c)
        if len(todo) == 0:
            break
        if len(sel) == 0:
            continue
        tree = cKDTree(centroids[sel])
        reach = float(radii[sel].max()) * (1 + 1e-12)
        count = tree.query_ball_point(points[todo], reach, return_length=True)
        has = count > 0
        for idx, kk in _buckets(todo[has], count[has], len(sel)):
            dist_c, local = tree.query(points[idx], k=kk, distance_upper_bound=reach)
            local = local.reshape(len(idx), kk)
            valid = local < len(sel)
            cand = sel[np.where(valid, local, 0)]
            near = valid & (dist_c.reshape(len(idx), kk) <= radii[cand])
            hit_rows, hit_tets = _first_containing(points, idx, cand, near, x, inverse,
                                                   singular)
            found[hit_rows] = hit_tets
    return found


def _buckets(idx, count, limit):
    """Split points idx by their candidate count into groups of similar size (bounded memory).

    Yields (indices, k) with k >= every count in the group (k <= limit)."""
    count = np.maximum(np.asarray(count, dtype=np.int64), 1)
    level = np.ceil(np.log2(count)).astype(np.int64)
    for lv in np.unique(level):
        sel = idx[level == lv]
        kk = int(min(2 ** lv, limit))
        chunk = max(1, _MAX_PAIRS // kk)
        for s in range(0, len(sel), chunk):
            yield sel[s:s + chunk], kk


def _first_containing(points, idx, cand, mask, x, inverse, singular):
    """For points idx and candidates cand (q, k) where mask: rows with a containing tet.

    Returns (point indices, tet indices)."""
    r, c = np.nonzero(mask & ~singular[cand])
    if len(r) == 0:
        return idx[:0], idx[:0]
    t = cand[r, c]
    p = points[idx[r]]
    lam = np.einsum("qij,qj->qi", inverse[t], p - x[t, 0])
    inside = np.minimum(1.0 - lam.sum(-1), lam.min(-1)) >= -_INSIDE_TOL
    r, t = r[inside], t[inside]
    rows, first = np.unique(r, return_index=True)
    return idx[rows], t[first]


_LOCAL_FACES = np.array([[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]])


def _boundary_faces(tets):
    """Faces used by exactly one tet: (b,) owning tet and (b,) local face number (0..3)."""
    faces = np.sort(tets[:, _LOCAL_FACES].reshape(-1, 3), axis=1)
    _, inverse, counts = unique_rows(faces, return_inverse=True, return_counts=True)
    once = np.flatnonzero(counts[inverse.ravel()] == 1)
    return once // 4, once % 4


def _nearest_tets(points, tets, x, inverse, singular):
    """Nearest tet to each point lying outside all tets. (q,) int64.

    Outside the tet mesh, the nearest point of the union of tets lies on its boundary surface,
    so the nearest tet owns the nearest boundary triangle. An upper bound u on that distance
    comes from the ``_FIRST_ROUND`` nearest triangle centroids; then every boundary triangle
    whose bounding sphere comes within (1 + _TIE) u is measured exactly. Among the triangles
    within (1 + _TIE) of the nearest distance (several tets share an edge or a vertex, and the
    nearest may be a sliver) the owning tet needing the least extrapolation (largest minimum
    barycentric coordinate) is taken: it reproduces the point with the smallest weights.
    """
    owner, face = _boundary_faces(tets)
    tri = x[owner[:, None], _LOCAL_FACES[face]]            # (b, 3, 3)
    b = len(tri)
    cent = tri.mean(axis=1)
    radii = np.sqrt(((tri - cent[:, None]) ** 2).sum(-1)).max(axis=1)
    r_max = float(radii.max())
    tree = cKDTree(cent)
    q = len(points)

    k = min(_FIRST_ROUND, b)
    _, cand = tree.query(points, k=k)
    cand = cand.reshape(q, k)
    t = tri[cand.ravel()]
    d = np.sqrt(_point_triangle_dist2(np.repeat(points, k, axis=0), t[:, 0], t[:, 1], t[:, 2]))
    bound = d.reshape(q, k).min(axis=1) * (1.0 + _TIE) * (1 + 1e-12) + 1e-300

    result = np.full(q, -1, dtype=np.int64)
    count = tree.query_ball_point(points, bound + r_max, return_length=True)
    for idx, kk in _buckets(np.arange(q), count, b):
        dist_c, cand = tree.query(points[idx], k=kk,
                                  distance_upper_bound=float((bound[idx] + r_max).max()))
        cand = cand.reshape(len(idx), kk)
        valid = cand < b
        cand = np.where(valid, cand, 0)
        near = valid & (dist_c.reshape(len(idx), kk) - radii[cand] <= bound[idx, None])
        r, c = np.nonzero(near)
        tr = tri[cand[r, c]]
        d = np.full(near.shape, np.inf)
        d[r, c] = np.sqrt(_point_triangle_dist2(points[idx[r]], tr[:, 0], tr[:, 1], tr[:, 2]))
        best = d.min(axis=1)
        close = near & (d <= best[:, None] * (1.0 + _TIE) + 1e-300)
        # tie-break: the owning tet with the largest minimum barycentric coordinate
        r, c = np.nonzero(close)
        tt = owner[cand[r, c]]
        lam = np.einsum("qij,qj->qi", inverse[tt], points[idx[r]] - x[tt, 0])
        score = np.full(near.shape, -np.inf)
        score[r, c] = np.where(singular[tt], -np.inf, np.minimum(1.0 - lam.sum(-1), lam.min(-1)))
        j = np.argmax(score, axis=1)
        rows = np.arange(len(idx))
        j = np.where(np.isfinite(score[rows, j]), j, np.argmin(d, axis=1))
        result[idx] = owner[cand[rows, j]]
    return result


def _barycentric(p, tet_index, x, inverse, singular):
    """:func:`barycentric` in the tets ``tet_index``; the nearest corner for a flat tet."""
    xt = x[tet_index]
    bary = barycentric(p, xt, inverse[tet_index])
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
