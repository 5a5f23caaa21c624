"""A tet mesh of the cubes of a regular lattice that a surface passes through or encloses.

The cubes of edge ``h`` that hold a point of the surface form a shell; the cubes the shell
encloses (those no path of face-adjacent empty cubes joins to the outside) fill it. Each kept
cube is cut into the six Kuhn tetrahedra along its diagonal (0, 0, 0) -> (1, 1, 1), the same
in every cube, so neighbouring cubes share their faces' triangles and the tets form one
conforming mesh. Every surface point lies in a kept cube, so the whole surface embeds in the
tets without extrapolation.

A few numpy passes and no external mesher: fast enough for a quick look at a morph, but the
staircase boundary is coarser than a surface-fitted tet mesh, and parts closer than about one
cube share cubes and move together.
"""

import numpy as np
from scipy import ndimage

__all__ = ["lattice_tets"]

#: Surface samples per cube edge: a triangle is sampled on a barycentric grid at most
#: ``h / SAMPLES_PER_CUBE`` apart, so it marks every cube it crosses by more than that.
SAMPLES_PER_CUBE = 3

#: The six Kuhn tetrahedra of the unit cube: corner bits (x, y, z) along the paths
#: 000 -> e_a -> e_a + e_b -> 111 over the six orders (a, b, c) of the axes.
_AXIS_BITS = np.array([1, 2, 4])
_KUHN = np.array([[0, _AXIS_BITS[a], _AXIS_BITS[a] + _AXIS_BITS[b], 7]
                  for a, b, c in ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1),
                                  (2, 1, 0))])


def lattice_tets(points, faces, h):
    """Kuhn tetrahedra of the lattice cubes (edge ``h``) the surface crosses or encloses.

    points : (n, 3) float; faces : (f, 3) int; h : float > 0, the cube edge.
    Returns tet_points (p, 3) float64 and tets (m, 4) int64 (m = 6 x the kept cubes; not
    yet oriented: the six tets of a cube alternate in sign).
    """
    points = np.asarray(points, np.float64)
    faces = np.asarray(faces, np.int64)
    origin = points.min(axis=0) - 0.5 * h
    shape = np.floor((points.max(axis=0) - origin) / h).astype(np.int64) + 1
    samples = _surface_samples(points, faces, h / SAMPLES_PER_CUBE)
    cell = np.clip(np.floor((samples - origin) / h).astype(np.int64), 0, shape - 1)
    shell = np.zeros(shape + 2, bool)                  # one empty layer all round
    shell[cell[:, 0] + 1, cell[:, 1] + 1, cell[:, 2] + 1] = True
    solid = ndimage.binary_fill_holes(shell)[1:-1, 1:-1, 1:-1]
    cubes = np.argwhere(solid)                          # (c, 3) lower corners
    corners = cubes[:, None, :] + ((np.arange(8)[:, None] >> np.arange(3)) & 1)   # (c, 8, 3)
    flat = np.ravel_multi_index(tuple(np.moveaxis(corners, 2, 0)), tuple(shape + 1))
    used, tets = np.unique(flat[:, _KUHN].reshape(-1, 4), return_inverse=True)
    nodes = np.stack(np.unravel_index(used, tuple(shape + 1)), axis=1)
    return origin + h * nodes.astype(np.float64), tets.reshape(-1, 4).astype(np.int64)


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
