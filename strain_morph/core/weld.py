"""Copies of one vertex: vertices at the same place in every key, welded for the morph.

Meshes split along seams (UV seams, hard edges, imported files) hold several vertices at one
place, each in the triangles of its own side. They are one point of the body: Blender's
shape keys move them together, and so must the morph. Unwelded, each side's surface layer
would place its copy from its own triangles alone, and the seam would open part way. So the
morph runs on the surface with every set of copies welded into one vertex (exactly equal
coordinates in every key: a copy, not a neighbour that happens to come close), and every copy
gets its vertex's frames. Triangles that welding collapses (two corners copies of one vertex)
have no area and are dropped.

The welded keys are also moved so that the source's bounding box is centred on the origin: the
morph of a moved shape is the same morph moved, and computed near the origin its volumes (sums
of triple products of coordinates) do not cancel away for a shape far from it (at 1e6 from the
origin, a few units across, they would be noise). The frames are moved back, and at the keys'
times are the keys themselves.
"""

import numpy as np

from .pipeline import identical_vertices

__all__ = ["Weld"]


class Weld:
    """The welded surface of K keys (each (n, 3)) with shared faces (f, 3).

    keys : K (n', 3) welded keys, moved by ``-centre``; faces : (f', 3) their triangles;
    centre : (3,) the centre of the source's bounding box; index : (n,) int, the welded vertex
    of every original one; first : (n',) int, the first original vertex of every welded one;
    any : whether anything was welded (else the keys and faces are the originals, moved).
    """

    def __init__(self, keys, faces):
        keys = [np.asarray(X, float) for X in keys]
        self.originals = keys
        faces = np.asarray(faces, np.int64)
        n = len(keys[0])
        self.centre = 0.5 * (keys[0].min(axis=0) + keys[0].max(axis=0))
        coords = np.concatenate(keys, axis=1)                        # (n, 3 K)
        _, first, index = np.unique(coords, axis=0, return_index=True, return_inverse=True)
        index = np.asarray(index).reshape(-1)
        self.any = len(first) < n
        if not self.any:
            self.keys, self.faces = [X - self.centre for X in keys], faces
            self.index, self.first = np.arange(n), np.arange(n)
            return
        # welded vertices numbered in the order of their first copy
        order = np.argsort(first)
        renumber = np.empty(len(first), np.int64)
        renumber[order] = np.arange(len(first))
        self.index, self.first = renumber[index], first[order]
        self.keys = [X[self.first] - self.centre for X in keys]
        F = self.index[faces]
        whole = (F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 2] != F[:, 0])
        self.faces = F[whole]

    def welded(self, vertices):
        """The welded vertices of original ``vertices`` (a tuple of ints, or None)."""
        if vertices is None or not self.any:
            return vertices
        return tuple(int(self.index[int(v)]) for v in vertices)

    def original(self, vertices):
        """The first original copy of each welded vertex in ``vertices`` (a tuple of ints)."""
        if not self.any:
            return vertices
        return tuple(int(self.first[int(v)]) for v in vertices)

    def unweld(self, frames, at_keys=(), still=None):
        """Frames (k, n', 3) of the welded surface as frames (k, n, 3) of the original one,
        moved back; ``at_keys`` : pairs (frame indices, key number) whose frames are the
        original keys exactly; still : (n,) bool or None, original vertices that stay exactly
        where they are in the source (the morph held them there)."""
        out = (frames if not self.any else frames[:, self.index]) + self.centre
        if still is not None and np.any(still):
            out[:, still] = self.originals[0][still]
        for rows, k in at_keys:
            out[rows] = self.originals[k]
        return out

    def unweld_result(self, result, at_keys, still):
        """``result`` (the morph of the welded, moved keys; frames, anchors and tet mesh) for
        the original surface, in place: frames unwelded and moved back, exact at ``at_keys``
        (as :meth:`unweld`) and, with ``still``, at the vertices identical in every key (with
        automatic frames the morph holds them where they are); anchors the original vertices;
        the tet mesh (points, tets, fitted last key) moved back. Returns it."""
        held = identical_vertices(self.originals[0], self.originals[1:]) if still else None
        result.frames = self.unweld(result.frames, at_keys, held)
        result.anchors = self.original(result.anchors)
        tet_points, tets, key_tets = result.tet_mesh
        result.tet_mesh = (self.moved_back(tet_points), tets, self.moved_back(key_tets))
        return result

    def moved_back(self, points):
        """Points (..., 3) of the morph (tet meshes) where the original keys are."""
        return np.asarray(points, float) + self.centre
