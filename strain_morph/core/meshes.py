"""Procedural tet meshes with closed-form deformations (tests, benchmarks, demos).

Also the mesh helpers they and the core need: :func:`orient_tets`, :func:`boundary_faces`,
:func:`vertex_normals`, :func:`face_pieces` and :func:`split_at_joints`.
"""

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .strain import signed_volumes

#: Six tetrahedra filling the unit cube (Kuhn subdivision), all sharing the 0-7 diagonal.
_KUHN = np.array([[0, 1, 3, 7], [0, 1, 5, 7], [0, 2, 3, 7],
                  [0, 2, 6, 7], [0, 4, 5, 7], [0, 4, 6, 7]])


def box_tets(shape, size=(1.0, 1.0, 1.0)):
    """A structured tet mesh of a box.

    shape : (nx, ny, nz) cells per axis; size : (3,) edge lengths.
    Returns points (p, 3) with p = (nx+1)(ny+1)(nz+1), tets (6 nx ny nz, 4) int64,
    with the box spanning [0, size] and consistent Kuhn subdivision (conforming).
    """
    nx, ny, nz = shape
    g = np.stack(np.meshgrid(*(np.linspace(0, s, k + 1) for s, k in zip(size, shape)),
                             indexing="ij"), axis=-1)
    points = g.reshape(-1, 3)
    vid = np.arange(len(points)).reshape(nx + 1, ny + 1, nz + 1)
    corners = np.stack([vid[i:i + nx, j:j + ny, k:k + nz].ravel()
                        for i in (0, 1) for j in (0, 1) for k in (0, 1)], axis=1)
    # corner c = 4 i + 2 j + k for offsets (i, j, k)
    tets = corners[:, _KUHN].reshape(-1, 4)
    return points, tets.astype(np.int64)


def twist(points, angle, axis=0):
    """Twist ``points`` about the line through the cross-section centre along ``axis``.

    The rotation grows linearly from 0 at the minimum to ``angle`` at the maximum
    coordinate along ``axis``. Returns (n, 3).
    """
    p = np.asarray(points, float)
    lo, hi = p[:, axis].min(), p[:, axis].max()
    a = angle * (p[:, axis] - lo) / (hi - lo)
    j, k = [d for d in range(3) if d != axis]
    cj = 0.5 * (p[:, j].min() + p[:, j].max())
    ck = 0.5 * (p[:, k].min() + p[:, k].max())
    u, v = p[:, j] - cj, p[:, k] - ck
    out = p.copy()
    out[:, j] = cj + np.cos(a) * u - np.sin(a) * v
    out[:, k] = ck + np.sin(a) * u + np.cos(a) * v
    return out


def bend(points, angle, axis=0, normal=1):
    """Bend ``points`` into a circular arc of total ``angle`` (radians), lengths kept.

    The bar runs along ``axis``; it curls towards +``normal``. The neutral line
    is the cross-section centre. Returns (n, 3).
    """
    p = np.asarray(points, float)
    lo, hi = p[:, axis].min(), p[:, axis].max()
    length = hi - lo
    c = 0.5 * (p[:, normal].min() + p[:, normal].max())
    radius = length / angle
    s = p[:, axis] - lo
    h = p[:, normal] - c  # offset towards the centre of curvature is +normal
    theta = s / radius
    out = p.copy()
    out[:, axis] = lo + (radius - h) * np.sin(theta)
    out[:, normal] = c + radius - (radius - h) * np.cos(theta)
    return out


def orient_tets(points, tets):
    """Tets with vertices 1 and 2 swapped where their signed volume in ``points`` is negative.

    points : (n, 3); tets : (m, 4) int. Returns a new (m, 4) array, every signed volume >= 0.
    """
    tets = np.array(tets, dtype=np.int64, copy=True)
    neg = signed_volumes(np.asarray(points, float), tets) < 0
    tets[neg] = tets[neg][:, [0, 2, 1, 3]]
    return tets


def unique_rows(rows, *, return_index=False, return_inverse=False, return_counts=False):
    """``np.unique(rows, axis=0, ...)`` for integer rows (k, c), through one int64 key per row.

    The rows, shifted to start at 0 per column, are numbered in mixed radix (lexicographic,
    as ``unique(axis=0)`` orders them), so the answer is the same; ``unique(axis=0)`` sorts a
    structured view instead, several times slower, and holds the GIL all that time. Falls
    back to it when the key would not fit. Returns what ``np.unique`` returns for the same
    flags (unique rows (u, c), then index (u,), inverse (k,), counts (u,) as asked).
    """
    rows = np.asarray(rows, np.int64)
    if rows.ndim != 2 or len(rows) == 0:
        return np.unique(rows, axis=0, return_index=return_index,
                         return_inverse=return_inverse, return_counts=return_counts)
    low = rows.min(axis=0)
    dims = rows.max(axis=0) - low + 1
    if np.prod(dims.astype(float)) >= 2.0 ** 62:
        out = np.unique(rows, axis=0, return_index=return_index,
                        return_inverse=return_inverse, return_counts=return_counts)
        if return_inverse:  # the same flat (k,) inverse whatever numpy's version
            out = list(out)
            out[1 + return_index] = out[1 + return_index].ravel()
            out = tuple(out)
        return out
    key = np.ravel_multi_index((rows - low).T, dims)
    _, first, inverse, counts = np.unique(key, return_index=True, return_inverse=True,
                                          return_counts=True)
    out = [rows[first]]
    if return_index:
        out.append(first)
    if return_inverse:
        out.append(inverse.ravel())
    if return_counts:
        out.append(counts)
    return out[0] if len(out) == 1 else tuple(out)


def boundary_faces(tets):
    """Outward boundary triangles of a positively oriented tet mesh.

    tets : (m, 4) int. Returns (f, 3) int64 triangles, counter-clockwise seen from outside,
    in a deterministic order (that of their tets).
    """
    local = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])
    F = np.asarray(tets)[:, local].reshape(-1, 3)
    _, first, count = unique_rows(np.sort(F, axis=1), return_index=True, return_counts=True)
    return F[np.sort(first[count == 1])].astype(np.int64)


def vertex_areas(points, faces):
    """(n,) each vertex's share of the surface's area: a third of each triangle's area to each
    of its corners (points (n, 3), faces (f, 3)); vertices in no triangle get 0."""
    P = np.asarray(points, float)[faces]
    area = 0.5 * np.linalg.norm(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)
    return np.bincount(np.asarray(faces).ravel(), np.repeat(area / 3.0, 3), len(points))


def vertex_normals(points, faces):
    """Area-weighted unit vertex normals of a triangle surface.

    points : (n, 3) float; faces : (f, 3) int. Each vertex gets the sum of its triangles'
    cross products (twice their areas times their unit normals), normalized. Returns
    normals (n, 3) float64 and ok (n,) bool: False where that sum is zero (a vertex in no
    triangle, or only in degenerate ones), whose normal is left (0, 0, 0).
    """
    points = np.asarray(points, dtype=np.float64)
    faces = np.asarray(faces)
    fn = np.cross(points[faces[:, 1]] - points[faces[:, 0]],
                  points[faces[:, 2]] - points[faces[:, 0]])
    corners = faces.T.ravel()                       # every face's first corner, then second, third
    weights = np.tile(fn, (3, 1))
    vn = np.column_stack([np.bincount(corners, weights=weights[:, d], minlength=len(points))
                          for d in range(3)])
    ln = np.linalg.norm(vn, axis=1)
    ok = ln > 0
    vn[ok] /= ln[ok, None]
    return vn, ok


def face_pieces(tets):
    """Pieces of a tet mesh joined through shared triangles: (count, label (m,) int).

    tets : (m, 4) int. Two tets are in one piece when a chain of tets, each sharing a
    triangle with the next, joins them; tets that meet only at a vertex or an edge are in
    different pieces (the strain of the tets does not fix how one turns about the other).
    """
    tets = np.asarray(tets, np.int64)
    m = len(tets)
    if m == 0:
        return 0, np.zeros(0, np.int64)
    tri = np.sort(tets[:, [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]]].reshape(-1, 3), axis=1)
    _, which = unique_rows(tri, return_inverse=True)
    incidence = coo_matrix((np.ones(4 * m), (np.repeat(np.arange(m), 4), which.ravel())),
                           shape=(m, int(which.max()) + 1)).tocsr()
    return connected_components(incidence @ incidence.T, directed=False)


def split_at_joints(points, tets):
    """The tet mesh with every vertex shared by several face pieces (:func:`face_pieces`)
    copied once per piece, so that pieces meeting only at a vertex or an edge no longer share
    a vertex (each then gets a rigid frame of its own).

    points : (p, 3); tets : (m, 4) int, every vertex used. Returns (points (q, 3) with
    q >= p, tets (m, 4)); the tets keep their order, the vertices are renumbered piece by
    piece.
    """
    tets = np.asarray(tets, np.int64)
    count, label = face_pieces(tets)
    if count <= 1:
        return points, tets
    p = len(points)
    pair = (label[:, None] * p + tets).ravel()       # (piece, vertex) of every corner
    used, new = np.unique(pair, return_inverse=True)
    return np.ascontiguousarray(points[used % p]), new.reshape(tets.shape)
