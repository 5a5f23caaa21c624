"""From frames of the tet mesh back to the user's surface.

Each surface vertex rides on its tet (barycentric embedding, exact at t = 0). What the
coarse tets do not reproduce of the target, the residual ``r = target - embedded fitted
target``, is first carried in a local frame of each vertex: M_i(t), the barycentric blend
(weights clamped to >= 0) of the rotations of its tet's corners (``vertex_rotations``), a
frame field continuous across tet faces; the vertex gets ``t M_i(t) M_i(1)^-1 r_i``, zero at
t = 0 and exactly the target at t = 1. That surface places the gradient-domain layer
(``surface_layer``), which gives the surface its own interpolation of what the volume
does not carry, with the volume's rotations and the volume's enclosed volume.

Through several keys (``key_surface_frames``) each key's residual and residual rotations and
stretches are measured at that key and interpolated on the sequence's C1 spline in time
(``splines.KeySpline``); the straight line ``t`` above is that spline for two keys.
"""

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .embedding import apply_embedding
from .surface_layer import SurfaceLayer
from .strain import polar_rotation, vertex_rotations


def workers():
    """Threads for work that is independent per frame: the cores this process may use."""
    cores = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else range(os.cpu_count() or 1)
    return max(1, len(cores))


def each_frame(work, count):
    """Run ``work(i)`` for i in range(count) on :func:`workers` threads (frames of the surface
    are independent; numpy and SuperLU release the GIL in their loops), in order of i."""
    threads = min(workers(), count)
    if threads <= 1:
        for i in range(count):
            work(i)
        return
    with ThreadPoolExecutor(threads) as pool:
        for _ in pool.map(work, range(count)):
            pass


def face_rotations(M, faces):
    """Rotation of every triangle (f, 3, 3) from per-vertex frames M (n, 3, 3)."""
    return polar_rotation(M[faces].sum(axis=1))


def surface_frames(source, target, faces, tet_mesh, embedding, tet_frames, times, scale):
    """The surface at every time.

    source, target : (n, 3); faces : (f, 3); tet_mesh : (tet_points (p, 3), tets (m, 4),
    target_tet_points (p, 3)); embedding : (tet_index (n,), bary (n, 4)) of the source in
    the tet mesh; tet_frames : (k, p, 3) solved tet-vertex positions at ``times`` (k,);
    scale : the size of the shape (the layer's placement scale).
    Returns (k, n, 3); frames at t = 0 and t = 1 are ``source`` and ``target`` exactly.
    """
    tet_points, tets, target_tets = tet_mesh
    tet_index, bary = embedding
    times = np.asarray(times, float)
    frames = apply_embedding(tet_index, bary, tets, tet_frames)
    residual = target - apply_embedding(tet_index, bary, tets, target_tets)
    corners = tets[tet_index]                                         # (n, 4)
    wts = np.clip(bary, 0.0, None)
    wts /= np.maximum(wts.sum(axis=1, keepdims=True), 1e-300)

    def frame_field(V):
        M = np.einsum("nc,ncij->nij", wts, V[corners])
        M[flat] = np.eye(3)
        return M

    # corners turned far apart (det of the blend near 0): that residual stays in world axes
    V1 = vertex_rotations(tet_points, tets, target_tets)
    flat = np.abs(np.linalg.det(np.einsum("nc,ncij->nij", wts, V1[corners]))) < 1e-3
    M1 = frame_field(V1)
    local = np.linalg.solve(M1, residual[:, :, None])[:, :, 0]
    layer = SurfaceLayer(source, target, faces, face_rotations(M1, faces), scale)

    def frame(i):  # per frame: (n, 3, 3) frames, no (k, n, 3, 3) array
        t = times[i]
        if t != 0.0:
            Mt = frame_field(vertex_rotations(tet_points, tets, tet_frames[i]))
            frames[i] += t * np.einsum("nij,nj->ni", Mt, local)
            frames[i] = layer.frame(t, face_rotations(Mt, faces), frames[i])

    each_frame(frame, len(times))
    frames[times == 0.0] = source
    frames[times == 1.0] = target
    return frames


def key_surface_frames(keys, faces, tet_mesh, embedding, tet_frames, times, scale, spline):
    """The surface at every time of a morph through K keys (:func:`surface_frames` for K = 2).

    keys : K (n, 3) surfaces, the first the source; tet_mesh : (tet_points (p, 3), tets (m, 4),
    key_tets: K (p, 3) fitted key tet meshes, the first ``tet_points``); embedding, scale as
    :func:`surface_frames`; tet_frames : (k, p, 3) at ``times`` (k,), in the time of
    ``spline`` (a :class:`splines.KeySpline` of the key times). Each key's residual (in the
    vertex frames at that key) and each triangle's residual rotation vector and stretch (against
    the volume's rotations at that key) are interpolated by ``spline``; with two keys at 0 and 1
    this is :func:`surface_frames` (to rounding). Frames at the key times are the keys exactly.
    """
    tet_points, tets, key_tets = tet_mesh
    tet_index, bary = embedding
    times = np.asarray(times, float)
    source = keys[0]
    frames = apply_embedding(tet_index, bary, tets, tet_frames)
    corners = tets[tet_index]                                         # (n, 4)
    wts = np.clip(bary, 0.0, None)
    wts /= np.maximum(wts.sum(axis=1, keepdims=True), 1e-300)

    def blend(V):
        return np.einsum("nc,ncij->nij", wts, V[corners])

    # corners turned far apart at any key (det of the blend near 0): that residual stays in
    # world axes
    V = [vertex_rotations(tet_points, tets, X) for X in key_tets[1:]]
    flat = np.zeros(len(source), bool)
    for Vk in V:
        flat |= np.abs(np.linalg.det(blend(Vk))) < 1e-3

    def frame_field(Vk):
        M = blend(Vk)
        M[flat] = np.eye(3)
        return M

    local, omega, stretch = [np.zeros((len(source), 3))], [np.zeros((len(faces), 3))], [np.eye(3)]
    layer = None
    for Vk, X, Xt in zip(V, keys[1:], key_tets[1:]):
        Mk = frame_field(Vk)
        residual = X - apply_embedding(tet_index, bary, tets, Xt)
        local.append(np.linalg.solve(Mk, residual[:, :, None])[:, :, 0])
        if layer is None:
            layer = SurfaceLayer(source, X, faces, face_rotations(Mk, faces), scale)
            omega.append(layer.omega)
            stretch.append(layer.stretch)
        else:
            w, s = layer.residual(X, face_rotations(Mk, faces))
            omega.append(w)
            stretch.append(s)
    local, omega, stretch = (spline.curve(v) for v in (local, omega, stretch))

    def frame(i):  # per frame: (n, 3, 3) frames, no (k, n, 3, 3) array
        t = times[i]
        if t != 0.0:
            Mt = frame_field(vertex_rotations(tet_points, tets, tet_frames[i]))
            frames[i] += np.einsum("nij,nj->ni", Mt, local(t))
            frames[i] = layer.solve(face_rotations(Mt, faces), frames[i], omega(t), stretch(t))

    each_frame(frame, len(times))
    for k, X in enumerate(keys):
        frames[times == spline.times[k]] = X
    return frames
