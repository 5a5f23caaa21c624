"""Copy a morph's inputs out of Blender, solve it off the main thread, hand back the result.

Main thread: :func:`gather` validates the two objects and copies everything the
solver needs into numpy arrays (``foreach_get``); nothing of bpy crosses into the
worker. :class:`Job` runs ``core.morph_surface`` in a ``threading.Thread`` with a
progress callback and a cancel event; the bake operator's modal timer calls
:meth:`Job.poll` (tests call it by hand), and :func:`finish` writes the result on
the main thread. In ``bpy.app.background`` (no timers) :func:`solve_blocking`
runs the same solve synchronously, printing progress lines.

One job per source object (keyed by ``Object.session_uid``); :func:`stop_all`
cancels and joins every worker (file close, add-on disabled).
"""

import sys
import threading
import time
import traceback
from dataclasses import dataclass, field

import bpy
import numpy as np

from .. import core

RUNNING = "RUNNING"
DONE = "DONE"
ERROR = "ERROR"
CANCELLED = "CANCELLED"

BAKE = "bake"          # solve and bake shape keys
ANCHORS = "anchors"    # only find the engine's automatic A, B, C


# ---------------------------------------------------------------------------
# Reading meshes (main thread)

def vertex_positions(mesh):
    """(n, 3) float64 vertex coordinates of ``mesh`` (its Basis when it has shape keys)."""
    buf = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", buf)
    return buf.reshape(-1, 3).astype(np.float64)


def polygon_layout(mesh):
    """(loop_total (p,) int, loop_vertex (l,) int): the mesh's faces as vertex lists."""
    totals = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("loop_total", totals)
    loops = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", loops)
    return totals, loops


def triangles(mesh):
    """(t, 3) int64 triangles of ``mesh``'s faces (Blender's loop triangles)."""
    mesh.calc_loop_triangles()
    buf = np.empty(len(mesh.loop_triangles) * 3, np.int32)
    mesh.loop_triangles.foreach_get("vertices", buf)
    return buf.reshape(-1, 3).astype(np.int64)


def pair_problem(source, target):
    """One line saying why ``source`` cannot morph into ``target``, or None if they fit.

    Checks types, emptiness and identical topology (vertex count, face count,
    vertices of every face in order). Cheap enough for a panel redraw.
    """
    if source is None:
        return "Make the source mesh the active object"
    if source.type != 'MESH':
        return f"Source '{source.name}' is not a mesh"
    if target is None:
        return "Select a second mesh as the target, or set the Target field"
    if target.type != 'MESH':
        return f"Target '{target.name}' is not a mesh"
    if target == source:
        return "Source and target are the same object; choose another target"
    for obj in (source, target):
        if len(obj.data.vertices) == 0:
            return f"'{obj.name}' has no vertices"
        if len(obj.data.polygons) == 0:
            return f"'{obj.name}' has no faces"
    sm, tm = source.data, target.data
    if len(sm.vertices) != len(tm.vertices):
        return (f"'{source.name}' has {len(sm.vertices)} vertices, '{target.name}' has "
                f"{len(tm.vertices)}: the target must be an edited copy of the source")
    if len(sm.polygons) != len(tm.polygons) or len(sm.loops) != len(tm.loops):
        return (f"'{source.name}' has {len(sm.polygons)} faces, '{target.name}' has "
                f"{len(tm.polygons)}: the target must be an edited copy of the source")
    if sm == tm:
        return None
    s_tot, s_loops = polygon_layout(sm)
    t_tot, t_loops = polygon_layout(tm)
    bad = np.flatnonzero(s_tot != t_tot)
    if len(bad) == 0:
        diff = np.flatnonzero(s_loops != t_loops)
        if len(diff) == 0:
            return None
        starts = np.cumsum(s_tot) - s_tot
        bad = [int(np.searchsorted(starts, diff[0], side="right") - 1)]
    return (f"Face {int(bad[0])} uses different vertices in '{source.name}' and "
            f"'{target.name}': the meshes must share their faces")


_pair_cache = {}


def pair_problem_cached(source, target, max_age=1.0):
    """:func:`pair_problem` for panel redraws and polls: reused for ``max_age`` seconds.

    Keyed by both meshes and their element counts, so adding or removing elements is
    seen at once; the bake itself always runs the full check (:func:`gather`).
    """
    if source is None or target is None or source.type != 'MESH' or target.type != 'MESH':
        return pair_problem(source, target)
    key = tuple((o.session_uid, o.data.session_uid, len(o.data.vertices), len(o.data.polygons),
                 len(o.data.loops)) for o in (source, target))
    now = time.monotonic()
    hit = _pair_cache.get(key)
    if hit is not None and now - hit[0] < max_age:
        return hit[1]
    problem = pair_problem(source, target)
    _pair_cache.clear()
    _pair_cache[key] = (now, problem)
    return problem


# ---------------------------------------------------------------------------
# What the worker gets

@dataclass
class MorphInputs:
    """Plain data for one solve; no bpy objects.

    source, target : (n, 3) float64 in the morph space; faces : (f, 3) int64;
    times : (k,) float64; to_local : (4, 4) float64 taking the morph space to
    the source object's coordinates, or None when they coincide; settings :
    the panel values to store on the object after the bake.
    """

    source_name: str
    source_uid: int
    target_name: str
    source: np.ndarray
    target: np.ndarray
    faces: np.ndarray
    times: np.ndarray
    anchors: tuple | None
    interpolation: str
    rigid: str
    resolution: float | None
    frame_start: int
    to_local: np.ndarray | None
    settings: dict = field(default_factory=dict)
    name: str = "Morph"
    target_key: str | None = None
    basis_hash: str | None = None

    def solve_kwargs(self):
        return dict(anchors=self.anchors, interpolation=self.interpolation, rigid=self.rigid,
                    resolution=self.resolution)


def _reference_point_check():
    """The core's coincident/collinear test for A, B, C positions, if it has one."""
    try:
        from ..core.rigid_frame import check_reference_points
    except ImportError:
        return None
    return check_reference_points


def _matrix(m):
    return np.array([list(row) for row in m], dtype=np.float64)


def _apply(matrix, points):
    return points @ matrix[:3, :3].T + matrix[:3, 3]


def _basis_hash(source):
    """``bake.basis_hash(source)``: the content hash the writer checks before baking."""
    from . import bake

    fn = getattr(bake, "basis_hash", None)
    return fn(source) if fn is not None else None


def gather(source, target, *, target_key=None, name="Morph", frame_start=1, frames=30,
           anchors=None, interpolation="LINEAR", rigid="SLERP", space="LOCAL", resolution=None,
           use_evaluated=True):
    """Validate the pair and copy the morph's inputs out of Blender.

    anchors : (a, b, c) vertex indices or None (automatic); interpolation
    'LINEAR' | 'LENGTH'; rigid 'SLERP' | 'PAPER'; space 'LOCAL' | 'WORLD';
    resolution : solver mesh edges along the bounding-box diagonal, 0 or None
    for the engine's default. Raises :class:`core.MorphError`
    with a message for the user; reads only, never writes.
    """
    problem = pair_problem(source, target)
    if problem:
        raise core.MorphError(problem)
    if source.mode != 'OBJECT' or target.mode != 'OBJECT':
        raise core.MorphError("Leave Edit Mode before baking")
    frames = int(frames)
    if frames < 2:
        raise core.MorphError(f"Frames must be at least 2 (the source and the target), not {frames}")
    interpolation, rigid, space = str(interpolation).upper(), str(rigid).upper(), str(space).upper()
    if interpolation not in ("LINEAR", "LENGTH"):
        raise core.MorphError(f"Interpolation must be LINEAR or LENGTH, not {interpolation!r}")
    if rigid not in ("SLERP", "PAPER"):
        raise core.MorphError(f"Rigid motion must be SLERP or PAPER, not {rigid!r}")
    if space not in ("LOCAL", "WORLD"):
        raise core.MorphError(f"Space must be LOCAL or WORLD, not {space!r}")
    key = source.data.shape_keys
    if key is not None and not key.use_relative:
        raise core.MorphError(f"The shape keys of '{source.name}' are set to Absolute; "
                              "switch them to Relative to bake")

    src = vertex_positions(source.data)
    tgt = vertex_positions(target.data)
    to_local = None
    if space == "WORLD":
        view_layer = getattr(bpy.context, "view_layer", None)
        if view_layer is not None:
            view_layer.update()  # matrix_world after a script moved the objects
        src_world = _matrix(source.matrix_world)
        if abs(np.linalg.det(src_world[:3, :3])) < 1e-12:
            raise core.MorphError(f"'{source.name}' has a zero scale; fix its transform or use "
                                  "Local space")
        src = _apply(src_world, src)
        tgt = _apply(_matrix(target.matrix_world), tgt)
        to_local = np.linalg.inv(src_world)
    for obj, pts in ((source, src), (target, tgt)):
        if not np.isfinite(pts).all():
            raise core.MorphError(f"'{obj.name}' has vertex coordinates that are not finite "
                                  "(NaN or infinity)")

    n = len(src)
    if anchors is not None:
        anchors = tuple(int(a) for a in anchors)
        if len(anchors) != 3:
            raise core.MorphError("Give three reference points A, B, C")
        if all(a < 0 for a in anchors):
            anchors = None
        elif any(a < 0 for a in anchors):
            raise core.MorphError("Set all three reference points A, B, C, or none of them "
                                  "for the automatic choice")
    if anchors is not None:
        for name, a in zip("ABC", anchors):
            if a >= n:
                raise core.MorphError(f"Reference point {name} is vertex {a}, but the mesh has "
                                      f"only {n} vertices (0 to {n - 1}); pick it again, or "
                                      "clear A, B, C for the automatic choice")
        if len(set(anchors)) < 3:
            raise core.MorphError("Reference points A, B, C must be three different vertices")
        check = _reference_point_check()
        if check is not None:
            for what, pts in (("source", src), ("target", tgt)):
                check(*pts[list(anchors)], what=what)

    res = float(resolution) if resolution else None
    settings = dict(target=target.name, frames=frames, frame_start=int(frame_start),
                    anchors=anchors or (-1, -1, -1), interpolation=interpolation,
                    rigid=rigid, space=space, resolution=int(round(res)) if res else None)
    return MorphInputs(
        source_name=source.name, source_uid=source.session_uid, target_name=target.name,
        source=src, target=tgt, faces=triangles(source.data),
        times=np.linspace(0.0, 1.0, frames), anchors=anchors,
        interpolation=interpolation.lower(), rigid=rigid.lower(), resolution=res,
        frame_start=int(frame_start), to_local=to_local, settings=settings, name=str(name),
        target_key=target_key, basis_hash=_basis_hash(source))


def gather_for_anchors(source, *, resolution):
    """Inputs for finding the engine's automatic A, B, C on ``source`` (a zero-time solve).

    The choice depends on the solver's tet mesh, so it runs the surface pipeline
    with the source as its own target at t = 0 (the tetrahedralization is cached
    and reused by the bake). Raises :class:`core.MorphError`.
    """
    if source is None or source.type != 'MESH':
        raise core.MorphError("Make the source mesh the active object")
    if len(source.data.vertices) < 3 or len(source.data.polygons) == 0:
        raise core.MorphError(f"'{source.name}' needs faces and at least three vertices")
    src = vertex_positions(source.data)
    if not np.isfinite(src).all():
        raise core.MorphError(f"'{source.name}' has vertex coordinates that are not finite "
                              "(NaN or infinity)")
    res = float(resolution) if resolution else None
    return MorphInputs(
        source_name=source.name, source_uid=source.session_uid, target_name=source.name,
        source=src, target=src, faces=triangles(source.data), times=np.zeros(1), anchors=None,
        interpolation="linear", rigid="slerp", resolution=res, frame_start=0, to_local=None,
        settings={})


def chosen_anchors(result):
    """The (a, b, c) surface anchors the solver used, from its result."""
    anchors = getattr(result, "anchors", None)
    if anchors is None or len(anchors) != 3:
        raise core.MorphError("This version of the engine does not report its automatic "
                              "reference points")
    return tuple(int(a) for a in anchors)


def solve_anchors_blocking(inputs):
    """The engine's automatic A, B, C for ``inputs`` (from :func:`gather_for_anchors`)."""
    result = core.morph_surface(inputs.source, inputs.target, inputs.faces, inputs.times,
                                **inputs.solve_kwargs())
    return chosen_anchors(result)


# ---------------------------------------------------------------------------
# Solving

def check_result(inputs, result):
    frames = np.asarray(result.frames)
    expected = (len(inputs.times), len(inputs.source), 3)
    if frames.shape != expected:
        raise core.MorphError(f"The solver returned frames of shape {frames.shape}, expected "
                              f"{expected}")
    if not np.isfinite(frames).all():
        raise core.MorphError("The solver returned coordinates that are not finite")
    return result


def solve_blocking(inputs, *, out=None):
    """Solve on the calling thread, printing progress lines (background mode)."""
    out = out or sys.stdout
    last = [None, 0.0]

    def progress(fraction, message):
        now = time.monotonic()
        if message != last[0] or now - last[1] > 1.0:
            print(f"Strain Morph: {100.0 * float(fraction):5.1f}%  {message}", file=out, flush=True)
            last[0], last[1] = message, now

    result = core.morph_surface(inputs.source, inputs.target, inputs.faces, inputs.times,
                                progress=progress, **inputs.solve_kwargs())
    print("Strain Morph: 100.0%  solved", file=out, flush=True)
    return check_result(inputs, result)


class Job:
    """One solve in a worker thread. Only :meth:`poll` and :meth:`cancel` touch it from outside."""

    def __init__(self, inputs, kind=BAKE):
        self.inputs = inputs
        self.kind = kind
        self.fraction = 0.0
        self.message = "Starting"
        self.state = RUNNING
        self.result = None
        self.error = None           # message for the user when state is ERROR
        self.details = None         # traceback of an unexpected exception
        self.started = None
        self._cancel = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="strain-morph-solve", daemon=True)

    # worker side ---------------------------------------------------------
    def _progress(self, fraction, message):
        with self._lock:
            self.fraction = min(max(float(fraction), 0.0), 1.0)
            self.message = str(message)
        if self._cancel.is_set():
            raise core.Cancelled()

    def _run(self):
        inputs = self.inputs
        try:
            result = core.morph_surface(inputs.source, inputs.target, inputs.faces, inputs.times,
                                        progress=self._progress, cancel=self._cancel,
                                        **inputs.solve_kwargs())
            result = check_result(inputs, result)
            if self.kind == ANCHORS:
                result = chosen_anchors(result)
        except core.Cancelled:
            outcome = (CANCELLED, None, None, None)
        except core.MorphError as e:
            outcome = (ERROR, None, str(e), None)
        except Exception as e:  # forwarded to the main thread and reported there
            outcome = (ERROR, None, f"The solver failed unexpectedly: {type(e).__name__}: {e}",
                       traceback.format_exc())
        else:
            outcome = (CANCELLED, None, None, None) if self._cancel.is_set() else \
                (DONE, result, None, None)
        with self._lock:
            self.state, self.result, self.error, self.details = outcome

    # main-thread side ----------------------------------------------------
    def start(self):
        self.started = time.monotonic()
        self._thread.start()
        return self

    def poll(self):
        """The state now (RUNNING, DONE, ERROR or CANCELLED); never blocks."""
        with self._lock:
            state = self.state
        if state != RUNNING and self._thread.is_alive():
            self._thread.join(0.05)  # the worker is only returning
        return state

    def cancel(self):
        """Ask the worker to stop; it does within about a second (poll until not RUNNING)."""
        self._cancel.set()

    @property
    def cancelling(self):
        return self._cancel.is_set()

    def join(self, timeout=None):
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def status_line(self):
        with self._lock:
            fraction, message = self.fraction, self.message
        if self._cancel.is_set() and self.state == RUNNING:
            return "Cancelling..."
        return f"{100.0 * fraction:.0f}%  {message}"


_jobs = {}


def job_for(obj):
    """The job of source ``obj`` (running or not yet concluded), or None."""
    if obj is None:
        return None
    return _jobs.get(obj.session_uid)


def job_for_uid(uid):
    """The job registered for the source with ``session_uid`` ``uid``, or None."""
    return _jobs.get(uid)


def start(inputs, kind=BAKE):
    """Start a :class:`Job` for ``inputs``; MorphError if its source already has one."""
    job = _jobs.get(inputs.source_uid)
    if job is not None:
        raise core.MorphError(f"'{inputs.source_name}' is already being morphed; wait or cancel")
    job = Job(inputs, kind)
    _jobs[inputs.source_uid] = job
    return job.start()


def forget(job):
    """Drop ``job`` from the registry (after it has been concluded)."""
    if _jobs.get(job.inputs.source_uid) is job:
        del _jobs[job.inputs.source_uid]


def stop_all(timeout=5.0):
    """Cancel every job and wait for its worker; nothing is baked. Returns how many were stopped."""
    jobs = list(_jobs.values())
    _jobs.clear()
    for job in jobs:
        job.cancel()
    deadline = time.monotonic() + timeout
    for job in jobs:
        job.join(max(deadline - time.monotonic(), 0.0))
    return len(jobs)


def source_object(inputs, need_object_mode=True):
    """The source object of ``inputs`` if it still exists unchanged enough to bake onto."""
    obj = bpy.data.objects.get(inputs.source_name)
    if obj is None or obj.session_uid != inputs.source_uid:
        obj = next((o for o in bpy.data.objects if o.session_uid == inputs.source_uid), None)
    if obj is None or obj.type != 'MESH':
        raise core.MorphError(f"'{inputs.source_name}' was removed during the solve; nothing baked")
    if len(obj.data.vertices) != len(inputs.source):
        raise core.MorphError(f"'{obj.name}' changed its vertex count during the solve; "
                              "nothing baked")
    if need_object_mode and obj.mode != 'OBJECT':
        raise core.MorphError(f"'{obj.name}' is in Edit Mode; nothing baked. Leave Edit Mode "
                              "and bake again")
    return obj


def finish(job, report):
    """Conclude a job that is no longer RUNNING, on the main thread.

    DONE: bake onto the source (or, for an ANCHORS job, set its A, B, C) and report; ERROR: one ``report({'ERROR'}, ...)``;
    CANCELLED: nothing changes. Returns the operator result set
    ({'FINISHED'} or {'CANCELLED'}) and the list of created shape keys.
    """
    from . import bake

    forget(job)
    if job.state == CANCELLED:
        report({'WARNING'}, "Strain Morph cancelled; nothing was baked")
        return {'CANCELLED'}, []
    if job.state == ERROR:
        if job.details:
            print(job.details, file=sys.stderr)
        report({'ERROR'}, job.error)
        return {'CANCELLED'}, []
    if job.state != DONE:
        raise RuntimeError(f"finish() called on a job that is {job.state}")
    try:
        obj = source_object(job.inputs, need_object_mode=job.kind == BAKE)
    except core.MorphError as e:
        report({'ERROR'}, str(e))
        return {'CANCELLED'}, []
    if job.kind == ANCHORS:
        from .properties import set_anchors

        set_anchors(obj.strain_morph, job.result)
        report({'INFO'}, "Automatic reference points A, B, C: vertices "
                         + ", ".join(str(a) for a in job.result))
        return {'FINISHED'}, []
    keys = bake.write_bake(obj, job.inputs, job.result)
    for w in job.result.warnings:
        report({'WARNING'}, str(w))
    report({'INFO'}, "Baked " + obj.strain_morph.bake_info)
    return {'FINISHED'}, keys
