"""From frames of the tet mesh back to the user's surface.

Each surface vertex rides on its tet (barycentric embedding, exact at t = 0). What the
coarse tets do not reproduce of the target, the residual ``r = target - embedded fitted
target``, is first carried in a local frame of each vertex: M_i(t), the barycentric blend
(weights clamped to >= 0) of the rotations of its tet's corners (``vertex_rotations``), a
frame field continuous across tet faces; the vertex gets ``t M_i(t) M_i(1)^-1 r_i``, zero at
t = 0 and exactly the target at t = 1. That surface places the gradient-domain layer
(``surface_layer``), which gives the surface its own interpolation of what the volume
does not carry, its rotations starting from the volume's and then fitted to the surface.
Its enclosed volume is, with ``volume="linear"`` (every part's volume changing at a steady
rate), the straight line ``(1 - t) V(source) + t
V(target)`` itself; otherwise the volume the tets carry (that of the embedded surface, moved by
each tet's affine map: exactly its share of the tets' volumes) plus the residual's, ``t
(V(target) - V(embedded fitted target))``: not the volume of the rigidly carried residual,
which shrinks where the residual curls (a linear blend). Either way the tets' own volumes are
what the solve gives; the layer places the surface's.

Through several keys (``SurfaceMapper``) each key's residual and residual rotations and
stretches are measured at that key and interpolated on the sequence's C1 spline in time
(``splines.KeySpline``), and so is each key's residual volume, or with ``volume="linear"`` each
key's own volume; the straight line ``t`` above is that spline for two keys.
"""

import numpy as np
import scipy.sparse as sp

from .embedding import apply_embedding, embedding_matrix
from .pipeline import identical_vertices
from .surface_layer import SurfaceLayer, enclosed_volume
from .strain import as_rows, det3, polar_rotation, vertex_rotations


class FrameField:
    """The frames M_i of the surface vertices from rotations of the tet vertices.

    tets : (m, 4); embedding : (tet_index (n,), bary (n, 4)); faces : (f, 3); p : the tet
    vertex count. M_i = sum_c w_ic V[corner_ic] with the barycentric weights clamped to >= 0
    and normalised (one sparse (n, p) matrix), the identity at vertices in :attr:`flat`.
    """

    def __init__(self, tets, embedding, faces, p):
        tet_index, bary = embedding
        n = len(tet_index)
        wts = np.clip(bary, 0.0, None)
        wts /= np.maximum(wts.sum(axis=1, keepdims=True), 1e-300)
        self.W = sp.csr_matrix((wts.ravel(), (np.repeat(np.arange(n), 4), tets[tet_index].ravel())),
                               shape=(n, p))
        self.faces, self.p = faces, p
        self.flat_at(np.zeros(n, bool))

    def flat_at(self, flat):
        """Keep the vertices ``flat`` (n,) bool in world axes (frame = identity)."""
        self.flat = flat
        f, n = len(self.faces), len(flat)
        corner = sp.csr_matrix((np.ones(3 * f), (np.repeat(np.arange(f), 3), self.faces.ravel())),
                               shape=(f, n))
        self.face_W = corner @ sp.diags((~flat).astype(float)) @ self.W  # (f, p): sums of corners
        self.face_flat = flat[self.faces].sum(axis=1).astype(float)      # identities per face

    def blend(self, V):
        """The barycentric blend (n, 3, 3) of tet-vertex matrices V (p, 3, 3), no flat rule."""
        return (self.W @ V.reshape(self.p, 9)).reshape(-1, 3, 3)

    def vertices(self, V):
        """Frames (n, 3, 3) of the surface vertices from tet-vertex rotations V (p, 3, 3)."""
        M = self.blend(V)
        M[self.flat] = np.eye(3)
        return M

    def face_rotations(self, V, rows=False):
        """Rotation of every triangle (f, 3, 3) (``rows``: as rows (9, f), ``strain.as_rows``):
        the nearest one to the sum of its corners' frames (:meth:`vertices`)."""
        S = self.face_W @ V.reshape(self.p, 9) + self.face_flat[:, None] * np.eye(3).ravel()
        if rows:
            return polar_rotation(np.ascontiguousarray(S.T), rows=True)
        return polar_rotation(S.reshape(-1, 3, 3))


def _still(keys, tet_points, key_tets, tets, tet_index):
    """(n,) bool: the surface vertices identical in every key whose tets are identical in every
    key too (the volume solve holds such tets where they are)."""
    corners = identical_vertices(tet_points, key_tets[1:])
    return identical_vertices(keys[0], keys[1:]) & corners[tets[tet_index]].all(axis=1)


#: A surface's volume counts as its own when moving it by its diagonal changes it by at most
#: this fraction (an open surface's "enclosed" volume depends on where it is).
OPEN_VOLUME_RTOL = 1e-4


def closed_volume(points, faces):
    """Whether the enclosed volume of the surface (points (n, 3), faces (f, 3)) is its own:
    moving the surface by d changes it by d . M / 3, M the sum of the triangles' area vectors
    (zero for a closed surface); True when that is at most ``OPEN_VOLUME_RTOL`` of the volume
    for a move by the surface's diagonal."""
    x = np.asarray(points, float)[faces]
    M = 0.5 * np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]).sum(axis=0)
    diagonal = float(np.linalg.norm(np.ptp(points, axis=0)))
    return float(np.linalg.norm(M)) * diagonal / 3.0 <= OPEN_VOLUME_RTOL * abs(
        enclosed_volume(points, faces))


class SurfaceMapper:
    """The surface of a morph through K keys (two for a pair), one frame at a time.

    keys : K (n, 3) surfaces, the first the source; faces : (f, 3); tet_mesh : (tet_points
    (p, 3), tets (m, 4), key_tets: K (p, 3) fitted key tet meshes, the first ``tet_points``);
    embedding : (tet_index (n,), bary (n, 4)) of the source in the tet mesh; times : (k,) in
    the time of ``spline`` (a :class:`splines.KeySpline` of the key times); scale : the
    layer's placement scale. Each key's residual (in the vertex frames at that key) and each
    triangle's residual rotation vector and stretch (against the volume's rotations at that
    key) are interpolated by ``spline`` (with two keys at 0 and 1: linearly, ``t`` times the
    residual). The set-up (frame field, residuals, the layer's factorization) runs on
    construction; then :meth:`map` for each solved tet frame, in any order and on any
    thread; :meth:`finish` returns the frames (k, n, 3), the keys exactly at the key times.
    still : the frames are automatic (the solve holds what is identical in every key where it
    is): the surface vertices identical in every key then stay exactly where they are, the
    layer fitting the rest around them; otherwise those in tets identical in every key keep
    the volume's answer. linear_volume : the enclosed volume follows ``spline`` through the
    keys' own volumes (for ``volume="linear"``, where every part's volume changes at a steady
    rate: (1 - t) V0 + t V1 for a pair) instead of the tets' volume plus the residual's, where
    the surface is closed enough for its volume not to depend on where it is
    (:func:`closed_volume`). rotation_fits : the layer's (``surface_layer.SurfaceLayer``;
    None: its default).
    """

    def __init__(self, keys, faces, tet_mesh, embedding, times, scale, spline, still=False,
                 linear_volume=False, rotation_fits=None):
        tet_points, tets, key_tets = tet_mesh
        tet_index, bary = embedding
        self.keys, self.spline = keys, spline
        self.times = times = np.asarray(times, float)
        faces = np.asarray(faces, np.int64)
        source = keys[0]
        self.tet_points, self.tets, self.embedding = tet_points, tets, embedding
        self.frames = np.empty((len(times),) + np.shape(source))
        field = FrameField(tets, embedding, faces, len(tet_points))
        # corners turned far apart at any key (det of the blend near 0): that residual stays in
        # world axes
        V = [vertex_rotations(tet_points, tets, X) for X in key_tets[1:]]
        flat = np.zeros(len(source), bool)
        for Vk in V:
            flat |= np.abs(det3(field.blend(Vk))) < 1e-3
        field.flat_at(flat)
        self.field = field

        local, omega, stretch = [np.zeros((len(source), 3))], [np.zeros((len(faces), 3))], [np.eye(3)]
        volume = [np.zeros(1)]  # the residual's share of the enclosed volume at each key
        layer = None
        for Vk, X, Xt in zip(V, keys[1:], key_tets[1:]):
            embedded = apply_embedding(tet_index, bary, tets, Xt)
            residual = X - embedded
            volume.append(np.array([enclosed_volume(X, faces) - enclosed_volume(embedded, faces)]))
            local.append(np.linalg.solve(field.vertices(Vk), residual[:, :, None])[:, :, 0])
            if layer is None:
                if still:  # what is identical in every key stays where it is
                    held = identical_vertices(source, keys[1:])
                    held_at = source[held]
                else:
                    held, held_at = _still(keys, tet_points, key_tets, tets, tet_index), None
                layer = SurfaceLayer(source, X, faces, field.face_rotations(Vk), scale,
                                     held=held, held_at=held_at, rotation_fits=rotation_fits)
                omega.append(layer.omega)
                stretch.append(layer.stretch)
            else:
                w, s = layer.residual(X, field.face_rotations(Vk))
                omega.append(w)
                stretch.append(s)
        self.layer, self.faces = layer, faces
        self._embed = embedding_matrix(tet_index, bary, tets, len(tet_points))
        # the triangles' residual rotation vectors and stretches as rows (3, f) and (9, f)
        omega = [np.ascontiguousarray(w.T) for w in omega]
        stretch = [as_rows(S) for S in stretch]
        self.local, self.omega, self.stretch, self.residual_volume = (
            spline.curve(v) for v in (local, omega, stretch, volume))
        closed = linear_volume and all(closed_volume(X, faces) for X in keys)
        self.key_volume = spline.curve([np.array([enclosed_volume(X, faces)]) for X in keys]) \
            if closed else None

    def map(self, i, tet_frame):
        """Surface frame i from the solved tet-vertex positions ``tet_frame`` (p, 3) at times[i];
        per frame: (n, 3, 3) frames, no (k, n, 3, 3) array."""
        t = self.times[i]
        x = self._embed @ np.asarray(tet_frame, float)
        if t != self.spline.times[0]:
            volume = float(self.key_volume(t)[0]) if self.key_volume is not None else \
                enclosed_volume(x, self.faces) + float(self.residual_volume(t)[0])
            Vt = vertex_rotations(self.tet_points, self.tets, tet_frame)
            x += np.einsum("nij,nj->ni", self.field.vertices(Vt), self.local(t))
            x = self.layer.solve(self.field.face_rotations(Vt, rows=True), x, self.omega(t),
                                 self.stretch(t), volume, rows=True)
        self.frames[i] = x

    def finish(self):
        """The frames (k, n, 3), every one mapped; the keys exactly at the key times."""
        for k, X in enumerate(self.keys):
            self.frames[self.times == self.spline.times[k]] = X
        return self.frames
