"""Morph frames of two consistent surface meshes (issue 3).

Pipeline::

    separate touching parts   (contact vertices pulled in a little, for the tet mesh only)
    tetrahedralize            (fTetWild at the solver's resolution, cached)        progress 0.00-0.30
    embed the surface         (barycentric coordinates, reproduces the source exactly)
    fit the target tet mesh   (volumetric ARAP, surface as soft constraints)      progress 0.30-0.45
    morph_tets                (the strain-field engine)                           progress 0.45-0.98
    map back                  (embedding + residual in the local frame of each tet)

The residual ``target - fitted embedded surface`` is what the coarse tets cannot
reproduce. It is stored in a local frame of each surface vertex: the barycentric
blend M_i(t) of the rotations of its tet's corners (each the polar rotation of the
summed deformation gradients around that tet vertex), a frame field continuous
across tet faces. At time t the vertex gets ``t * M_i(t) M_i(1)^-1 residual_i``:
zero at t = 0, exactly the target at t = 1, turning with the shape in between.

Parts that touch in the source (a paw against the body) would be glued together
by a tet mesh that bridges the gap. Such contacts are found as pairs of surface
vertices that are close in space, face each other (opposite normals, each in
front of the other) and are far apart along the surface (graph distance); the
surface given to the tetrahedralization is pulled inwards there so that the gap
is wider than fTetWild's envelope and the two parts get separate tetrahedra.
The embedding then places each contact vertex in a tet of its own part.
"""

import hashlib
import json
import os
import tempfile
import time
import warnings as _warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from .anchors import choose_anchors, nearest_anchors
from .embedding import apply_embedding, embed_points
from .errors import Cancelled, MorphError
from .pipeline import MorphResult, _pieces, check_anchors, check_points, check_times, morph_tets
from .strain import signed_volumes
from .surface_layer import SurfaceLayer
from .target_fit import closest_rotations, fit_target, vertex_rotations
from . import target_fit as _target_fit
from .tetrahedralize import DEFAULT_RESOLUTION, default_cache_dir, tetrahedralize


@dataclass
class SurfaceMorphResult(MorphResult):
    """Frames of a surface morph: :class:`MorphResult` plus how it was made.

    anchors : (a, b, c) surface vertices used; tet_mesh : (points (p, 3),
    tets (m, 4), fitted target points (p, 3)) of the tet mesh the solve ran
    on; tet_anchors : its (a, b, c); fit : figures of the target fit
    ("iterations", "inverted_initial", "inverted", "residual_max",
    "residual_rms", ...); timings : seconds per phase ("contacts",
    "tetrahedralize", "embed", "fit", "solve", "map_back").
    """

    tet_mesh: tuple = ()
    tet_anchors: tuple = ()
    fit: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)


#: Progress split: tetrahedralization, target fit, solve (the rest is mapping back).
_STAGES = {"tet": (0.0, 0.30), "fit": (0.30, 0.45), "solve": (0.45, 0.98)}
#: A tet whose volume ratio falls below this fraction of its smaller end ratio is "crushed";
#: the solve is repeated without such tets at most this many times.
_CRUSH_FRACTION = 0.1
_CRUSH_RETRIES = 3
#: Two surface points closer than this (fraction of the tet edge length) may be a contact ...
_CONTACT_RADIUS = 0.3
#: ... if their surface graph distance exceeds this many times the tet edge length
#: and _CONTACT_DETOUR times their distance in space.
_CONTACT_GEODESIC = 1.0
_CONTACT_DETOUR = 5.0
#: Contact vertices are pulled inwards by this fraction of the tet edge length, with a
#: smooth falloff over this many times that distance along the surface.
_CONTACT_SHIFT = 0.25
_CONTACT_FALLOFF = 3.0


def morph_surface(source, target, faces, times, *, anchors=None, interpolation="linear",
                  rigid="slerp", resolution=None, progress=None, cancel=None, in_process=False,
                  cache_dir=None, solver_options=None):
    """Morph a triangle surface from ``source`` to ``target`` through a tet mesh.

    source, target : (n, 3) float, the same surface (shared ``faces``) in two shapes;
    faces : (f, 3) int; times : (k,) sorted floats (0 = source, 1 = target);
    anchors : (a, b, c) surface vertex indices for the reference points A, B, C, or None
    (automatic; the choice is returned in ``result.anchors``);
    interpolation : "linear" | "length"; rigid : "slerp" | "paper" (see ``morph_tets``);
    resolution : tet edges along the bounding-box diagonal (default 20);
    progress(fraction, message) covers tetrahedralization, fitting and solving;
    cancel : threading.Event, honoured in every phase (raises Cancelled);
    in_process : run fTetWild in this process instead of a child process;
    cache_dir : tetrahedralization cache directory;
    solver_options : the strain solver's stop rule (see ``morph_tets``), e.g. a looser
    ``ftol`` for a quick preview.

    Returns :class:`MorphResult`: frames (k, n, 3) float64; anchors (a, b, c) surface
    indices; stats per frame (from ``morph_tets``); ``fit`` (dict, see ``fit_target``)
    ``tet_mesh`` (tet_points, tets, target_tet_points), ``tet_anchors`` (the tet vertices
    used as A, B, C) and ``timings`` (seconds per phase: contacts, tetrahedralize, embed, fit,
    solve, map_back) as extra attributes.
    Frames at t = 0 and t = 1 are the inputs.
    """
    source, target, faces, times = _check_input(source, target, faces, times)
    n = len(source)
    if anchors is not None:
        anchors = check_anchors(anchors, n, "surface vertex")
    diag = float(np.linalg.norm(source.max(0) - source.min(0)))
    res = DEFAULT_RESOLUTION if resolution is None else resolution

    def stage(name):
        lo, hi = _STAGES[name]
        if progress is None:
            return None
        return lambda f, msg: progress(lo + (hi - lo) * min(max(float(f), 0.0), 1.0), msg)

    clock = _Clock()
    _check_cancel(cancel)
    try:
        res = float(res)
    except (TypeError, ValueError) as exc:
        raise MorphError(f"resolution must be a number, not {resolution!r}") from exc
    if not np.isfinite(res) or res <= 0:
        raise MorphError(f"resolution must be a positive number, not {resolution!r}")
    edge = diag / res
    store = _Store(cache_dir)
    key = store.key("contacts", source, faces, edge, _CONTACT_RADIUS, _CONTACT_GEODESIC,
                    _CONTACT_DETOUR, _CONTACT_SHIFT, _CONTACT_FALLOFF)
    hit = store.load(key, ("tet_input", "moved"))
    if hit is None:
        tet_input, moved = separate_contacts(source, faces, edge)
        store.save(key, tet_input=tet_input, moved=moved)
    else:
        tet_input, moved = hit["tet_input"], hit["moved"].astype(bool)
    clock.lap("contacts")
    tet_points, tets = tetrahedralize(tet_input, faces, resolution=resolution, progress=stage("tet"),
                                      cancel=cancel, in_process=in_process, cache_dir=cache_dir)
    clock.lap("tetrahedralize")
    _check_cancel(cancel)
    key = fit_key = store.key("fit", source, target, tet_input, tet_points, tets, *_fit_settings())
    hit = store.load(key, ("tet_index", "bary", "target_tets", "info"))
    if hit is None:
        tet_index, bary = embed_points(source, tet_points, tets)
        if np.any(moved):
            tet_index[moved], bary[moved] = _embed_moved(source[moved], tet_input[moved],
                                                         tet_points, tets)
        clock.lap("embed")
        _check_cancel(cancel)
        target_tets, fit = fit_target(tet_points, tets, tet_index, bary, target,
                                      progress=stage("fit"), cancel=cancel)
        store.save(key, tet_index=tet_index, bary=bary, target_tets=target_tets,
                   info=np.array(json.dumps(fit)))
    else:
        tet_index, bary, target_tets = hit["tet_index"], hit["bary"], hit["target_tets"]
        fit = json.loads(str(hit["info"]))
        clock.lap("embed")
        if progress is not None:
            progress(_STAGES["fit"][1], "fitted target tet mesh: cached")
    clock.lap("fit")
    warnings = []
    keep = signed_volumes(target_tets, tets) * np.sign(signed_volumes(tet_points, tets)) > 0
    if not np.all(keep):
        # last resort: leave the few tets the fit could not untangle out of the solve (their
        # vertices still move with the rest of the mesh)
        warnings.append(f"{int(np.sum(~keep))} tetrahedra of the fitted target tet mesh were inverted "
                        "and left out of the solve; a higher resolution may avoid this")
    # tets the fit unfolded have a made-up target shape: aiming the strain at it can crush
    # them on the way (measured on the camel), so they ride along with their neighbours
    repaired = np.zeros(len(tets), bool)
    repaired[np.asarray(fit.get("repaired_tets", []), np.int64)] = True
    keep = _without(keep, repaired, tets, len(tet_points))

    if anchors is None:
        anchors = _automatic_anchors(tet_points, tets, tet_index, source, target_tets)
    tet_anchors = _tet_anchors(anchors, tet_index, bary, tets)

    # a tet crushed flat on the way (its volume far below both ends': the line search keeps
    # it from inverting and it sticks there) spoils its neighbourhood; leave such tets out
    # and solve again. Which tets that is depends on the whole set-up, so it is cached too.
    key = store.key("keep", fit_key, keep, interpolation, rigid, np.asarray(tet_anchors))
    hit = store.load(key, ("keep",))
    if hit is not None and hit["keep"].shape == keep.shape:
        keep = hit["keep"].astype(bool)
    crushed_total = 0
    for attempt in range(_CRUSH_RETRIES + 1):
        r = morph_tets(tet_points, tets[keep], target_tets, times, anchors=tet_anchors,
                       interpolation=interpolation, rigid=rigid, progress=stage("solve"),
                       cancel=cancel, solver_options=solver_options)
        crushed = _crushed(r.frames, tet_points, tets, target_tets, keep)
        if not np.any(crushed) or attempt == _CRUSH_RETRIES:
            break
        trial = _without(keep, crushed, tets, len(tet_points))
        if trial is keep:
            break
        keep = trial
        crushed_total += int(crushed.sum())
        if progress is not None:
            progress(_STAGES["solve"][0], f"{crushed_total} tets were crushed on the way: solving again without them")
    if hit is None:
        store.save(key, keep=keep)
    if np.any(crushed):
        warnings.append(f"{int(crushed.sum())} tetrahedra are crushed to under a tenth of their volume "
                        "half-way; a different resolution may avoid this")
    clock.lap("solve")
    _check_cancel(cancel)
    if progress is not None:
        progress(0.98, "mapping the surface back")

    frames = apply_embedding(tet_index, bary, tets, r.frames)
    # residual in a local frame that turns with the shape: M_i(t) = barycentric blend (weights
    # clamped to >= 0) of the rotations of the tet's corners; added as t * M_i(t) M_i(1)^-1 r_i
    residual = target - apply_embedding(tet_index, bary, tets, target_tets)
    corners = tets[tet_index]                                         # (n, 4)
    wts = np.clip(bary, 0.0, None)
    wts /= np.maximum(wts.sum(axis=1, keepdims=True), 1e-300)
    M1 = np.einsum("nc,ncij->nij", wts, vertex_rotations(tet_points, tets, target_tets)[corners])
    # corners turned far apart (det of the blend near 0): keep that residual in world axes
    flat = np.abs(np.linalg.det(M1)) < 1e-3
    M1[flat] = np.eye(3)
    local = np.linalg.solve(M1, residual[:, :, None])[:, :, 0]
    Vt = vertex_rotations(tet_points, tets, r.frames)                 # (k, p, 3, 3)
    # surface detail the tets do not carry: the gradient-domain layer, placed by this map-back
    layer = SurfaceLayer(source, target, faces, _face_rotations(M1, faces), diag)
    for i, t in enumerate(times):  # per frame: (n, 3, 3) blend, no (k, n, 3, 3) array
        if t != 0.0:
            Mt = np.einsum("nc,ncij->nij", wts, Vt[i][corners])
            Mt[flat] = np.eye(3)
            frames[i] += t * np.einsum("nij,nj->ni", Mt, local)
            frames[i] = layer.frame(t, _face_rotations(Mt, faces), frames[i])
    frames[times == 0.0] = source
    frames[times == 1.0] = target
    clock.lap("map_back")
    if progress is not None:
        progress(1.0, "done")

    return SurfaceMorphResult(times=r.times, frames=frames, stats=r.stats,
                              warnings=list(dict.fromkeys(warnings + list(r.warnings))),
                              anchors=tuple(int(a) for a in anchors),
                              tet_mesh=(tet_points, tets, target_tets),
                              tet_anchors=tuple(int(a) for a in tet_anchors), fit=fit,
                              timings=clock.laps)


# ----------------------------------------------------------------------------------- input


#: Bump when contacts, embedding or fit change their output for the same input.
_PREP_VERSION = 3


def _without(keep, drop, tets, n):
    """``keep & ~drop`` (both (m,) bool), unless leaving those tets out cuts the mesh into
    more pieces or leaves a vertex in no tet: then ``keep`` itself, unchanged."""
    trial = keep & ~drop
    if not np.any(keep & drop) or _pieces(n, tets[trial])[0] != _pieces(n, tets[keep])[0] or \
            len(np.unique(tets[trial])) != len(np.unique(tets[keep])):
        return keep
    return trial


def _crushed(frames, tet_points, tets, target_tets, keep):
    """Kept tets whose volume ratio somewhere in ``frames`` (k, p, 3) is below a tenth of
    the smaller of its ratios at the two ends; (m,) bool."""
    v0 = signed_volumes(tet_points, tets)
    floor = _CRUSH_FRACTION * np.minimum(1.0, signed_volumes(target_tets, tets) / v0)
    low = np.full(len(tets), np.inf)
    for X in frames:
        np.minimum(low, signed_volumes(X, tets) / v0, out=low)
    return keep & (low < floor)


def _fit_settings():
    f = _target_fit
    return (_PREP_VERSION, f.SURFACE_WEIGHT, f.OUTSIDE_FALLOFF, f.MAX_ITERATIONS, f.MIN_ITERATIONS,
            f.ROUND_ITERATIONS, f.TOLERANCE, f.MAX_ROUNDS, f.WEIGHT_DROP, f.RINGS,
            f.MIN_VOLUME_RATIO, f.MAX_DISTORTION, f.UNTANGLE_RINGS)


class _Store:
    """Content-addressed cache of the contact, embedding and fit results (next to the tets)."""

    def __init__(self, cache_dir):
        self.dir = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()

    @staticmethod
    def key(tag, *parts):
        h = hashlib.sha256(f"strain_morph-surface-{tag}-v{_PREP_VERSION}|".encode())
        for a in parts:
            if isinstance(a, np.ndarray):
                h.update(f"{a.dtype.str}{a.shape}".encode())
                h.update(np.ascontiguousarray(a).tobytes())
            else:
                h.update(repr(a).encode())
            h.update(b"|")
        return f"{tag}-{h.hexdigest()}"

    def load(self, key, names):
        path = self.dir / f"{key}.npz"
        if not path.is_file():
            return None
        try:
            with np.load(path) as data:
                return {n: np.array(data[n]) for n in names}
        except (OSError, ValueError, KeyError, EOFError) as exc:
            _warnings.warn(f"ignoring unreadable cache file {path}: {exc}", RuntimeWarning,
                           stacklevel=3)
            return None

    def save(self, key, **arrays):
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=self.dir, suffix=".part.npz")
            os.close(fd)
            np.savez(tmp, **arrays)
            os.replace(tmp, self.dir / f"{key}.npz")
        except OSError as exc:
            _warnings.warn(f"could not write the cache in {self.dir}: {exc}", RuntimeWarning,
                           stacklevel=3)


class _Clock:
    def __init__(self):
        self.laps = {}
        self._t = time.perf_counter()

    def lap(self, name):
        now = time.perf_counter()
        self.laps[name] = now - self._t
        self._t = now



def _faces(f, n, name="faces"):
    arr = np.asarray(f)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise MorphError(f"{name} must be an (f, 3) array of triangles, got shape {arr.shape}; "
                         "triangulate the mesh first")
    if len(arr) == 0:
        raise MorphError(f"{name} is empty: the mesh has no triangles")
    if not np.issubdtype(arr.dtype, np.integer):
        if not np.issubdtype(arr.dtype, np.number) or not np.all(np.isfinite(arr)) \
                or np.any(arr != np.round(arr)):
            raise MorphError(f"{name} must hold integer vertex indices")
    arr = arr.astype(np.int64)
    out = (arr < 0) | (arr >= n)
    if np.any(out):
        i = int(np.argmax(np.any(out, axis=1)))
        raise MorphError(f"face {i} {arr[i].tolist()} has a vertex index out of range 0..{n - 1}")
    s = np.sort(arr, axis=1)
    rep = np.any(s[:, 1:] == s[:, :-1], axis=1)
    if np.any(rep):
        i = int(np.argmax(rep))
        raise MorphError(f"face {i} {arr[i].tolist()} repeats a vertex; remove degenerate faces")
    return arr


def _check_input(source, target, faces, times):
    source = check_points(source, "source")
    target = check_points(target, "target")
    if len(source) != len(target):
        raise MorphError(f"source and target have different vertex counts ({len(source)} != "
                         f"{len(target)}); they must be the same mesh in two shapes")
    if isinstance(faces, (tuple, list)) and len(faces) == 2 and all(
            np.asarray(f).ndim == 2 for f in faces):
        f0, f1 = (_faces(f, len(source), name) for f, name in zip(faces, ("source faces", "target faces")))
        if f0.shape != f1.shape:
            raise MorphError(f"source and target have different face counts ({len(f0)} != {len(f1)})")
        diff = np.any(f0 != f1, axis=1)
        if np.any(diff):
            i = int(np.argmax(diff))
            raise MorphError(f"source and target faces differ first at face {i}: {f0[i].tolist()} "
                             f"!= {f1[i].tolist()}; they must share one connectivity")
        faces = f0
    else:
        faces = _faces(faces, len(source))
    for X, name in ((source, "source"), (target, "target")):
        area = 0.5 * np.linalg.norm(np.cross(X[faces[:, 1]] - X[faces[:, 0]],
                                             X[faces[:, 2]] - X[faces[:, 0]]), axis=1).sum()
        d = np.linalg.norm(X.max(0) - X.min(0))
        if not area > 1e-12 * max(d, 1e-300) ** 2 or d == 0:
            raise MorphError(f"the {name} mesh has zero area (all its triangles are degenerate)")
    times = check_times(times)
    return source, target, faces, times


def _check_cancel(cancel):
    if cancel is not None and cancel.is_set():
        raise Cancelled("cancelled")


# ------------------------------------------------------------------------------- embedding


def barycentric(points, corners):
    """Barycentric coordinates of points in given tetrahedra (not clamped).

    points : (n, 3); corners : (n, 4, 3). Returns (n, 4), rows sum to 1.
    """
    D = np.swapaxes(corners[:, 1:] - corners[:, :1], 1, 2)
    lam = np.linalg.solve(D, (points - corners[:, 0])[:, :, None])[:, :, 0]
    return np.concatenate([1.0 - lam.sum(axis=1, keepdims=True), lam], axis=1)


def _embed_moved(points, pulled, tet_points, tets, k=16):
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


def _face_rotations(M, faces):
    """Rotation of every triangle (f, 3, 3) from per-vertex frames M (n, 3, 3)."""
    return closest_rotations(M[faces].sum(axis=1))


def _tet_anchors(anchors, tet_index, bary, tets):
    """Tet vertex of each surface anchor: the corner with the largest barycentric weight."""
    a = np.asarray(anchors, dtype=np.int64)
    corner = np.argmax(bary[a], axis=1)
    tv = tets[tet_index[a], corner]
    if len(set(tv.tolist())) < 3:
        raise MorphError(f"anchors {a.tolist()} are too close together for the tet mesh (they map "
                         "to the same tet vertex); pick vertices farther apart or raise the resolution")
    return tuple(int(v) for v in tv)


def _automatic_anchors(tet_points, tets, tet_index, source, target_tets):
    """Surface anchors from the engine's automatic choice on the largest piece of the tet mesh."""
    p = len(tet_points)
    g = coo_matrix((np.ones(3 * len(tets)), (np.repeat(tets[:, 0], 3), tets[:, 1:].ravel())), shape=(p, p))
    from scipy.sparse.csgraph import connected_components
    _, label = connected_components(g, directed=False)
    tet_label = label[tets[:, 0]]
    main = int(np.argmax(np.bincount(tet_label)))
    abc = choose_anchors(tet_points, tets[tet_label == main], target_tets)
    on_main = np.flatnonzero(tet_label[tet_index] == main)
    if len(on_main) < 3:
        on_main = np.arange(len(source))
    return nearest_anchors(tet_points[list(abc)], source, on_main)


# ------------------------------------------------------------------------------ contacts


def _vertex_normals(points, faces):
    fn = np.cross(points[faces[:, 1]] - points[faces[:, 0]], points[faces[:, 2]] - points[faces[:, 0]])
    vn = np.zeros_like(points)
    for k in range(3):
        np.add.at(vn, faces[:, k], fn)
    ln = np.linalg.norm(vn, axis=1)
    ok = ln > 0
    vn[ok] /= ln[ok, None]
    return vn, ok


def _surface_graph(points, faces):
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    w = np.linalg.norm(points[e[:, 0]] - points[e[:, 1]], axis=1)
    n = len(points)
    g = coo_matrix((w + 1e-300, (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    return g.maximum(g.T)


def find_contacts(points, faces, edge):
    """Surface vertices where two parts of the surface touch.

    points : (n, 3); faces : (f, 3); edge : tet edge length. Returns (i, j) (c,) int arrays of
    vertex pairs closer than ``_CONTACT_RADIUS * edge`` in space, facing each other across a
    gap (each in front of the other, as seen along its normal), and farther apart along the surface
    (edge graph of normal-aware vertex clusters) than ``_CONTACT_GEODESIC * edge`` and
    ``_CONTACT_DETOUR`` times their distance.
    """
    radius = _CONTACT_RADIUS * edge
    if radius <= 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    normals, ok = _vertex_normals(points, faces)
    # candidates in front of each vertex: a ball of radius ~r/2 centred r/2 along its normal
    # holds the other sheet's vertices (also touching ones) but only a small part of its own
    # flat neighbourhood (cheap on dense meshes)
    centres = points[ok] + 0.5 * radius * normals[ok]
    pairs = cKDTree(centres).sparse_distance_matrix(cKDTree(points), 0.55 * radius,
                                                    output_type="ndarray")
    if len(pairs) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    i = np.flatnonzero(ok)[pairs["i"]]
    j = pairs["j"].astype(np.int64)
    d = points[j] - points[i]
    ln = np.linalg.norm(d, axis=1)
    a = np.einsum("ij,ij->i", normals[i], d) / np.maximum(ln, 1e-300)
    b = -np.einsum("ij,ij->i", normals[j], d) / np.maximum(ln, 1e-300)
    # in front of each other (the two sides of a thin sheet are behind each other)
    facing = ok[i] & ok[j] & (a + b > 0.5) & (np.minimum(a, b) > -0.2)
    i, j, ln = i[facing], j[facing], ln[facing]
    if len(i) == 0:
        return i, j
    # surface distance on a coarse graph: vertices clustered by (cell of size r/2, normal octant),
    # so facing sheets never share a cluster; error about one cell
    limit = max(_CONTACT_GEODESIC * edge, _CONTACT_DETOUR * radius) * 1.01 + radius
    cell = 0.5 * radius
    key = np.concatenate([np.floor((points - points.min(0)) / cell).astype(np.int64),
                          (normals > 0).astype(np.int64)], axis=1)
    # one int64 per row (lexicographic, like unique(axis=0), which holds the GIL far longer)
    dims = key.max(axis=0) + 1
    if np.prod(dims.astype(float)) < 2.0**62:
        _, cl = np.unique(np.ravel_multi_index(key.T, dims), return_inverse=True)
    else:
        _, cl = np.unique(key, axis=0, return_inverse=True)
    cl = cl.ravel()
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
    ci, cj = cl[i], cl[j]
    src, inv = np.unique(ci, return_inverse=True)
    far = np.zeros(len(i), bool)
    chunk = max(1, int(2e6 // nc))
    for s in range(0, len(src), chunk):  # bounded Dijkstra from the candidate clusters, in chunks
        D = dijkstra(graph, indices=src[s:s + chunk], limit=limit)
        sel = (inv >= s) & (inv < s + chunk)
        far[sel] = D[inv[sel] - s, cj[sel]] > np.maximum(_CONTACT_GEODESIC * edge,
                                                         _CONTACT_DETOUR * ln[sel]) + cell
    return i[far], j[far]


def separate_contacts(points, faces, edge):
    """Surface to tetrahedralize: ``points`` pulled inwards where parts touch.

    Returns (shifted (n, 3), moved (n,) bool). Vertices in contact pairs move by
    ``_CONTACT_SHIFT * edge`` against their normal, their surroundings (up to
    ``_CONTACT_FALLOFF`` times that distance along the surface) the same way as their nearest
    contact vertex, by a smoothly decreasing amount.
    """
    i, j = find_contacts(points, faces, edge)
    moved = np.zeros(len(points), bool)
    if len(i) == 0:
        return points, moved
    contact = np.unique(np.concatenate([i, j]))
    shift = _CONTACT_SHIFT * edge
    reach = _CONTACT_FALLOFF * shift
    dist, _, nearest = dijkstra(_surface_graph(points, faces), indices=contact, min_only=True,
                                limit=reach, return_predecessors=True)
    w = np.clip(1.0 - dist / reach, 0.0, 1.0)
    w = w * w * (3.0 - 2.0 * w)  # smoothstep falloff
    moved = w > 0
    normals, _ = _vertex_normals(points, faces)
    # every moved vertex goes the way its nearest contact vertex goes (against that one's normal)
    out = points.copy()
    out[moved] -= (shift * w[moved])[:, None] * normals[nearest[moved]]
    return out, moved
