"""Normal-aware vertex clustering: a coarser copy of a surface for the tetrahedralization.

fTetWild's run time grows with the number of input triangles, and the solver needs tets at its
own (coarse) resolution, so the surface is first reduced. Vertices are grouped by grid cell and by
the direction they face, so that the two sides of a thin part, or two parts that touch, keep
separate vertices; each group becomes one point placed where it keeps the surface where it was
(quadric error), and the triangles that collapse or double up are removed.
"""

import numpy as np

from .meshes import unique_rows, vertex_normals

__all__ = ["cluster_vertices", "merge_duplicate_faces"]


def cluster_vertices(points, faces, cell):
    """The surface with its vertices clustered in cells of size ``cell``.

    Vertices are grouped by the grid cell of size ``cell`` they fall in and by the dominant
    signed axis of their area-weighted normal (6 bins), so that the two sides of a thin part,
    or two parts that touch, keep separate vertices. Each cluster is replaced by one point
    (:func:`_cluster_positions`: quadric-error optimal, which keeps the surface where it was
    instead of shrinking it like the mean would); collapsed and duplicate triangles are removed.

    Parameters
    ----------
    points : (n, 3) float64
    faces : (f, 3) int
    cell : float
        Edge length of the grid cells.

    Returns
    -------
    points : (q, 3) float64, every one used by a face.
    faces : (g, 3) int64, no collapsed triangle, none twice (see :func:`merge_duplicate_faces`).
    """
    fn = np.cross(points[faces[:, 1]] - points[faces[:, 0]],
                  points[faces[:, 2]] - points[faces[:, 0]])
    vn, _ = vertex_normals(points, faces)
    axis = np.argmax(np.abs(vn), axis=1)
    sign = vn[np.arange(len(points)), axis] >= 0
    cells = np.floor((points - points.min(axis=0)) / cell).astype(np.int64)
    key = np.column_stack([cells, axis * 2 + sign])
    _, inverse = unique_rows(key, return_inverse=True)
    q = _cluster_positions(points, faces, fn, inverse, cell)
    g = inverse[faces]
    keep = (g[:, 0] != g[:, 1]) & (g[:, 1] != g[:, 2]) & (g[:, 0] != g[:, 2])
    g = merge_duplicate_faces(g[keep])
    used = np.unique(g)
    remap = np.full(len(q), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return q[used], remap[g]


def merge_duplicate_faces(g):
    """Triangles on the same three vertices, counted by orientation.

    Opposite pairs cancel (they add nothing to the winding number that decides inside from
    outside), copies merge. Keeps the first of each surviving group, in order.

    g : (f, 3) int. Returns (h, 3) int, h <= f.
    """
    if len(g) == 0:
        return g
    a, b, c = g[:, 0], g[:, 1], g[:, 2]
    inversions = (a > b).astype(int) + (a > c) + (b > c)
    sign = np.where(inversions % 2 == 0, 1, -1)
    _, first, group = unique_rows(np.sort(g, axis=1), return_index=True, return_inverse=True)
    net = np.bincount(group, weights=sign, minlength=len(first))
    # a representative with the net orientation: the first face of that sign in the group
    order = np.lexsort((np.arange(len(g)), -sign * np.sign(net[group])))
    groups, at = np.unique(group[order], return_index=True)   # first in order per group
    rep = np.empty(len(first), dtype=np.int64)
    rep[groups] = order[at]
    keep = rep[net != 0]
    return g[np.sort(keep)]


def _cluster_positions(points, faces, fn, inverse, cell):
    """Position of each cluster minimizing the summed squared distance to the planes of its
    vertices' triangles (quadric error, Lindstrom 2000), in the subspace the quadric constrains
    (other directions: the mean of the cluster's vertices), kept within one cell of that mean.

    points : (n, 3); faces : (f, 3) int; fn : (f, 3) face cross products; inverse : (n,) int
    cluster of each vertex (0..c-1). Returns (c, 3) float64.
    """
    c = int(inverse.max()) + 1
    count = np.bincount(inverse, minlength=c)
    mean = np.column_stack([np.bincount(inverse, weights=points[:, d], minlength=c)
                            for d in range(3)]) / count[:, None]
    area2 = np.linalg.norm(fn, axis=1)
    ok = area2 > 0
    n = np.zeros_like(fn)
    n[ok] = fn[ok] / area2[ok, None]
    off = -np.einsum("ij,ij->i", n, points[faces[:, 0]])
    w = 0.5 * area2
    # per-face quadric terms A = w n n^T (6 unique entries), b = w d n
    pairs = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
    fa = np.column_stack([w * n[:, i] * n[:, j] for i, j in pairs])
    fb = (w * off)[:, None] * n
    terms = np.hstack([fa, fb])                            # (f, 9)
    acc = np.zeros((c, 9))
    for k in range(3):
        cl = inverse[faces[:, k]]
        for j in range(9):
            acc[:, j] += np.bincount(cl, weights=terms[:, j], minlength=c)
    a = np.empty((c, 3, 3))
    for col, (i, j) in enumerate(pairs):
        a[:, i, j] = a[:, j, i] = acc[:, col]
    b = acc[:, 6:]
    evals, evecs = np.linalg.eigh(a)
    keep = evals > 1e-3 * evals[:, -1:].clip(min=1e-300)
    rhs = -b - np.einsum("cij,cj->ci", a, mean)
    coef = np.einsum("cji,cj->ci", evecs, rhs)
    coef = np.where(keep, coef / np.where(keep, evals, 1.0), 0.0)
    step = np.einsum("cij,cj->ci", evecs, coef)
    length = np.linalg.norm(step, axis=1)
    too_far = length > cell
    step[too_far] *= (cell / length[too_far])[:, None]
    return mean + step
