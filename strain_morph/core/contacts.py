"""Parts of a surface that touch: found, and pulled apart for the tetrahedralization.

A tet mesh that bridges the gap between two touching parts (a paw against the body)
glues them together. Contacts are pairs of surface vertices that are close in space,
face each other (opposite normals, each in front of the other) and are far apart
along the surface (graph distance). The surface given to the tetrahedralization is
pulled inwards there, so that the gap is wider than fTetWild's envelope and the two
parts get separate tetrahedra; :func:`embed_contacts` then places each contact vertex
in a tet of its own part.
"""

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from .embedding import barycentric, embed_points
from .meshes import unique_rows, vertex_normals


@dataclass(frozen=True)
class ContactSettings:
    """What counts as a contact and how far it is pulled apart (lengths in tet edges).

    radius : two surface points closer than this may be a contact, if their surface
    distance exceeds ``geodesic`` and ``detour`` times their distance in space;
    shift : contact vertices move inwards by this much, their surroundings less, with a
    smooth falloff over ``falloff`` times that distance along the surface.
    """

    radius: float = 0.3
    geodesic: float = 1.0
    detour: float = 5.0
    shift: float = 0.25
    falloff: float = 3.0


#: Vertices per block of the search for facing vertices.
_QUERY_BLOCK = 8192


def _surface_graph(points, faces):
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    w = np.linalg.norm(points[e[:, 0]] - points[e[:, 1]], axis=1)
    n = len(points)
    g = coo_matrix((w + 1e-300, (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    return g.maximum(g.T)


def find_contacts(points, faces, edge, settings=None):
    """Surface vertices where two parts of the surface touch.

    points : (n, 3); faces : (f, 3); edge : tet edge length. Returns (i, j) (c,) int arrays of
    vertex pairs closer than ``settings.radius * edge`` in space, facing each other across a
    gap (each in front of the other, as seen along its normal), and farther apart along the surface
    (edge graph of normal-aware vertex clusters) than ``settings.geodesic * edge`` and
    ``settings.detour`` times their distance.
    """
    settings = settings or ContactSettings()
    radius = settings.radius * edge
    if radius <= 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    normals, ok = vertex_normals(points, faces)
    # candidates in front of each vertex: a ball of radius ~r/2 centred r/2 along its normal
    # holds the other sheet's vertices (also touching ones) but only a small part of its own
    # flat neighbourhood (cheap on dense meshes)
    front = np.flatnonzero(ok)
    centres = points[front] + 0.5 * radius * normals[front]
    tree = cKDTree(points)
    # coordinate rows: gathers of single columns (a gather of (c, 3) rows is ten times slower)
    x, nx = np.ascontiguousarray(points.T), np.ascontiguousarray(normals.T)
    found = []
    for lo in range(0, len(front), _QUERY_BLOCK):   # blocks bound the candidates' memory
        pairs = cKDTree(centres[lo:lo + _QUERY_BLOCK]).sparse_distance_matrix(
            tree, 0.55 * radius, output_type="ndarray")
        i = front[lo + pairs["i"]]
        j = pairs["j"].astype(np.int64)
        d = [x[k][j] - x[k][i] for k in range(3)]
        ln = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        inv = 1.0 / np.maximum(ln, 1e-300)
        a = (nx[0][i] * d[0] + nx[1][i] * d[1] + nx[2][i] * d[2]) * inv
        b = -(nx[0][j] * d[0] + nx[1][j] * d[1] + nx[2][j] * d[2]) * inv
        # in front of each other (the two sides of a thin sheet are behind each other)
        facing = ok[j] & (a + b > 0.5) & (np.minimum(a, b) > -0.2)
        found.append((i[facing], j[facing], ln[facing]))
    i, j, ln = (np.concatenate(parts) for parts in zip(*found)) if found else \
        (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
    if len(i) == 0:
        return i, j
    # surface distance on a coarse graph: vertices clustered by (cell of size r/2, normal octant),
    # so facing sheets never share a cluster; error about one cell
    limit = max(settings.geodesic * edge, settings.detour * radius) * 1.01 + radius
    cell = 0.5 * radius
    key = np.concatenate([np.floor((points - points.min(0)) / cell).astype(np.int64),
                          (normals > 0).astype(np.int64)], axis=1)
    _, cl = unique_rows(key, return_inverse=True)
    nc = int(cl.max()) + 1
    cnt = np.bincount(cl, minlength=nc)
    centre = np.stack([np.bincount(cl, points[:, k], nc) for k in range(3)], axis=1) / cnt[:, None]
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    ce = np.sort(cl[e], axis=1)
    ce = ce[ce[:, 0] != ce[:, 1]]
    ce = np.unique(ce[:, 0] * nc + ce[:, 1])
    ce = np.stack([ce // nc, ce % nc], axis=1)
    w = np.linalg.norm(centre[ce[:, 0]] - centre[ce[:, 1]], axis=1) + 1e-300
    graph = coo_matrix((np.r_[w, w], (np.r_[ce[:, 0], ce[:, 1]], np.r_[ce[:, 1], ce[:, 0]])),
                       shape=(nc, nc)).tocsr()
    # the graph is undirected: each pair's distance from the lower-numbered of its clusters, so
    # that a pair found from both sides costs one search (the sources, their ranks by counting)
    ci, cj = np.minimum(cl[i], cl[j]), np.maximum(cl[i], cl[j])
    present = np.zeros(nc, bool)
    present[ci] = True
    src = np.flatnonzero(present)
    inv = (np.cumsum(present) - 1)[ci]
    far = np.zeros(len(i), bool)
    chunk = max(1, int(2e6 // nc))
    for s in range(0, len(src), chunk):  # bounded Dijkstra from the candidate clusters, in chunks
        D = dijkstra(graph, indices=src[s:s + chunk], limit=limit)
        sel = (inv >= s) & (inv < s + chunk)
        far[sel] = D[inv[sel] - s, cj[sel]] > np.maximum(settings.geodesic * edge,
                                                         settings.detour * ln[sel]) + cell
    return i[far], j[far]


def separate_contacts(points, faces, edge, settings=None):
    """Surface to tetrahedralize: ``points`` pulled inwards where parts touch.

    Returns (shifted (n, 3), moved (n,) bool). Vertices in contact pairs move by
    ``settings.shift * edge`` against their normal, their surroundings (up to
    ``settings.falloff`` times that distance along the surface) the same way as their nearest
    contact vertex, by a smoothly decreasing amount.
    """
    settings = settings or ContactSettings()
    i, j = find_contacts(points, faces, edge, settings)
    moved = np.zeros(len(points), bool)
    if len(i) == 0:
        return points, moved
    contact = np.unique(np.concatenate([i, j]))
    shift = settings.shift * edge
    reach = settings.falloff * shift
    dist, _, nearest = dijkstra(_surface_graph(points, faces), indices=contact, min_only=True,
                                limit=reach, return_predecessors=True)
    w = np.clip(1.0 - dist / reach, 0.0, 1.0)
    w = w * w * (3.0 - 2.0 * w)  # smoothstep falloff
    moved = w > 0
    normals, _ = vertex_normals(points, faces)
    # every moved vertex goes the way its nearest contact vertex goes (against that one's normal)
    out = points.copy()
    out[moved] -= (shift * w[moved])[:, None] * normals[nearest[moved]]
    return out, moved


def embed_contacts(points, pulled, tet_points, tets, k=16):
    """Embedding of contact vertices: in a tet of their own part (near their pulled-in copy).

    Among the tets around the pulled-in position that (nearly) contain it, the one that needs
    the least extrapolation for the real position. Returns (tet_index (c,), bary (c, 4)).
    """
    ti0, _ = embed_points(pulled, tet_points, tets)
    cent = tet_points[tets].mean(axis=1)
    _, cand = cKDTree(cent).query(pulled, k=min(k, len(tets)))
    cand = np.concatenate([ti0[:, None], np.atleast_2d(cand.T).T], axis=1)  # (c, k + 1)
    corners = tet_points[tets[cand]]                                      # (c, k + 1, 4, 3)
    c, kk = cand.shape
    flat = corners.reshape(c * kk, 4, 3)
    bp = barycentric(np.repeat(pulled, kk, axis=0), flat).reshape(c, kk, 4)
    bo = barycentric(np.repeat(points, kk, axis=0), flat).reshape(c, kk, 4)
    ok = bp.min(axis=2) >= min(-1e-9, 0.0) - 0.05
    ok[:, 0] = True
    score = np.where(ok, bo.min(axis=2), -np.inf)
    best = np.argmax(score, axis=1)
    rows = np.arange(c)
    return cand[rows, best], bo[rows, best]
