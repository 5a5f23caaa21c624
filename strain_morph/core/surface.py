"""Morph frames of two consistent surface meshes through a tet mesh of the source.

A chain of stages, each in a module of its own, the costly ones cached by content
(``cache``: one key per stage from its inputs and a frozen settings object)::

    contacts          touching parts pulled apart for the tet mesh      (contacts)
    tetrahedralize    the lattice's cube copies, or fTetWild            (lattice,          0.00-0.30
                      at the solver's resolution                         tetrahedralize)
    embed             the surface in the tets, barycentric (the         (embedding, contacts)
                      lattice names each vertex's tet)
    fit               the target tet mesh, volumetric ARAP              (target_fit)       0.30-0.45
    solve             the strain-field morph of the tet mesh            (pipeline)         0.45-0.98
    map back          the surface rides on the tets; what they do not
                      carry, the gradient-domain layer interpolates     (map_back, surface_layer)

:func:`run_stages` runs the chain for K >= 2 keys: :func:`morph_surface` is its K = 2
case, ``sequence.morph_sequence`` the general one. Warnings of every stage travel in the
result.
"""

import json
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack
import time
from dataclasses import dataclass, field

import numpy as np

from .cache import ContentCache
from .contacts import ContactSettings, embed_contacts, separate_contacts
from .embedding import barycentric, embed_points
from .checks import check_anchors, check_cells, check_points, check_times
from .errors import Cancelled, MorphError
from .interpolation import check_volume
from . import parallel
from .map_back import SurfaceMapper
from .parallel import parallel_map
from .splines import KeySpline
from .pipeline import MorphResult, _pieces, morph_tets
from .strain import signed_volumes
from .surface_reference import (anchor_tet_vertices, frame_weights, held_tet_vertices,
                                surface_anchors)
from .meshes import vertex_areas
from .target_fit import FitSettings, fit_target
from .weld import Weld
from .tetrahedralize import (DEFAULT_MESHER, MESHERS, check_resolution, lattice_mesh,
                             tetrahedralize)

#: Bump when a stage's output for the same input and settings changes (invalidates the cache).
VERSION = 8


@dataclass(frozen=True)
class SurfaceSettings:
    """The settings of the cached stages (the cache keys on them)."""

    contacts: ContactSettings = ContactSettings()
    fit: FitSettings = FitSettings()


@dataclass
class SurfaceMorphResult(MorphResult):
    """Frames of a surface morph: :class:`MorphResult` plus how it was made.

    anchors : (a, b, c) surface vertices used; tet_mesh : (points (p, 3),
    tets (m, 4), fitted target points (p, 3)) of the tet mesh the solve ran
    on; tet_anchors : its (a, b, c); fit : figures of the target fit
    ("iterations", "inverted_initial", "inverted", "residual_max",
    "residual_rms", ...); timings : seconds per stage ("contacts",
    "tetrahedralize", "embed", "fit", "solve", "map_back").
    """

    tet_mesh: tuple = ()
    tet_anchors: tuple = ()
    fit: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)


#: Progress split: tetrahedralization, target fit, solve (the rest is mapping back).
_STAGES = {"tet": (0.0, 0.30), "fit": (0.30, 0.45), "solve": (0.45, 0.98)}
#: A tet whose volume ratio falls below this fraction of its smaller end ratio on the way
#: is reported as crushed.
_CRUSH_FRACTION = 0.1
#: The advice of the warnings about the volume mesh (the Blender layer words it for a preview).
RESOLUTION_ADVICE = "another resolution (one step lower or higher) may avoid this"
_DEFAULTS = SurfaceSettings()


def morph_surface(source, target, faces, times, *, anchors=None, interpolation="linear",
                  rigid="slerp", volume="linear", resolution=None, progress=None, cancel=None,
                  in_process=False, cache_dir=None, solver_options=None, mesher=DEFAULT_MESHER,
                  rotation_fits=None):
    """Morph a triangle surface from ``source`` to ``target`` through a tet mesh.

    source, target : (n, 3) float, the same surface (shared ``faces``) in two shapes;
    faces : (f, 3) int, or a pair (source faces, target faces) that must agree;
    times : (k,) sorted floats (0 = source, 1 = target; others extrapolate);
    anchors : (a, b, c) surface vertex indices for the reference points A, B, C, or None:
    the frame of each shape is then the least-squares rigid motion of the surface as the tets
    carry it, of its vertices identical in source and target when they hold three off one
    line (what is still stays still), else of all of it (``region_frame``);
    ``result.anchors`` then holds three vertices on the part that deforms least, a start for
    setting A, B, C by hand;
    interpolation : "linear" | "length"; rigid : "slerp" | "paper"; volume : "linear" |
    "strain" (see ``morph_tets``; with "linear" a closed surface encloses the straight line
    between the two volumes, otherwise the tets' volume plus the share of what they do not
    follow, ``map_back``);
    resolution : tet edges along the bounding-box diagonal (default 20; the lattice's cube
    edge is diagonal / resolution);
    progress(fraction, message) covers every stage;
    cancel : threading.Event, honoured in every stage (raises Cancelled);
    in_process : run fTetWild in this process instead of a child process;
    cache_dir : the cache directory (see ``cache``);
    solver_options : the strain solver's stop rule (see ``morph_tets``), e.g. a looser
    ``ftol`` for a quick preview;
    mesher : "lattice" (default: copies of the lattice cubes that hold the solid, one per
    piece of it, the same for the same input; ``core.lattice``) or "ftetwild" (fTetWild's tet
    mesh, whose boundary follows the surface; different from run to run, cached);
    rotation_fits : the surface layer's local/global steps that fit its triangles' rotations
    to the surface (None: ``surface_layer.ROTATION_FITS``; 0 for a quick preview).

    The stages are :func:`run_stages`'s, with the solve of ``morph_tets`` and the map back of
    ``map_back.SurfaceMapper``. Returns :class:`SurfaceMorphResult` with frames (k, n, 3)
    float64; frames at t = 0 and t = 1 are the inputs.
    """
    source, target, faces, times = _check_input(source, target, faces, times)
    check_volume(volume)
    if anchors is not None:
        anchors = check_anchors(anchors, len(source), "surface vertex")
    weld = Weld([source, target], faces)  # copies of a vertex (a seam) morph as one
    (source, target), faces, anchors = weld.keys, weld.faces, weld.welded(anchors)

    def solve(tets, key_tets, tet_anchors, frame_weights, progress, on_frame):
        return morph_tets(key_tets[0], tets, key_tets[1], times, anchors=tet_anchors,
                          interpolation=interpolation, rigid=rigid, volume=volume,
                          progress=progress,
                          cancel=cancel, solver_options=solver_options, on_frame=on_frame,
                          frame_weights=frame_weights)

    def map_back(tet_mesh, embedding, scale):
        return SurfaceMapper([source, target], faces, tet_mesh, embedding, times, scale,
                             KeySpline([0.0, 1.0]), still=anchors is None,
                             linear_volume=volume == "linear", rotation_fits=rotation_fits)

    result = run_stages([source, target], faces, solve, map_back, anchors=anchors,
                        resolution=resolution, progress=progress, cancel=cancel,
                        in_process=in_process, cache_dir=cache_dir, mesher=mesher)
    result.fit = result.fit[0]
    return weld.unweld_result(result, ((times == 0.0, 0), (times == 1.0, 1)), anchors is None)


def run_stages(keys, faces, solve, map_back, *, anchors=None, resolution=None, progress=None,
               cancel=None, in_process=False, cache_dir=None, mesher=DEFAULT_MESHER):
    """The chain of stages of a surface morph through K >= 2 keys (the module docstring).

    keys : K checked (n, 3) surfaces, the first the source; faces : (f, 3) checked;
    solve(tets, key_tets, tet_anchors, frame_weights, progress, on_frame) -> :class:`MorphResult`:
    the morph of the tet mesh (p points) through ``key_tets`` (K (p, 3), the first the source
    tet mesh) with the tets (m', 4) kept in the solve, its frames from the tet anchors or (when
    they are None) from the region of ``frame_weights`` (p,), calling on_frame(i, tet_frame)
    (or not, when None) as each frame is final; map_back(tet_mesh, embedding, scale) -> a
    :class:`map_back.SurfaceMapper` of tet_mesh (tet_points (p, 3), tets (m, 4), key_tets) and
    embedding (tet_index (n,), bary (n, 4)). With several cores the surface frames are mapped
    back on other threads while the solve goes on;
    the other arguments are :func:`morph_surface`'s. Tets inverted in the fit of any key are
    left out of the solve; automatic anchors are chosen towards the last key.
    Returns :class:`SurfaceMorphResult` whose ``tet_mesh`` holds the last key's fitted tet
    mesh and whose ``fit`` is the list of the K - 1 fits' figures.
    """
    source, K = keys[0], len(keys)
    res = check_resolution(resolution)
    _check_mesher(mesher)
    if anchors is not None:
        anchors = check_anchors(anchors, len(source), "surface vertex")
    diag = float(np.linalg.norm(source.max(0) - source.min(0)))
    settings = _DEFAULTS

    def stage(name, part=0, parts=1):
        lo, hi = _STAGES[name]
        if parts > 1:
            lo, hi = lo + (hi - lo) * (part / parts), lo + (hi - lo) * ((part + 1) / parts)
        if progress is None:
            return None
        return lambda f, msg: progress(lo + (hi - lo) * min(max(float(f), 0.0), 1.0), msg)

    clock = _Clock()
    warnings = []
    cache = ContentCache(cache_dir)
    _check_cancel(cancel)
    tet_input, moved, tet_points, tets, hosts = source_tet_mesh(
        source, faces, res, cache=cache, warnings=warnings, settings=settings, clock=clock,
        progress=stage("tet"), cancel=cancel, in_process=in_process, mesher=mesher)
    _check_cancel(cancel)

    key_fits = _fit_keys(keys, faces, tet_input, moved, tet_points, tets, hosts, cache=cache,
                         settings=settings, clock=clock, progress=stage("fit"), cancel=cancel)
    tet_index, bary = key_fits[-1][:2]
    key_tets = [tet_points] + [f[2] for f in key_fits]
    fits = [f[3] for f in key_fits]
    keep = np.ones(len(tets), bool)
    for X_tets in key_tets[1:]:
        keep &= signed_volumes(X_tets, tets) * np.sign(signed_volumes(tet_points, tets)) > 0
    _check_cancel(cancel)
    if not np.all(keep):
        # last resort: the few tets even untangling could not unfold are left out of the
        # solve (their vertices still move with the rest of the mesh)
        fitted = "the fitted target tet mesh" if K == 2 else "the fitted key tet meshes"
        warnings.append(f"{int(np.sum(~keep))} tetrahedra of {fitted} were inverted and left "
                        "out of the solve (their vertices follow their neighbours); "
                        + RESOLUTION_ADVICE)

    if anchors is None:
        tet_anchors, weights = None, frame_weights(keys, faces, tet_index, bary, tets,
                                                    len(tet_points))
    else:
        tet_anchors, weights = anchor_tet_vertices(anchors, tet_index, bary, tets), None
    r, mapper = _solve_and_map(solve, map_back, tets[keep], key_tets, tet_anchors, weights,
                               ((tet_points, tets, key_tets), (tet_index, bary), diag),
                               stage("solve"))
    try:  # the map back's threads and BLAS limit end here whatever happens
        if anchors is None:
            tet_anchors = r.anchors
            anchors = surface_anchors(tet_points, tets, tet_index, source, tet_anchors)
        crushed = np.ones(int(keep.sum()), bool)
        for X_tets in key_tets[1:]:
            crushed &= _crushed(r.frames, tet_points, tets[keep], X_tets)
        if np.any(crushed):
            warnings.append(f"{int(crushed.sum())} tetrahedra are crushed to under a tenth of their "
                            f"volume on the way; {RESOLUTION_ADVICE}")
        clock.lap("solve")
        _check_cancel(cancel)
        if progress is not None:
            progress(0.98, "mapping the surface back")
        frames = mapper()
    finally:
        mapper.close()
    clock.lap("map_back")
    if progress is not None:
        progress(1.0, "done")
    return SurfaceMorphResult(times=r.times, frames=frames, stats=r.stats,
                              warnings=list(dict.fromkeys(cache.warnings + warnings + list(r.warnings))),
                              anchors=tuple(int(a) for a in anchors),
                              tet_mesh=(tet_points, tets, key_tets[-1]),
                              tet_anchors=tuple(int(a) for a in tet_anchors), fit=fits,
                              timings=clock.laps)


def _solve_and_map(solve, map_back, tets, key_tets, tet_anchors, weights, mapping, progress):
    """The solve, with the surface frames mapped back on other threads as the frames come
    (one core: after the solve). mapping : map_back's arguments. Returns (the solve's
    :class:`MorphResult`, a callable that waits for and returns the surface frames); its
    ``close()`` ends the map back's threads and the BLAS limit when the frames are not wanted.

    The pool has a thread per core: while the solve runs they share the cores with it, and the
    frames still to map when it ends (the map back of a frame can take longer than its solve)
    are mapped on all of them."""
    threads = parallel.workers()
    if threads < 2:
        r = solve(tets, key_tets, tet_anchors, weights, progress, None)

        def frames():
            mapper = map_back(*mapping)
            parallel_map(lambda i: mapper.map(i, r.frames[i]), len(r.frames))
            return mapper.finish()

        frames.close = lambda: None
        return r, frames
    blas = ExitStack()  # one BLAS thread while the solve and the map back share the cores
    blas.enter_context(parallel.single_threaded_blas())
    pool = ThreadPoolExecutor(threads)
    blas.callback(pool.shutdown, wait=True, cancel_futures=True)
    setup = pool.submit(map_back, *mapping)
    jobs = []
    try:
        r = solve(tets, key_tets, tet_anchors, weights, progress,
                  lambda i, X: jobs.append(pool.submit(lambda: setup.result().map(i, X))))
    except BaseException:
        blas.close()
        raise

    def frames():
        try:
            for job in jobs:
                job.result()
            return setup.result().finish()
        finally:
            blas.close()

    frames.close = blas.close  # (idempotent) when the frames are not wanted after all
    return r, frames


def source_tet_mesh(source, faces, resolution, *, cache, warnings, settings=_DEFAULTS, clock=None,
                    progress=None, cancel=None, in_process=False, mesher=DEFAULT_MESHER):
    """The stages that depend on the source alone: contacts, then the tet mesh (both cached).

    source : (n, 3); faces : (f, 3) int64; resolution : a checked resolution; cache :
    :class:`ContentCache`; warnings : list the stages' warnings are added to.
    Returns (tet_input (n, 3): the source with contacts pulled apart, moved (n,) bool,
    tet_points (p, 3), tets (m, 4), hosts: (n,) int, the tet of each source vertex known from
    the mesher (``mesher="lattice"``: the tet of its piece of solid, found at its ``tet_input``
    position), or None (fTetWild: the embedding searches)). Run ahead of
    :func:`morph_surface` (same cache), it leaves the morph the target fit onwards.
    """
    _check_mesher(mesher)
    edge = float(np.linalg.norm(source.max(0) - source.min(0))) / resolution
    key = cache.key("contacts", VERSION, settings.contacts, source, faces, np.array([edge]))
    hit = cache.load(key, ("tet_input", "moved"))
    if hit is None:
        tet_input, moved = separate_contacts(source, faces, edge, settings.contacts)
        cache.save(key, tet_input=tet_input, moved=moved)
    else:
        tet_input, moved = hit["tet_input"], hit["moved"].astype(bool)
    if clock is not None:
        clock.lap("contacts")
    if mesher == "lattice":
        _check_cancel(cancel)
        tet_points, tets, hosts = lattice_mesh(tet_input, faces, resolution, cache=cache)
        if progress is not None:
            progress(1.0, f"tetrahedralization (lattice): {len(tet_points)} vertices, "
                          f"{len(tets)} tets")
    else:
        tet_points, tets = tetrahedralize(tet_input, faces, resolution=resolution,
                                          progress=progress, cancel=cancel,
                                          in_process=in_process, cache=cache, warnings=warnings)
        hosts = None
    if clock is not None:
        clock.lap("tetrahedralize")
    return tet_input, moved, tet_points, tets, hosts


def _fit_keys(keys, faces, tet_input, moved, tet_points, tets, hosts, *, cache, settings, clock,
              progress, cancel):
    """:func:`fit_stage` for every key after the source, one after the other, with one
    embedding of the source for all: [(tet_index, bary, target_tets, fit figures)], one per key.
    Their progress is reported as one; ``clock`` gets the sums over the keys. (Not on threads:
    a fit is many small numpy steps that hold the interpreter's lock, see docs/performance.md.)"""
    count = len(keys) - 1
    embedding = _Embedding(keys[0], tet_input, moved, tet_points, tets, hosts)  # one for all keys
    out, clocks = [], []
    for k in range(count):
        part = None if progress is None else (
            lambda f, msg, k=k: progress((k + min(max(float(f), 0.0), 1.0)) / count, msg))
        clocks.append(_Clock() if count > 1 else clock)
        out.append(fit_stage(keys[0], keys[k + 1], tet_input, moved, tet_points, tets,
                             faces=faces, hosts=hosts, cache=cache, settings=settings,
                             clock=clocks[-1], progress=part, cancel=cancel, embedding=embedding))
        _check_cancel(cancel)
    if count > 1:
        clock.record({name: sum(c.laps.get(name, 0.0) for c in clocks) for name in ("embed", "fit")})
    return out


class _Embedding:
    """The source (n, 3) in the tet mesh, (tet_index (n,), bary (n, 4)): computed at the first
    call, copies of the same arrays at every later one. With ``hosts`` (n,) from the mesher
    the tets are those; without, found by ``embed_points`` (contact vertices by
    ``embed_contacts``)."""

    def __init__(self, source, tet_input, moved, tet_points, tets, hosts=None):
        self._inputs, self._value = (source, tet_input, moved, tet_points, tets, hosts), None

    def __call__(self):
        if self._value is None:
            source, tet_input, moved, tet_points, tets, hosts = self._inputs
            if hosts is not None:
                tet_index = np.asarray(hosts, np.int64).copy()
                bary = barycentric(source, tet_points[tets[tet_index]])
                self._value = tet_index, bary
                return tet_index.copy(), bary.copy()
            tet_index, bary = embed_points(source, tet_points, tets)
            if np.any(moved):
                tet_index[moved], bary[moved] = embed_contacts(source[moved], tet_input[moved],
                                                               tet_points, tets)
            self._value = tet_index, bary
        return self._value[0].copy(), self._value[1].copy()


def fit_stage(source, target, tet_input, moved, tet_points, tets, *, faces, cache,
              settings=_DEFAULTS, clock, progress=None, cancel=None, embedding=None, hosts=None):
    """The embed and fit stages (cached together): the source in the tet mesh and the tet mesh
    fitted to ``target`` (n, 3), each vertex weighted by its share of the source surface
    (faces (f, 3)). The other inputs are :func:`source_tet_mesh`'s; embedding : an
    :class:`_Embedding` of them shared by several keys' fits (None: one of its own, with
    ``hosts``).
    Returns (tet_index (n,), bary (n, 4), target_tets (p, 3), fit figures dict)."""
    key = cache.key("fit", VERSION, settings, source, target, faces, tet_input, tet_points, tets,
                    np.full(1, -1) if hosts is None else np.asarray(hosts, np.int64))
    hit = cache.load(key, ("tet_index", "bary", "target_tets", "info"))
    if hit is None:
        if embedding is None:
            embedding = _Embedding(source, tet_input, moved, tet_points, tets, hosts)
        tet_index, bary = embedding()
        clock.lap("embed")
        _check_cancel(cancel)
        target_tets, fit = fit_target(tet_points, tets, tet_index, bary, target,
                                      settings=settings.fit, progress=progress,
                                      cancel=cancel,
                                      pinned=held_tet_vertices(source, target, tet_index,
                                                                tets, len(tet_points)),
                                      point_weights=vertex_areas(source, faces))
        cache.save(key, tet_index=tet_index, bary=bary, target_tets=target_tets,
                   info=np.array(json.dumps(fit)))
    else:
        tet_index, bary, target_tets = hit["tet_index"], hit["bary"], hit["target_tets"]
        fit = json.loads(str(hit["info"]))
        clock.lap("embed")
        if progress is not None:
            progress(1.0, "fitted target tet mesh: cached")
    clock.lap("fit")
    return tet_index, bary, target_tets, fit


def _without(keep, drop, tets, n):
    """``keep & ~drop`` (both (m,) bool), unless leaving those tets out cuts the mesh into
    more pieces or leaves a vertex in no tet: then ``keep`` itself, unchanged."""
    trial = keep & ~drop
    if not np.any(keep & drop) or _pieces(n, tets[trial])[0] != _pieces(n, tets[keep])[0] or \
            len(np.unique(tets[trial])) != len(np.unique(tets[keep])):
        return keep
    return trial


def _crushed(frames, tet_points, tets, target_tets):
    """Tets (m,) bool whose volume ratio somewhere in ``frames`` (k, p, 3) falls below
    _CRUSH_FRACTION of the smaller of its ratios at the two ends."""
    v0 = signed_volumes(tet_points, tets)
    floor = _CRUSH_FRACTION * np.minimum(1.0, signed_volumes(target_tets, tets) / v0)
    low = np.full(len(tets), np.inf)
    for X in frames:
        np.minimum(low, signed_volumes(X, tets) / v0, out=low)
    return low < floor


class _Clock:
    def __init__(self):
        self.laps = {}
        self._t = time.perf_counter()

    def lap(self, name):
        now = time.perf_counter()
        self.laps[name] = now - self._t
        self._t = now

    def record(self, laps):
        """Take stage times measured elsewhere (name -> seconds); the next lap starts now."""
        self.laps.update(laps)
        self._t = time.perf_counter()


def _faces(f, n, name="faces"):
    if len(np.asarray(f)) == 0:
        raise MorphError(f"{name} is empty: the mesh has no triangles")
    return check_cells(f, n, 3, name=name, cell="face", hint="; triangulate the mesh first")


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


def _check_mesher(mesher):
    if mesher not in MESHERS:
        raise MorphError(f"mesher must be one of {MESHERS}, not {mesher!r}")


def _check_cancel(cancel):
    if cancel is not None and cancel.is_set():
        raise Cancelled("cancelled")


