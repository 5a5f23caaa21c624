"""Tetrahedralize a surface mesh at the solver's own resolution (fTetWild via pytetwild).

The solver needs a tet mesh at its own resolution, not at the render mesh's. The surface is first
reduced by normal-aware vertex clustering (cells a fraction of the target tet edge length, with
separate clusters for differently facing vertices so that thin parts and parts that touch are not
welded), then tetrahedralized by fTetWild, which accepts open, non-manifold and self-intersecting
input. fTetWild's output surface lies within an envelope of its input, not on the input vertices:
embed the input surface in the tets (``embedding.embed_points``), never assume it is their boundary.

pytetwild holds Python's GIL for its whole call, so by default it runs in a child process (the same
interpreter, the same ``sys.path``) that is polled: the caller stays responsive, ``progress`` is
reported while waiting and ``cancel`` kills the child at once. fTetWild's output differs from run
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

import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time
import warnings as _warnings
from dataclasses import dataclass

import numpy as np

from .cache import ContentCache, default_cache_dir
from .checks import check_cells
from .errors import Cancelled, MorphError

__all__ = ["tetrahedralize", "check_resolution", "DEFAULT_RESOLUTION", "MIN_RESOLUTION",
           "MAX_RESOLUTION", "ALGORITHM_VERSION", "default_cache_dir", "TetSettings"]

#: Tet edges along the bounding-box diagonal (target edge length = diagonal / resolution).
DEFAULT_RESOLUTION = 20.0
#: Bump whenever the output for the same input and settings changes (invalidates caches).
ALGORITHM_VERSION = 2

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

_POLL_SECONDS = 0.05
_PROGRESS_SECONDS = 0.25

# Run by the child process: only numpy and pytetwild, no import of this package (which Blender
# imports under a name like ``bl_ext.<repo>.strain_morph`` that a plain interpreter cannot import).
_CHILD_CODE = r"""
import json, sys
import numpy as np
src, dst, params = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
try:
    import pytetwild
except ImportError as exc:
    sys.stderr.write("IMPORT-ERROR: %s\n" % exc)
    sys.exit(3)
try:
    import ctypes
    libc = ctypes.CDLL(None)
    # line-buffer C stdio so that fTetWild's stage lines reach the parent's progress display
    # promptly (glibc; elsewhere progress is only coarser)
    libc.setvbuf(ctypes.c_void_p.in_dll(libc, "stdout"), None, 1, 0)
    # Linux: die with the parent (PR_SET_PDEATHSIG = 1, SIGKILL = 9) if it is killed outright
    if sys.platform.startswith("linux"):
        libc.prctl(1, 9, 0, 0, 0)
except (OSError, AttributeError, ValueError, TypeError):
    pass
data = np.load(src)
v, t = pytetwild.tetrahedralize(data["points"], data["faces"].astype(np.int32), **params)
tmp = dst + ".part.npz"
np.savez(tmp, points=np.asarray(v, dtype=np.float64), tets=np.asarray(t, dtype=np.int64))
import os
os.replace(tmp, dst)
"""


class _LogProgress:
    """Follows fTetWild's console output (written to a file by the child) to tell its stage.

    Stages: surface insertion, optimization passes (at most ``_NUM_OPT_ITER``, usually fewer:
    it stops once the element quality is good enough), postprocessing."""

    def __init__(self, path):
        self.path = path
        self.offset = 0
        self.partial = ""
        self.stage = "starting"
        self.passes = 0

    def update(self):
        try:
            with open(self.path, "rb") as fh:
                fh.seek(self.offset)
                chunk = fh.read()
        except OSError:
            return
        self.offset += len(chunk)
        lines = (self.partial + chunk.decode("utf-8", "replace")).split("\n")
        self.partial = lines.pop()
        for line in lines:
            if "Starting tetrahedralization" in line:
                self.stage = "inserting the surface"
            elif line.startswith("initializing"):
                self.stage = "improving the tets"
            elif "//////////////// pass" in line:
                self.passes += 1
            elif "postprocessing" in line:
                self.stage = "finishing"

    def fraction(self, elapsed, expected):
        """Progress in [0.05, 0.95]: by stage, moving with time inside a stage."""
        creep = 1.0 - np.exp(-elapsed / expected)
        if self.stage == "finishing":
            return 0.92
        if self.stage == "improving the tets":
            k = self.passes
            return 0.25 + 0.65 * (k + creep) / (k + creep + 3.0)
        return 0.05 + 0.2 * creep

    def message(self, elapsed):
        text = self.stage
        if self.stage == "improving the tets" and self.passes:
            text += f", pass {self.passes}"
        return f"tetrahedralization: {text} ({elapsed:.0f} s)"


@dataclass(frozen=True)
class TetSettings:
    """Everything besides the surface that decides fTetWild's output (the cache key)."""

    resolution: float
    cluster_fraction: float = _CLUSTER_FRACTION
    envelope: float = _ENVELOPE
    stop_energy: float = _STOP_ENERGY
    num_opt_iter: int = _NUM_OPT_ITER


def tetrahedralize(points, faces, *, resolution=None, progress=None, cancel=None,
                   in_process=False, cache_dir=None, cache=None, warnings=None):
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

    Returns
    -------
    tet_points : (p, 3) float64
    tets : (m, 4) int64, positively oriented, every vertex referenced, no degenerate tets.
    """
    points, faces = _validate(points, faces)
    resolution = check_resolution(resolution)
    report = _Reporter(progress)
    _check_cancel(cancel)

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
    red_points, red_faces = _cluster_vertices(points, faces, settings.cluster_fraction * edge)
    if len(red_faces) == 0:
        raise MorphError("the surface has no triangles of non-zero size at this resolution; "
                         "increase the resolution")
    _check_cancel(cancel)

    params = dict(edge_length_fac=1.0 / resolution, epsilon=settings.envelope, simplify=False,
                  stop_energy=settings.stop_energy, num_opt_iter=settings.num_opt_iter, quiet=True)
    expected = _expected_seconds(len(red_faces), resolution)
    if in_process:
        raw_points, raw_tets = _run_in_process(red_points, red_faces, params, report, cancel)
    else:
        raw_points, raw_tets = _run_child(red_points, red_faces, params, report, cancel, expected, say)

    tet_points, tets = _clean(np.asarray(raw_points, dtype=np.float64),
                              np.asarray(raw_tets, dtype=np.int64))
    if len(tets) == 0:
        raise MorphError("fTetWild produced no tetrahedra for this mesh; check that it is not "
                         "flat (zero volume) and try a higher resolution")
    store.save(key, points=tet_points, tets=tets)
    said_by_cache()
    report(1.0, f"tetrahedralization: {len(tet_points)} vertices, {len(tets)} tets")
    return tet_points, tets


# --------------------------------------------------------------------------------------------
# validation


def _validate(points, faces):
    try:
        points = np.asarray(points, dtype=np.float64)
        faces = np.asarray(faces)
    except (TypeError, ValueError) as exc:
        raise MorphError(f"mesh arrays could not be read as numbers: {exc}") from None
    if points.ndim != 2 or points.shape[1] != 3:
        raise MorphError(f"points must have shape (n, 3), got {points.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise MorphError(f"faces must be triangles with shape (f, 3), got {faces.shape}")
    if len(points) == 0 or len(faces) == 0:
        raise MorphError("the mesh is empty: it needs vertices and triangles")
    if not np.isfinite(points).all():
        bad = int(np.flatnonzero(~np.isfinite(points).all(axis=1))[0])
        raise MorphError(f"vertex {bad} has a NaN or infinite coordinate")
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
# reduction


def _cluster_vertices(points, faces, cell):
    """Normal-aware vertex clustering.

    Vertices are grouped by the grid cell of size ``cell`` they fall in and by the dominant
    signed axis of their area-weighted normal (6 bins), so that the two sides of a thin part,
    or two parts that touch, keep separate vertices. Each cluster is replaced by one point
    (``_cluster_positions``: quadric-error optimal, which keeps the surface where it was instead
    of shrinking it like the mean would); collapsed and duplicate triangles are removed. Returns (q, 3) float64, (g, 3) int64.
    """
    fn = np.cross(points[faces[:, 1]] - points[faces[:, 0]],
                  points[faces[:, 2]] - points[faces[:, 0]])
    vn = np.zeros_like(points)
    for k in range(3):
        for d in range(3):
            vn[:, d] += np.bincount(faces[:, k], weights=fn[:, d], minlength=len(points))
    axis = np.argmax(np.abs(vn), axis=1)
    sign = vn[np.arange(len(points)), axis] >= 0
    cells = np.floor((points - points.min(axis=0)) / cell).astype(np.int64)
    key = np.column_stack([cells, axis * 2 + sign])
    _, inverse = np.unique(key, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    q = _cluster_positions(points, faces, fn, inverse, cell)
    g = inverse[faces]
    keep = (g[:, 0] != g[:, 1]) & (g[:, 1] != g[:, 2]) & (g[:, 0] != g[:, 2])
    g = _merge_duplicate_faces(g[keep])
    used = np.unique(g)
    remap = np.full(len(q), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return q[used], remap[g]


def _merge_duplicate_faces(g):
    """Triangles on the same three vertices count by orientation: opposite pairs cancel (they
    add nothing to the winding number that decides inside from outside), copies merge. Keeps the
    first of each surviving group, in order. (g, 3) int -> (h, 3) int."""
    if len(g) == 0:
        return g
    a, b, c = g[:, 0], g[:, 1], g[:, 2]
    inversions = (a > b).astype(int) + (a > c) + (b > c)
    sign = np.where(inversions % 2 == 0, 1, -1)
    _, first, group = np.unique(np.sort(g, axis=1), axis=0, return_index=True,
                                return_inverse=True)
    group = group.ravel()
    net = np.bincount(group, weights=sign, minlength=len(first))
    # a representative with the net orientation: the first face of that sign in the group
    order = np.lexsort((np.arange(len(g)), -sign * np.sign(net[group])))
    groups, at = np.unique(group[order], return_index=True)   # first in order per group
    rep = np.empty(len(first), dtype=np.int64)
    rep[groups] = order[at]
    keep = rep[net != 0]
    return g[np.sort(keep)]


def _cluster_positions(points, faces, fn, inverse, cell):
    """Position of each cluster minimizing the summed squared distance to the planes of its
    vertices' triangles (quadric error, Lindstrom 2000), in the subspace the quadric constrains
    (other directions: the mean of the cluster's vertices), kept within one cell of that mean.
    """
    c = int(inverse.max()) + 1
    count = np.bincount(inverse, minlength=c)
    mean = np.column_stack([np.bincount(inverse, weights=points[:, d], minlength=c)
                            for d in range(3)]) / count[:, None]
    area2 = np.linalg.norm(fn, axis=1)
    ok = area2 > 0
    n = np.zeros_like(fn)
    n[ok] = fn[ok] / area2[ok, None]
    off = -np.einsum("ij,ij->i", n, points[faces[:, 0]])
    w = 0.5 * area2
    # per-face quadric terms A = w n n^T (6 unique entries), b = w d n
    pairs = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
    fa = np.column_stack([w * n[:, i] * n[:, j] for i, j in pairs])
    fb = (w * off)[:, None] * n
    terms = np.hstack([fa, fb])                            # (f, 9)
    acc = np.zeros((c, 9))
    for k in range(3):
        cl = inverse[faces[:, k]]
        for j in range(9):
            acc[:, j] += np.bincount(cl, weights=terms[:, j], minlength=c)
    a = np.empty((c, 3, 3))
    for col, (i, j) in enumerate(pairs):
        a[:, i, j] = a[:, j, i] = acc[:, col]
    b = acc[:, 6:]
    evals, evecs = np.linalg.eigh(a)
    keep = evals > 1e-3 * evals[:, -1:].clip(min=1e-300)
    rhs = -b - np.einsum("cij,cj->ci", a, mean)
    coef = np.einsum("cji,cj->ci", evecs, rhs)
    coef = np.where(keep, coef / np.where(keep, evals, 1.0), 0.0)
    step = np.einsum("cij,cj->ci", evecs, coef)
    length = np.linalg.norm(step, axis=1)
    too_far = length > cell
    step[too_far] *= (cell / length[too_far])[:, None]
    return mean + step


# --------------------------------------------------------------------------------------------
# running fTetWild


def _require_pytetwild():
    if importlib.util.find_spec("pytetwild") is None:
        raise MorphError("pytetwild (fTetWild) is not installed; install it with "
                         "'pip install \"pytetwild>=0.2.3,<0.3\"'")


def _run_in_process(points, faces, params, report, cancel):
    _require_pytetwild()
    try:
        import pytetwild
    except ImportError as exc:  # present but its compiled part does not load (e.g. macOS < 15)
        raise MorphError(f"pytetwild (fTetWild) is installed but cannot be loaded on this system "
                         f"({exc}); it needs Linux x86-64, Windows x86-64 or macOS 15+ on Apple "
                         "silicon") from None

    report(0.05, "tetrahedralization: running fTetWild (in process)")
    # fTetWild writes a debug file (__tracked_surface.stl) into the working directory: run it
    # from a temporary one (the call holds the GIL, so no Python thread sees the change)
    with tempfile.TemporaryDirectory(prefix="strain_morph_tet_") as tmp:
        old = os.getcwd()
        os.chdir(tmp)
        try:
            v, t = pytetwild.tetrahedralize(points, faces.astype(np.int32), **params)
        except (RuntimeError, ValueError) as exc:
            raise MorphError(f"fTetWild failed on this mesh: {exc}") from None
        finally:
            os.chdir(old)
    _check_cancel(cancel)
    return v, t


def _expected_seconds(n_faces, resolution):
    """Rough duration estimate, only used to shape the progress bar."""
    return 2.0 + 0.6e-3 * n_faces + 0.03 * resolution ** 2


def _python_executable():
    """The interpreter to start the child with: ``sys.executable`` when it is a Python binary
    (in Blender 2.91+ it is Blender's bundled Python, not Blender itself), else None."""
    exe = sys.executable
    if exe and os.path.basename(exe).lower().startswith("python") and os.path.isfile(exe):
        return exe
    return None


def _run_child(points, faces, params, report, cancel, expected, say):
    _require_pytetwild()
    with tempfile.TemporaryDirectory(prefix="strain_morph_tet_") as tmp:
        src = os.path.join(tmp, "input.npz")
        dst = os.path.join(tmp, "output.npz")
        log = os.path.join(tmp, "log.txt")
        err = os.path.join(tmp, "stderr.txt")
        np.savez(src, points=points, faces=faces)
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
        child_params = dict(params, quiet=False, loglevel=6)   # stage lines for the progress
        python = _python_executable()
        if python is None:
            say(f"sys.executable ({sys.executable}) is not a Python interpreter; "
                "running fTetWild in this process (it cannot be cancelled mid-way)")
            return _run_in_process(points, faces, params, report, cancel)
        follow = _LogProgress(log)
        with open(log, "wb") as logf, open(err, "wb") as errf:
            try:
                proc = subprocess.Popen(
                    [python, "-c", _CHILD_CODE, src, dst, json.dumps(child_params)],
                    stdin=subprocess.DEVNULL, stdout=logf, stderr=errf, env=env,
                    cwd=tmp)   # fTetWild drops debug files (__tracked_surface.stl) in its cwd
            except OSError as exc:
                say(f"could not start a child process for fTetWild ({exc}); "
                    "running it in this process (it cannot be cancelled mid-way)")
                return _run_in_process(points, faces, params, report, cancel)
            try:
                start = time.monotonic()
                last = -1.0
                shown = 0.0
                while proc.poll() is None:
                    if cancel is not None and cancel.is_set():
                        proc.kill()
                        proc.wait()
                        raise Cancelled()
                    now = time.monotonic()
                    if now - last >= _PROGRESS_SECONDS:
                        elapsed = now - start
                        follow.update()
                        frac = max(follow.fraction(elapsed, expected), shown)
                        shown = frac
                        report(frac, follow.message(elapsed))
                        last = now
                    time.sleep(_POLL_SECONDS)
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
        with open(err, "rb") as errf:
            text = errf.read().decode("utf-8", "replace")
        if proc.returncode == 3 and "IMPORT-ERROR" in text:
            say("the child process could not import pytetwild; running fTetWild in "
                "this process (it cannot be cancelled mid-way)")
            return _run_in_process(points, faces, params, report, cancel)
        if proc.returncode != 0 or not os.path.exists(dst):
            lines = [ln for ln in text.strip().splitlines() if ln.strip()]
            if lines:
                detail = lines[-1]
            elif proc.returncode < 0:
                detail = f"it crashed with signal {-proc.returncode}"
            else:
                detail = f"exit code {proc.returncode}"
            raise MorphError(f"fTetWild failed on this mesh ({detail}); try another resolution "
                             "or clean up the mesh")
        with np.load(dst) as data:
            return data["points"], data["tets"]


# --------------------------------------------------------------------------------------------
# cleaning


def _clean(tet_points, tets):
    """Orient tets positively, drop degenerate ones, remove unreferenced vertices."""
    if len(tets) == 0:
        return tet_points[:0], tets
    x = tet_points[tets]
    e1, e2, e3 = x[:, 1] - x[:, 0], x[:, 2] - x[:, 0], x[:, 3] - x[:, 0]
    vol6 = np.einsum("ij,ij->i", np.cross(e1, e2), e3)
    edges = np.stack([e1, e2, e3, x[:, 2] - x[:, 1], x[:, 3] - x[:, 1], x[:, 3] - x[:, 2]], 1)
    longest = np.sqrt((edges ** 2).sum(-1).max(axis=1))
    keep = np.abs(vol6) > 6.0 * _DEGENERATE_VOLUME * longest ** 3
    tets = tets[keep].copy()
    flip = vol6[keep] < 0
    tets[flip, 2], tets[flip, 3] = tets[flip, 3].copy(), tets[flip, 2].copy()
    used = np.unique(tets)
    remap = np.full(len(tet_points), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return np.ascontiguousarray(tet_points[used]), np.ascontiguousarray(remap[tets])
