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


from .reading import (apply as _apply, basis_positions, check_different, check_finite,  # noqa: F401
                      matrix as _matrix, mode_name, pair_problem, pair_problem_cached,
                      polygon_layout, scale_warnings, seen_mesh, triangles, vertex_positions)


# ---------------------------------------------------------------------------
# What the worker gets

@dataclass
class MorphInputs:
    """Plain data for one solve; no bpy objects.

    source, target : (n, 3) float64 in the morph space; faces : (f, 3) int64;
    times : (k,) float64; to_local : (4, 4) float64 taking the morph space to
    the source object's coordinates, or None when they coincide; settings :
    the panel values to store on the object after the bake; name : the bake's
    name; target_key : the source's shape key used as the target, or None;
    basis_hash : ``bake.basis_hash`` of the source when read (checked before
    writing); warnings : non-fatal findings for the user; cache_dir : the
    tetrahedralization cache folder, None for the core's default.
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
    warnings: list = field(default_factory=list)
    cache_dir: str | None = None

    def solve_kwargs(self):
        kwargs = dict(anchors=self.anchors, interpolation=self.interpolation, rigid=self.rigid,
                      resolution=self.resolution)
        if self.cache_dir:
            kwargs["cache_dir"] = self.cache_dir
        return kwargs


def _reference_point_check():
    """The core's coincident/collinear test for A, B, C positions, if it has one."""
    try:
        from ..core.rigid_frame import check_reference_points
    except ImportError:
        return None
    return check_reference_points


def _cache_dir():
    """The tetrahedralization cache folder from the add-on preferences, or None (the core's)."""
    from .prefs import cache_dir

    return cache_dir()


def _basis_hash(source):
    """``bake.basis_hash(source)``: the content hash the writer checks before baking."""
    from . import bake

    fn = getattr(bake, "basis_hash", None)
    return fn(source) if fn is not None else None


def _check_choice(value, allowed, what):
    value = str(value).upper()
    if value not in allowed:
        raise core.MorphError(f"{what} must be {' or '.join(allowed)}, not {value!r}")
    return value


def _check_anchors(anchors, src, tgt):
    n = len(src)
    if anchors is not None:
        anchors = tuple(int(a) for a in anchors)
        if len(anchors) != 3:
            raise core.MorphError("Give three reference points A, B, C")
        if all(a < 0 for a in anchors):
            return None
        if any(a < 0 for a in anchors):
            raise core.MorphError("Set all three reference points A, B, C, or none of them "
                                  "for the automatic choice")
        for label, a in zip("ABC", anchors):
            if a >= n:
                raise core.MorphError(f"Reference point {label} is vertex {a}, but the mesh has "
                                      f"only {n} vertices (0 to {n - 1}); pick it again, or "
                                      "clear A, B, C for the automatic choice")
        if len(set(anchors)) < 3:
            raise core.MorphError("Reference points A, B, C must be three different vertices")
        check = _reference_point_check()
        if check is not None:
            for what, pts in (("source", src), ("target", tgt)):
                check(*pts[list(anchors)], what=what)
    return anchors


def gather(source, target, *, target_key=None, name="Morph", frame_start=1, frames=30,
           anchors=None, interpolation="LINEAR", rigid="SLERP", space="LOCAL", resolution=None,
           use_evaluated=True):
    """Validate the pair and copy the morph's inputs out of Blender.

    The source is read from its Basis; the target as seen (evaluated through the
    depsgraph: modifiers, armature pose, shape-key mix) unless ``use_evaluated``
    is False, which reads its raw mesh. ``target_key`` names a shape key of the
    source to morph into instead of a target object (``target`` is then ignored).
    name : the bake's name; anchors : (a, b, c) vertex indices or None (automatic);
    interpolation 'LINEAR' | 'LENGTH'; rigid 'SLERP' | 'PAPER'; space 'LOCAL' |
    'WORLD'; resolution : solver mesh edges along the bounding-box diagonal, 0 or
    None for the engine's default. Raises :class:`core.MorphError` with a message
    for the user; reads only, never writes. Non-fatal findings (non-uniform scale
    in Local space) are in ``MorphInputs.warnings``.
    """
    target_key = str(target_key) if target_key else None
    if target_key:
        target = None
    problem = pair_problem(source, target, target_key)
    if problem:
        raise core.MorphError(problem)
    for obj in (source, target):
        if obj is not None and obj.mode != 'OBJECT':
            raise core.MorphError(f"'{obj.name}' is in {mode_name(obj.mode)}; switch to Object "
                                  "Mode to bake")
    from . import bake

    check_name = getattr(bake, "check_name", None)
    if check_name is not None:
        check_name(source, name)        # refused before the solve, not after it
    elif not str(name).strip():
        raise core.MorphError("Give the bake a name")
    frames = int(frames)
    if frames < 2:
        raise core.MorphError(f"Frames must be at least 2 (the source and the target), not {frames}")
    interpolation = _check_choice(interpolation, ("LINEAR", "LENGTH"), "Interpolation")
    rigid = _check_choice(rigid, ("SLERP", "PAPER"), "Rigid motion")
    space = _check_choice(space, ("LOCAL", "WORLD"), "Space")
    key = source.data.shape_keys
    if key is not None and not key.use_relative:
        raise core.MorphError(f"The shape keys of '{source.name}' are set to Absolute; "
                              "switch them to Relative to bake")

    if space == "WORLD":
        view_layer = getattr(bpy.context, "view_layer", None)
        if view_layer is not None:
            view_layer.update()  # matrix_world after a script moved the objects
    src = basis_positions(source)
    src_world = _matrix(source.matrix_world)
    if target_key:
        from .reading import key_positions

        tgt, tgt_world = key_positions(key.key_blocks[target_key]), src_world
        target_label = f"its shape key '{target_key}'"
    else:
        tgt, tgt_world, problem = seen_mesh(target, use_evaluated)
        if problem:
            raise core.MorphError(problem)
        target_label = f"'{target.name}'"
    to_local = None
    if space == "WORLD":
        if abs(np.linalg.det(src_world[:3, :3])) < 1e-12:
            raise core.MorphError(f"'{source.name}' has a zero scale; fix its transform or use "
                                  "Local space")
        src, tgt = _apply(src_world, src), _apply(tgt_world, tgt)
        to_local = np.linalg.inv(src_world)
    check_finite(source.name, src)
    check_finite(target.name if target is not None else f"{source.name}: {target_key}", tgt)
    check_different(src, tgt, source.name, target_label, space)
    anchors = _check_anchors(anchors, src, tgt)

    res = float(resolution) if resolution else None
    target_name = target.name if target is not None else source.name
    settings = dict(target=target_name, target_key=target_key or "", name=name, frames=frames,
                    frame_start=int(frame_start), anchors=anchors or (-1, -1, -1),
                    interpolation=interpolation, rigid=rigid, space=space,
                    resolution=int(round(res)) if res else None, use_evaluated=bool(use_evaluated))
    return MorphInputs(
        source_name=source.name, source_uid=source.session_uid, target_name=target_name,
        source=src, target=tgt, faces=triangles(source.data),
        times=np.linspace(0.0, 1.0, frames), anchors=anchors,
        interpolation=interpolation.lower(), rigid=rigid.lower(), resolution=res,
        frame_start=int(frame_start), to_local=to_local, settings=settings, name=name,
        target_key=target_key, basis_hash=_basis_hash(source),
        warnings=scale_warnings(source, target, space), cache_dir=_cache_dir())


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
    src = basis_positions(source)
    check_finite(source.name, src)
    res = float(resolution) if resolution else None
    return MorphInputs(
        source_name=source.name, source_uid=source.session_uid, target_name=source.name,
        source=src, target=src, faces=triangles(source.data), times=np.zeros(1), anchors=None,
        interpolation="linear", rigid="slerp", resolution=res, frame_start=0, to_local=None,
        settings={}, cache_dir=_cache_dir())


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

    def discard(self):
        """Drop a result that is ready but not yet written (cancelled while it waited)."""
        with self._lock:
            if self.state == DONE:
                self.state, self.result = CANCELLED, None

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


def running_jobs():
    """Every registered job (solving, or solved and waiting to be baked)."""
    return list(_jobs.values())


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


def find_source(inputs):
    """The source object of ``inputs`` (by session id, so a rename does not lose it), or None."""
    obj = bpy.data.objects.get(inputs.source_name)
    if obj is None or obj.session_uid != inputs.source_uid:
        obj = next((o for o in bpy.data.objects if o.session_uid == inputs.source_uid), None)
    return obj


def source_object(inputs, need_object_mode=True):
    """The source object of ``inputs`` if it still exists unchanged enough to bake onto."""
    obj = find_source(inputs)
    if obj is None or obj.type != 'MESH':
        raise core.MorphError(f"'{inputs.source_name}' was removed during the solve; nothing baked")
    if len(obj.data.vertices) != len(inputs.source):
        raise core.MorphError(f"'{obj.name}' changed its vertex count during the solve; "
                              "nothing baked")
    if need_object_mode and obj.mode != 'OBJECT':
        raise core.MorphError(f"'{obj.name}' is in {mode_name(obj.mode)}; nothing baked. "
                              "Switch to Object Mode and bake again")
    return obj


def waiting_for(job):
    """The mode name (e.g. 'Sculpt Mode') a solved bake waits for its source to leave, or None.

    A result is never written while its source is in Edit or Sculpt Mode (leaving the
    mode would overwrite the keys); it waits, and is baked once the mode is left.
    """
    if job.kind != BAKE or job.poll() != DONE:
        return None
    obj = find_source(job.inputs)
    if obj is None or obj.mode == 'OBJECT':
        return None
    return mode_name(obj.mode)


def finish(job, report):
    """Conclude a job that is no longer RUNNING, on the main thread.

    DONE: bake onto the source (or, for an ANCHORS job, set its A, B, C) and report;
    ERROR: one ``report({'ERROR'}, ...)``; CANCELLED: nothing changes. Returns the
    operator result set ({'FINISHED'} or {'CANCELLED'}) and the list of created
    shape keys. Callers wait while :func:`waiting_for` names a mode.
    """
    from . import bake

    forget(job)
    if job.state == CANCELLED:
        report({'WARNING'}, f"Strain Morph of '{job.inputs.source_name}' cancelled; "
                            "nothing was baked")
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
        if job.kind == ANCHORS:
            from .properties import set_anchors

            set_anchors(obj.strain_morph, job.result)
            report({'INFO'}, "Automatic reference points A, B, C: vertices "
                             + ", ".join(str(a) for a in job.result))
            return {'FINISHED'}, []
        keys = bake.write_bake(obj, job.inputs, job.result)
    except core.MorphError as e:
        report({'ERROR'}, str(e))
        return {'CANCELLED'}, []
    report_done(obj, job.inputs, job.result, report)
    return {'FINISHED'}, keys


def report_done(obj, inputs, result, report):
    """The warnings of a finished bake and its one-line summary."""
    for w in list(inputs.warnings) + list(result.warnings):
        report({'WARNING'}, str(w))
    report({'INFO'}, "Baked " + obj.strain_morph.bake_info)
