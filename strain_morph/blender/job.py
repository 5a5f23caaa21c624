"""Solve a morph off the main thread and hand back the result.

Main thread: :func:`gather` (from ``inputs``) validates the two objects and copies
everything the solver needs into numpy arrays (``foreach_get``); nothing of bpy
crosses into the worker. :class:`Job` runs ``core.morph_surface`` in a ``threading.Thread`` with a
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

import bpy
import numpy as np

from .. import core
from ..core.linear_solve import CHOLESKY_MAX_FLOPS
from ..core.surface import RESOLUTION_ADVICE
from ..core.tetrahedralize import DEFAULT_RESOLUTION

#: Solver options of a solve in a worker thread beside the interface, which must keep redrawing:
#: CHOLMOD holds Python's lock while it factors, so large factorizations are made in a child
#: process there (``core.linear_solve``). A solve on the calling thread has no such bound.
INTERFACE_SOLVER = {"cholesky_max_flops": CHOLESKY_MAX_FLOPS}

RUNNING = "RUNNING"
DONE = "DONE"
ERROR = "ERROR"
CANCELLED = "CANCELLED"

BAKE = "bake"          # solve and bake shape keys
ANCHORS = "anchors"    # only find the engine's automatic A, B, C

# the inputs and the mesh reading are part of this module's interface
from .inputs import MorphInputs, gather, gather_for_anchors  # noqa: E402,F401
from .reading import (mode_name, pair_problem, pair_problem_cached,  # noqa: E402,F401
                      polygon_layout, triangles, vertex_positions)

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

    wait_for_prework(inputs, progress)
    result = inputs.morph(progress=progress)
    print("Strain Morph: 100.0%  solved", file=out, flush=True)
    return check_result(inputs, result)


def wait_for_prework(inputs, progress=None):
    """Block until running work before the click that makes this solve's volume mesh is done
    (synchronous solves; a :class:`Job` waits in its worker instead)."""
    from . import prework

    work = prework.handoff(inputs)
    if work is not None:
        work[0].wait(work[1], fit=work[2], progress=progress)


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
        self.prework = None         # prework.handoff(inputs): what to wait for, or None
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
            if self.prework is not None:
                work, resolution, fit = self.prework
                work.wait(resolution, fit=fit, cancel=self._cancel, progress=self._progress)
            result = inputs.morph(progress=self._progress, cancel=self._cancel,
                                  solver_options=INTERFACE_SOLVER)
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
    from . import prework

    job.prework = prework.handoff(inputs)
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


#: What the warnings about a preview's volume mesh advise instead of another resolution when
#: the preview's resolution is not the bake's (the full bake makes its own volume mesh).
PREVIEW_ADVICE = ("this is the preview's coarser volume mesh; the full bake (Morph & Bake) "
                  "builds its own at the bake's resolution")


def bake_warnings(inputs, result):
    """The warnings of a finished bake as the user reads them (list of str): the inputs' and
    the morph's; the advice to try another resolution becomes ``PREVIEW_ADVICE`` for a
    preview at a resolution other than its bake's."""
    out = [str(w) for w in list(inputs.warnings) + list(result.warnings)]
    if getattr(inputs, "preview", False):
        own = inputs.settings.get("resolution") or DEFAULT_RESOLUTION
        if float(inputs.resolution or DEFAULT_RESOLUTION) != float(own):
            out = [w.replace(RESOLUTION_ADVICE, PREVIEW_ADVICE) for w in out]
    return out


def report_done(obj, inputs, result, report):
    """The warnings of a finished bake and its one-line summary."""
    for w in bake_warnings(inputs, result):
        report({'WARNING'}, w)
    report({'INFO'}, "Baked " + obj.strain_morph.bake_info)
