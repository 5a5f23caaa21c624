"""The gauge of the strain solve: three vertices that hold the rigid motion the energy cannot see.

W does not change under rigid motions, so the solve fixes six coordinates of three vertices
g0, g1, g2 (the canonical placement of 5.1: g0 at the origin, g1 on +x, g2 in the x-y plane).
Any three vertices give the same shape, but not an equally well posed solve: the turn about the
line g0 g1 is held only through g2, with a lever of g2's distance from that line. Where g2
comes close to the line the Newton matrix has a nearly free mode, Newton stalls and the frames
wander along it (on a curling cat whose A, B, C came within 7 degrees of their line near
t = 0.95: 805 Newton iterations and frames 10% of the diagonal from a strict solve; with a
well-held gauge 53 iterations and 3e-6). The reference points A, B, C of the rigid motion are
chosen for what the morph should keep still, not for this, so the gauge is chosen on its own,
and each solved shape is placed by its own A, B, C afterwards (every rigid placement of one
shape has the same A, B, C frame, so the frames are the paper's). The gauge is three corners
of one well-shaped tetrahedron: its own strain holds the turn about its edge, whatever the
mesh around it does on the way.
"""

import numpy as np

__all__ = ["solve_gauge"]

#: Ordered (g0, g1, g2) corner triples of a tetrahedron: each face with each of its edges as g0 g1.
_TRIPLES = np.array([(i, j, k) for i in range(4) for j in range(4) for k in range(4)
                     if i < j and k not in (i, j)])


def solve_gauge(shapes, tets):
    """The gauge vertices (g0, g1, g2): three corners of one tetrahedron, the one whose
    smallest lever over ``shapes`` is the largest.

    shapes : list of (n, 3), the same vertices in the shapes the morph passes through (its
    keys); tets : (m, 4) int. The lever of a triple in a shape is min(|g1 - g0|, distance of
    g2 from the line g0 g1). Corners of one tet, because the tet's own strain then holds the
    turn about g0 g1 whatever the rest of the mesh does on the way (three vertices far apart
    are held only through everything between them, and can line up half way). Deterministic.
    """
    tets = np.asarray(tets, np.int64)
    corners = tets[:, _TRIPLES]                                   # (m, 12, 3)
    lever = np.full(corners.shape[:2], np.inf)
    for S in shapes:
        P = np.asarray(S, float)[corners]                         # (m, 12, 3, 3)
        u, w = P[:, :, 1] - P[:, :, 0], P[:, :, 2] - P[:, :, 0]
        base = np.linalg.norm(u, axis=2)
        height = np.linalg.norm(np.cross(u, w), axis=2) / np.maximum(base, 1e-300)
        np.minimum(lever, np.minimum(base, height), out=lever)
    e, q = np.unravel_index(int(np.argmax(lever)), lever.shape)
    return tuple(int(v) for v in corners[e, q])
