"""A tet mesh of the cubes of a regular lattice that hold the solid a surface bounds.

The solid is found on a finer grid, ``split`` voxels per cube edge: the voxels the surface
crosses form a shell, and the voxels the shell encloses (no path of face-adjacent empty
voxels joins them to the outside) fill it. A surface with holes smaller than a cube is
filled through them: where the outside reaches voxels inside a cube that the coarse shell
encloses, each voxel there that the surface crosses no part of is inside when the
surface's generalised winding number at its centre is at least 1/2 (Jacobson et al.
2013, "Robust inside-outside segmentation using generalized winding numbers").

Each cube holds one or several pieces of solid (its voxels connected face to face inside
the cube): a paw resting against a body, closer than a cube but not touching, is two
pieces. Every piece gets a copy of the cube with corners of its own, and two copies in
face-adjacent cubes share the four corners of that face when their pieces touch across
it (the "virtual node" embedding of Molino et al. 2004 and Nesme et al. 2009). Each copy
is cut into the six Kuhn tetrahedra along its diagonal (0, 0, 0) -> (1, 1, 1), the same
in every cube, so neighbouring copies share their faces' triangles and the tets form one
conforming mesh; parts the surface keeps apart by more than two voxels get tets of their
own even inside one cube.

Every surface point lies in the piece of its voxel, so the tet that holds it is known
without a search (``hosts``) and no point needs extrapolation.
"""

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .meshes import unique_rows

__all__ = ["lattice_tets", "DEFAULT_SPLIT"]

#: Voxels per cube edge of the grid on which the solid and its pieces are found.
DEFAULT_SPLIT = 8
#: At most this many voxels in that grid (fewer voxels per cube edge for very fine lattices).
MAX_VOXELS = 2 ** 24
#: Surface samples per voxel edge: a triangle is sampled on a barycentric grid at most
#: ``voxel / SAMPLES_PER_VOXEL`` apart, so it marks every voxel it crosses by more than that.
SAMPLES_PER_VOXEL = 3
#: Points per block of the winding-number sums (bounds their memory to a few tens of MB).
_WINDING_BLOCK = 2 ** 20

#: The six Kuhn tetrahedra of the unit cube: corner bits (x, y, z) along the paths
#: 000 -> e_a -> e_a + e_b -> 111 over the six orders (a, b, c) of the axes; a point of the
#: cube with local coordinates f_a >= f_b >= f_c lies in the tet of the order (a, b, c).
_AXIS_BITS = np.array([1, 2, 4])
_ORDERS = ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0))
_KUHN = np.array([[0, _AXIS_BITS[a], _AXIS_BITS[a] + _AXIS_BITS[b], 7] for a, b, c in _ORDERS])
#: The corners (8, 3) of the unit cube, corner k at bits k.
_CORNERS = (np.arange(8)[:, None] >> np.arange(3)) & 1


def lattice_tets(points, faces, h, split=DEFAULT_SPLIT):
    """Kuhn tetrahedra of copies of the lattice cubes (edge ``h``), one per piece of solid.

    points : (n, 3) float; faces : (f, 3) int; h : float > 0, the cube edge; split : int >= 1,
    voxels per cube edge (fewer when the grid would exceed ``MAX_VOXELS``).
    Returns tet_points (p, 3) float64, tets (m, 4) int64 (m = 6 x the cube copies; not yet
    oriented: the six tets of a cube alternate in sign) and hosts (n,) int64: the tet that
    holds each point (its barycentric coordinates all >= 0 up to rounding).
    """
    points = np.asarray(points, np.float64)
    faces = np.asarray(faces, np.int64)
    origin = points.min(axis=0) - 0.5 * h
    shape = np.floor((points.max(axis=0) - origin) / h).astype(np.int64) + 1
    split = int(max(1, min(split, np.floor((MAX_VOXELS / np.prod(shape)) ** (1 / 3)))))
    voxel = h / split
    solid = _solid(points, faces, origin, shape, split, voxel)
    piece, count = _pieces_per_cube(solid, shape, split)
    cube = np.zeros((count + 1, 3), np.int64)             # the cube of every piece
    where = np.nonzero(piece)
    cube[piece[where]] = np.stack(where, axis=1) // split
    cube = cube[1:]
    corner = _shared_corners(piece, split, count)         # (count, 8) vertex of each corner
    nodes = np.zeros((int(corner.max()) + 1, 3))
    nodes[corner.ravel()] = (cube[:, None, :] + _CORNERS).reshape(-1, 3)
    tets = corner[:, _KUHN].reshape(-1, 4)

    cell = np.clip(np.floor((points - origin) / voxel).astype(np.int64), 0, shape * split - 1)
    owner = piece[cell[:, 0], cell[:, 1], cell[:, 2]] - 1  # every point's voxel is shell
    local = np.clip((points - origin) / h - cube[owner], 0.0, 1.0)
    order = np.argsort(-local, axis=1, kind="stable")      # (a, b, c): f_a >= f_b >= f_c
    kuhn = np.full(27, -1)
    kuhn[[9 * a + 3 * b + c for a, b, c in _ORDERS]] = np.arange(6)
    hosts = 6 * owner + kuhn[order @ np.array([9, 3, 1])]
    return origin + h * nodes, tets.astype(np.int64), hosts.astype(np.int64)


def _solid(points, faces, origin, shape, split, voxel):
    """(shape * split) bool: the voxels the surface crosses and those it encloses."""
    fine = shape * split
    samples = _surface_samples(points, faces, voxel / SAMPLES_PER_VOXEL)
    cell = np.clip(np.floor((samples - origin) / voxel).astype(np.int64), 0, fine - 1)
    shell = np.zeros(fine, bool)
    shell[cell[:, 0], cell[:, 1], cell[:, 2]] = True
    empty, _ = ndimage.label(np.pad(~shell, 1, constant_values=True))
    outside = empty == empty[0, 0, 0]                      # reached from the border
    outside = outside[1:-1, 1:-1, 1:-1]
    solid = ~outside
    if split == 1:
        return solid
    # voxels of cubes the coarse shell encloses are inside, holes smaller than a cube or not
    coarse = shell.reshape(shape[0], split, shape[1], split, shape[2], split).any(axis=(1, 3, 5))
    enclosed = ndimage.binary_fill_holes(coarse) & ~coarse
    inner = np.repeat(np.repeat(np.repeat(enclosed, split, 0), split, 1), split, 2)
    if not np.any(inner & outside):
        return solid
    # the outside leaked in through holes: the empty voxels of the cubes the surface crosses
    # are decided by the winding number at their centres (those of enclosed cubes are
    # inside, the rest outside), a piece of them (connected within a cube) at once where
    # its first and last voxels agree, voxel by voxel in a piece that passes through a hole
    solid |= inner
    crossed = np.repeat(np.repeat(np.repeat(coarse, split, 0), split, 1), split, 2)
    gaps, count = _pieces_per_cube(outside & crossed, shape, split)
    flat = gaps.ravel()
    order = np.argsort(flat, kind="stable")
    starts = np.searchsorted(flat[order], np.arange(1, count + 2))
    ends = (order[starts[:-1]], order[starts[1:] - 1])       # first and last voxel of each
    centre = lambda index: origin + voxel * (np.stack(np.unravel_index(index, fine), 1) + 0.5)
    w = winding_numbers(centre(np.concatenate(ends)), points, faces).reshape(2, count)
    inside = np.abs(w) >= 0.5
    verdict = np.concatenate([[False], inside[0]])[flat]
    mixed = np.flatnonzero(inside[0] != inside[1]) + 1
    if len(mixed):
        voxels = np.flatnonzero(np.isin(flat, mixed))
        verdict[voxels] = np.abs(winding_numbers(centre(voxels), points, faces)) >= 0.5
    return solid | verdict.reshape(fine)


def winding_numbers(queries, points, faces):
    """Generalised winding number (q,) of the surface (points (n, 3), faces (f, 3)) at each
    of queries (q, 3): the solid angle of its triangles over 4 pi (Van Oosterom and
    Strackee's formula); 1 inside a closed, outward-oriented surface (-1 inward-oriented),
    0 outside, in between near a hole."""
    x = points[faces]                                      # (f, 3, 3)
    out = np.empty(len(queries))
    step = max(1, _WINDING_BLOCK // max(len(faces), 1))
    for lo in range(0, len(queries), step):
        a, b, c = (x[None, :, k, :] - queries[lo:lo + step, None, :] for k in range(3))
        la, lb, lc = (np.linalg.norm(v, axis=2) for v in (a, b, c))
        det = np.einsum("qfd,qfd->qf", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("qfd,qfd->qf", a, b) * lc
               + np.einsum("qfd,qfd->qf", b, c) * la + np.einsum("qfd,qfd->qf", c, a) * lb)
        out[lo:lo + step] = np.arctan2(det, den).sum(axis=1) / (2.0 * np.pi)
    return out


def _pieces_per_cube(solid, shape, split):
    """Label the solid voxels (shape * split) by piece: voxels connected face to face within
    one cube. Returns (labels like ``solid``, 0 outside the solid; the number of pieces)."""
    X, Y, Z = shape
    blocks = solid.reshape(X, split, Y, split, Z, split).transpose(0, 2, 4, 1, 3, 5)
    within = np.zeros((3,) * 6, bool)                      # face neighbours inside a cube
    for axis in (3, 4, 5):
        for side in (0, 1, 2):
            index = [1] * 6
            index[axis] = side
            within[tuple(index)] = True
    labels, count = ndimage.label(blocks, structure=within)
    return labels.transpose(0, 3, 1, 4, 2, 5).reshape(solid.shape), count


def _shared_corners(piece, split, count):
    """(count, 8) int: a vertex number for every corner of every piece's cube copy; two
    copies in face-adjacent cubes share the corners of that face when their pieces touch
    across it."""
    first, second = [], []
    for axis in range(3):
        size = piece.shape[axis]
        low = np.take(piece, np.arange(split - 1, size - 1, split), axis=axis)
        high = np.take(piece, np.arange(split, size, split), axis=axis)
        touch = (low > 0) & (high > 0)
        pairs = unique_rows(np.stack([low[touch], high[touch]], axis=1)) - 1
        face = np.flatnonzero((np.arange(8) & _AXIS_BITS[axis]) == 0)    # corners at bit 0
        first.append((8 * pairs[:, :1] + (face | _AXIS_BITS[axis])).ravel())
        second.append((8 * pairs[:, 1:] + face).ravel())
    first, second = np.concatenate(first), np.concatenate(second)
    glue = coo_matrix((np.ones(len(first)), (first, second)), shape=(8 * count, 8 * count))
    _, vertex = connected_components(glue, directed=False)
    return np.unique(vertex, return_inverse=True)[1].reshape(count, 8)


def _surface_samples(points, faces, spacing):
    """Points of every triangle at most ``spacing`` apart (its vertices among them): (s, 3)."""
    x = points[faces]                                                  # (f, 3, 3)
    longest = np.linalg.norm(x[:, [1, 2, 0]] - x, axis=2).max(axis=1)
    steps = np.maximum(np.ceil(longest / spacing).astype(np.int64), 1)
    out = [points]
    for n in np.unique(steps[steps > 1]):
        i, j = np.triu_indices(n + 1)
        w = np.stack([n - j, j - i, i], axis=1) / n                    # (q, 3) barycentric
        out.append(np.einsum("qk,fkd->fqd", w, x[steps == n]).reshape(-1, 3))
    return np.concatenate(out)
