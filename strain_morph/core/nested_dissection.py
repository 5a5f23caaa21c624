"""Geometric nested dissection: an elimination order for the matrices of a tet mesh.

Cut the vertices in two at the median along the direction, of the three principal axes and
the three coordinate axes, whose separator is smallest: the vertices of one side that touch
the other (the smaller of the two layers). Number the two parts first,
each ordered the same way recursively, and the separator last: eliminating a part then never
fills in across the cut (George 1973; Gilbert, Miller and Teng 1998 for the geometric cut).
On large, thick meshes this gives less fill than minimum degree (a 12^3 grid of tets: a sixth
less; the 19,125-vertex rod of the benchmarks: 6% less than SuperLU's, its LUs 13% faster, and
30% less than CHOLMOD's, 27 against 38 million entries, its Cholesky factorizations twice as
fast); on thin ones minimum degree can be much better, so the solver keeps whichever fills
less.
"""

import numpy as np
import scipy.sparse as sp

__all__ = ["nested_dissection"]

#: Parts of at most this many vertices are numbered as they come.
LEAF = 16


def nested_dissection(points, tets, leaf=LEAF):
    """Vertex elimination order of a tet mesh by geometric nested dissection.

    points : (n, 3) float; tets : (m, 4) int.
    Returns order : (n,) int64, a permutation of range(n): ``order[k]`` is eliminated k-th.
    """
    points = np.asarray(points, float)
    n = len(points)
    tets = np.asarray(tets, np.int64)
    rows = np.repeat(tets, 4, axis=1).ravel()
    cols = np.tile(tets, (1, 4)).ravel()
    adjacency = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    out = []
    _dissect(points, np.arange(n), adjacency, max(1, int(leaf)), out)
    return np.asarray(out, np.int64)


def _axes(p):
    """The cut directions tried for the points p (k, 3), centred: the principal axis first,
    then the other two principal axes and the coordinate axes (where spreads are about equal,
    on a cube, the principal axes are any orthonormal triple, and a cut along a diagonal
    direction crosses more of the mesh)."""
    vecs = np.linalg.eigh(p.T @ p)[1]
    return [vecs[:, 2], vecs[:, 1], vecs[:, 0], *np.eye(3)]


def _dissect(points, index, adjacency, leaf, out):
    """Append the order of the vertices ``index`` (their adjacency among themselves given)."""
    if len(index) <= leaf:
        out.extend(index.tolist())
        return
    p = points[index] - points[index].mean(axis=0)
    best = None
    for axis in _axes(p):
        along = p @ axis
        left = along < np.median(along)
        if not left.any() or left.all():  # all on the median: no cut to make
            continue
        touches_left = adjacency @ left.astype(float) > 0
        touches_right = adjacency @ (~left).astype(float) > 0
        right_layer, left_layer = ~left & touches_left, left & touches_right
        separator = left_layer if left_layer.sum() < right_layer.sum() else right_layer
        if best is None or separator.sum() < best[1].sum():
            best = left, separator
    if best is None:
        out.extend(index.tolist())
        return
    left, separator = best
    for side in (left & ~separator, ~left & ~separator):
        keep = np.flatnonzero(side)
        _dissect(points, index[keep], adjacency[keep][:, keep], leaf, out)
    out.extend(index[separator].tolist())
