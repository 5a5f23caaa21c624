"""How the surface's reference for the rigid frame reaches its tet mesh.

The frame is chosen on the surface, where the user sees it and where the data are exact (the
fitted target tet mesh is not): A, B, C as surface vertices, the region of the automatic frame
as surface areas, what is still as surface vertices identical in source and target. The
embedding (tet_index (n,), bary (n, 4)) carries each to the tet vertices.
"""

import numpy as np

from .anchors import collinear, nearest_anchors
from .meshes import vertex_areas
from .pipeline import _pieces, identical_vertices

__all__ = ["held_tet_vertices", "anchor_tet_vertices", "frame_weights", "surface_anchors"]


def held_tet_vertices(source, target, tet_index, tets, p):
    """(p,) bool: the tet vertices the fit keeps at their source positions: those of tets that
    hold a surface vertex identical in source and target, and of none that holds one that
    moves (the solve then holds the corners of the tets that are identical as a whole)."""
    same = identical_vertices(source, [target])
    if not np.any(same):
        return np.zeros(p, bool)
    m = len(tets)
    near_same, near_moving = np.zeros(p, bool), np.zeros(p, bool)
    near_same[tets[np.bincount(tet_index[same], minlength=m) > 0].ravel()] = True
    near_moving[tets[np.bincount(tet_index[~same], minlength=m) > 0].ravel()] = True
    return near_same & ~near_moving


def anchor_tet_vertices(anchors, tet_index, bary, tets):
    """Tet vertex of each surface anchor: the corner of its tet with the largest barycentric
    weight not taken by an earlier anchor (three anchors in one tet still get three corners)."""
    a = np.asarray(anchors, dtype=np.int64)
    order = np.argsort(-bary[a], axis=1)             # (3, 4) corners, heaviest first
    corners = tets[tet_index[a][:, None], order]     # (3, 4) tet vertices in that order
    out = []
    for row in corners:                              # three anchors
        out.append(int(next(v for v in row if v not in out)))
    return tuple(out)


def frame_weights(keys, faces, tet_index, bary, tets, p):
    """(p,) weights of the tet vertices for the automatic frames: the surface's vertex areas
    (of its vertices identical in every key, when they hold three off one line), carried to
    the tet vertices by the embedding (tet_index (n,), bary (n, 4))."""
    source = keys[0]
    w = vertex_areas(source, faces)
    same = identical_vertices(source, keys[1:])
    if np.count_nonzero(same & (w > 0)) >= 3 and not collinear(source[same & (w > 0)]):
        w = w * same
    return np.bincount(tets[tet_index].ravel(), (bary * w[:, None]).ravel(), minlength=p)


def surface_anchors(tet_points, tets, tet_index, source, tet_anchors):
    """Surface vertices standing in for the tet anchors the solve chose, on the main piece."""
    _, label = _pieces(len(tet_points), tets)
    tet_label = label[tets[:, 0]]
    main = int(np.argmax(np.bincount(tet_label)))
    on_main = np.flatnonzero(tet_label[tet_index] == main)
    if len(on_main) < 3:
        on_main = np.arange(len(source))
    return nearest_anchors(tet_points[list(tet_anchors)], source, on_main)
