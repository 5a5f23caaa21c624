"""Tetrahedralize a surface mesh at the solver's own resolution: fTetWild (via pytetwild), or
the lattice of ``core.lattice`` (:func:`lattice_mesh`, the morphs' default, ``DEFAULT_MESHER``).

The solver needs a tet mesh at its own resolution, not at the render mesh's. The surface is first
reduced by normal-aware vertex clustering (cells a fraction of the target tet edge length, with
separate clusters for differently facing vertices so that thin parts and parts that touch are not
welded), then tetrahedralized by fTetWild, which accepts open, non-manifold and self-intersecting
input. fTetWild's output surface lies within an envelope of its input, not on the input vertices:
embed the input surface in the tets (``embedding.embed_points``), never assume it is their boundary.

The stage here checks the input, reduces the surface (``clustering``), runs fTetWild
(``ftetwild``: in a child process, with progress and cancel) and cleans its output: tets oriented
positively, degenerate ones dropped, unused vertices removed. fTetWild's output differs from run
to run, so results are cached by content (input arrays + settings) in a directory shared by all
processes.

Resolution
----------
``resolution`` is the number of tetrahedron edges that fit along the diagonal of the mesh's
bounding box: the target tet edge length is ``diagonal / resolution``. Higher is finer and slower.
The default, ``DEFAULT_RESOLUTION = 20`` (edges about 5% of the object's size), gives about
1,400-2,200 tet vertices on the cat and camel meshes (fTetWild's output varies from run to run)
and takes 6-17 s of CPU time on them.

Cache
-----
``cache_dir`` argument, else ``$STRAIN_MORPH_CACHE``, else ``~/.cache/strain_morph``
(see ``cache``); files are ``tets-<sha256>.npz`` written atomically. Delete the directory to
clear it.
"""

from __future__ import annotations

import warnings as _warnings
from dataclasses import dataclass

import numpy as np

from .cache import ContentCache, default_cache_dir
from .checks import check_cells, check_points
from .clustering import cluster_vertices
from .errors import Cancelled, MorphError
from .ftetwild import expected_seconds, run_ftetwild
from .lattice import DEFAULT_SPLIT, MAX_VOXELS, lattice_tets
from .meshes import orient_tets, split_at_joints
from .strain import signed_volumes

__all__ = ["tetrahedralize", "check_resolution", "DEFAULT_RESOLUTION", "MIN_RESOLUTION",
           "MAX_RESOLUTION", "ALGORITHM_VERSION", "default_cache_dir", "TetSettings", "MESHERS",
           "DEFAULT_MESHER", "lattice_mesh"]

#: The tet meshers: the cubes of a lattice that hold the solid, one copy per piece of it
#: (``lattice``, ``core.lattice``: the same mesh for the same input, in a fraction of a second),
#: or fTetWild (a tet mesh whose boundary follows the surface, different from run to run).
MESHERS = ("lattice", "ftetwild")
#: The morphs' mesher unless told otherwise.
DEFAULT_MESHER = "lattice"
#: The lattice's cube edge is the diagonal over this times the resolution (its Kuhn tets have
#: edges of 1, 1.4 and 1.7 cube edges).
LATTICE_FACTOR = 1.0

#: Tet edges along the bounding-box diagonal (target edge length = diagonal / resolution).
DEFAULT_RESOLUTION = 20.0
#: Bump whenever the output for the same input and settings changes (invalidates caches).
ALGORITHM_VERSION = 4

#: The range :func:`check_resolution` accepts.
MIN_RESOLUTION = 2.0
MAX_RESOLUTION = 1000.0
#: Vertex-clustering cell size, as a fraction of the target tet edge length.
_CLUSTER_FRACTION = 0.4
#: fTetWild envelope (max distance of its output surface from its input), relative to the diagonal.
_ENVELOPE = 2e-3
#: fTetWild optimization settings: stop early, the solver does not need top-quality elements.
_STOP_ENERGY = 20.0
_NUM_OPT_ITER = 20
#: Tets with |volume| below this times (longest edge)^3 are dropped as degenerate.
_DEGENERATE_VOLUME = 1e-9


@dataclass(frozen=True)
class TetSettings:
    """Everything besides the surface that decides fTetWild's output (the cache key)."""

    resolution: float
    cluster_fraction: float = _CLUSTER_FRACTION
    envelope: float = _ENVELOPE
    stop_energy: float = _STOP_ENERGY
    num_opt_iter: int = _NUM_OPT_ITER


def tetrahedralize(points, faces, *, resolution=None, progress=None, cancel=None,
                   in_process=False, cache_dir=None, cache=None, warnings=None,
                   mesher="ftetwild"):
    """Tetrahedralize the volume enclosed by (or around) a triangle surface.

    Parameters
    ----------
    points : (n, 3) float
        Surface vertex positions.
    faces : (f, 3) int
        Triangles (indices into ``points``). Open, non-manifold, self-intersecting meshes and
        several separate pieces are accepted.
    resolution : float, optional
        Number of tet edges along the bounding-box diagonal (default ``DEFAULT_RESOLUTION``).
    progress : callable(fraction: float, message: str), optional
        Called while waiting (about 4 times per second).
    cancel : threading.Event, optional
        When set, the child process is killed and ``Cancelled`` is raised (within ~0.1 s).
    in_process : bool
        Run fTetWild in this process (blocks the GIL for the whole call, cannot be cancelled
        mid-way). Used automatically, with a warning, when a child process cannot be started.
    cache_dir : str or Path, optional
        Where results are cached (default ``default_cache_dir()``).
    cache : ContentCache, optional
        The cache to use instead of one in ``cache_dir``.
    warnings : list, optional
        Where to put what the caller should tell the user (a child process that could not be
        started, a cache that could not be written); without it they are issued as
        ``RuntimeWarning``.
    mesher : "ftetwild" (this function's default) or "lattice": the Kuhn tets of copies of
        the lattice cubes (edge diagonal / (``LATTICE_FACTOR`` x resolution)) that hold the
        solid, one per piece of it (:func:`lattice_mesh`; in this process, in well under a
        second, not cached). The morphs default to ``DEFAULT_MESHER``.

    Returns
    -------
    tet_points : (p, 3) float64
    tets : (m, 4) int64, positively oriented, every vertex referenced, no degenerate tets.
    """
    points, faces = _validate(points, faces)
    resolution = check_resolution(resolution)
    if mesher not in MESHERS:
        raise MorphError(f"mesher must be one of {MESHERS}, not {mesher!r}")
    report = _Reporter(progress)
    _check_cancel(cancel)
    if mesher == "lattice":
        tet_points, tets, _ = lattice_mesh(points, faces, resolution)
        report(1.0, f"tetrahedralization (lattice): {len(tet_points)} vertices, {len(tets)} tets")
        return tet_points, tets

    store = cache if cache is not None else ContentCache(cache_dir)
    said = [len(store.warnings)]

    def say(message):
        if warnings is not None:
            warnings.append(message)
        else:
            _warnings.warn(message, RuntimeWarning, stacklevel=3)

    def said_by_cache():
        for message in store.warnings[said[0]:]:
            say(message)
        said[0] = len(store.warnings)

    settings = TetSettings(resolution=float(resolution))
    key = store.key("tets", ALGORITHM_VERSION, settings, np.asarray(points, "<f8"),
                    np.asarray(faces, "<i8"))
    hit = store.load(key, ("points", "tets"))
    said_by_cache()
    if hit is not None and hit["points"].ndim == 2 and hit["points"].shape[1] == 3 \
            and hit["tets"].ndim == 2 and hit["tets"].shape[1] == 4:
        report(1.0, "tetrahedralization: cached")
        return hit["points"].astype(np.float64), hit["tets"].astype(np.int64)

    report(0.0, "tetrahedralization: reducing the surface")
    diag = _diagonal(points)
    edge = diag / resolution
    red_points, red_faces = cluster_vertices(points, faces, settings.cluster_fraction * edge)
    if len(red_faces) == 0:
        raise MorphError("the surface has no triangles of non-zero size at this resolution; "
                         "increase the resolution")
    _check_cancel(cancel)

    params = dict(edge_length_fac=1.0 / resolution, epsilon=settings.envelope, simplify=False,
                  stop_energy=settings.stop_energy, num_opt_iter=settings.num_opt_iter, quiet=True)
    raw_points, raw_tets = run_ftetwild(red_points, red_faces, params, report, cancel, say,
                                        in_process=in_process,
                                        expected=expected_seconds(len(red_faces), resolution))

    tet_points, tets = _clean(np.asarray(raw_points, dtype=np.float64),
                              np.asarray(raw_tets, dtype=np.int64))
    if len(tets) == 0:
        raise MorphError("fTetWild produced no tetrahedra for this mesh; check that it is not "
                         "flat (zero volume) and try a higher resolution")
    store.save(key, points=tet_points, tets=tets)
    said_by_cache()
    report(1.0, f"tetrahedralization: {len(tet_points)} vertices, {len(tets)} tets")
    return tet_points, tets


#: Version of the lattice mesher's output (part of its cache key).
LATTICE_VERSION = 1


def lattice_mesh(points, faces, resolution, cache=None):
    """The lattice mesher's tet mesh of a checked surface (points (n, 3), faces (f, 3)) at a
    checked ``resolution``: the cube copies of ``lattice.lattice_tets`` (edge diagonal /
    (``LATTICE_FACTOR`` x resolution)), cleaned like fTetWild's output (every Kuhn tet has a
    volume, so none is dropped and the tets keep their order). cache : a
    :class:`ContentCache` to keep it in, or None.

    Returns tet_points (p, 3) float64, tets (m, 4) int64 and hosts (n,) int64: the tet that
    holds each surface point.
    """
    if cache is not None:   # keyed by the surface and all that decides the mesh
        decides = np.array([resolution, LATTICE_FACTOR, DEFAULT_SPLIT, MAX_VOXELS], "<f8")
        key = cache.key("lattice", LATTICE_VERSION, None, decides, np.asarray(points, "<f8"),
                        np.asarray(faces, "<i8"))
        hit = cache.load(key, ("points", "tets", "hosts"))
        if hit is not None and hit["points"].ndim == 2 and hit["tets"].ndim == 2 \
                and hit["hosts"].shape == (len(points),):
            return (hit["points"].astype(np.float64), hit["tets"].astype(np.int64),
                    hit["hosts"].astype(np.int64))
    tet_points, tets, hosts = lattice_tets(points, faces,
                                           _diagonal(points) / (LATTICE_FACTOR * resolution),
                                           split=DEFAULT_SPLIT)
    if len(tets) == 0:
        raise MorphError("the lattice holds no tetrahedra for this mesh; check that it is "
                         "not flat (zero volume)")
    tet_points, cleaned = _clean(tet_points, tets)
    assert len(cleaned) == len(tets), "a Kuhn tet of the lattice has no volume"
    if cache is not None:
        cache.save(key, points=tet_points, tets=cleaned, hosts=hosts)
    return tet_points, cleaned, hosts


# --------------------------------------------------------------------------------------------
# validation


def _validate(points, faces):
    if np.size(points) == 0 or np.size(faces) == 0:
        raise MorphError("the mesh is empty: it needs vertices and triangles")
    points = check_points(points, "points")
    if np.ndim(faces) != 2 or np.shape(faces)[1] != 3:
        raise MorphError(f"faces must be triangles with shape (f, 3), got {np.shape(faces)}")
    faces = check_cells(faces, len(points), 3, name="faces", cell="face", distinct=False)
    if _diagonal(points) <= 0.0:
        raise MorphError("all vertices are at the same position: the mesh has no size")
    return np.ascontiguousarray(points), np.ascontiguousarray(faces)


def check_resolution(resolution):
    """The resolution as a float (None: the default); MorphError outside its range."""
    if resolution is None:
        return float(DEFAULT_RESOLUTION)
    try:
        r = float(resolution)
    except (TypeError, ValueError):
        raise MorphError(f"resolution must be a number, got {resolution!r}") from None
    if not np.isfinite(r) or r < MIN_RESOLUTION or r > MAX_RESOLUTION:
        raise MorphError(f"resolution must be between {MIN_RESOLUTION:g} and "
                         f"{MAX_RESOLUTION:g} (tet edges along the bounding-box diagonal), "
                         f"got {resolution!r}")
    return r


def _diagonal(points):
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))


def _check_cancel(cancel):
    if cancel is not None and cancel.is_set():
        raise Cancelled()


class _Reporter:
    def __init__(self, progress):
        self.progress = progress

    def __call__(self, fraction, message):
        if self.progress is not None:
            self.progress(float(min(max(fraction, 0.0), 1.0)), message)


# --------------------------------------------------------------------------------------------
# cleaning


def _clean(tet_points, tets):
    """Orient tets positively, drop degenerate ones, remove unreferenced vertices, and give
    parts that meet the rest only at a vertex or an edge vertices of their own
    (:func:`.meshes.split_at_joints`: nothing in the strain fixes how such a part turns about
    the joint, so it gets its own rigid frame).

    tet_points : (p, 3) float64; tets : (m, 4) int64. Returns (q, 3) float64 and (k, 4) int64,
    both C-contiguous, k <= m.
    """
    if len(tets) == 0:
        return tet_points[:0], tets
    x = tet_points[tets]
    longest = np.linalg.norm(x[:, [1, 2, 3, 2, 3, 3]] - x[:, [0, 0, 0, 1, 1, 2]], axis=2).max(axis=1)
    keep = np.abs(signed_volumes(tet_points, tets)) > _DEGENERATE_VOLUME * longest ** 3
    tets = orient_tets(tet_points, tets[keep])
    used = np.unique(tets)
    remap = np.full(len(tet_points), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    tet_points, tets = split_at_joints(tet_points[used], remap[tets])
    return np.ascontiguousarray(tet_points), np.ascontiguousarray(tets)
