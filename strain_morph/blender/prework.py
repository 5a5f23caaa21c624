"""Work before the click: the source's volume mesh is built while the artist sets up the bake.

When the panel shows a source and a target (an object or a shape key) that fit,
:func:`notice` (called from the panel's draw, where it only compares a few
numbers) schedules a start through ``bpy.app.timers`` after a short debounce. The
timer callback :func:`tick` copies the source's Basis and triangles and the target
as the bake will read it out on the main thread (``foreach_get``, a few
milliseconds for 20,000 vertices) and starts ``core.prepare_surface`` in threads:
the contact search and the volume mesh (lowered to low priority once the contact
search is done, an fTetWild child process too, see ``core.prepare``), then the
target fit at normal priority (it holds Python's GIL for stretches, which a lowered
thread would hold longer), into the cache the bake uses, at the bake's resolution
(a preview works at its own coarser one). A different selection, source, target or
resolution or space cancels it (an fTetWild child is killed) and schedules the new pair. The
Morph & Bake that follows finds the result in the cache, or waits for the running
work instead of starting it a second time (:func:`handoff`).

Off with the add-on preference *Prepare in the Background*, and in background
mode (no timers run there). An edit of what the work read (the source's mesh or shape
keys, the target's mesh, the target's placement when the bake works in world space) is
seen by :func:`on_depsgraph_update`, which schedules the pair again: :func:`tick` reads it
anew after the debounce and starts the work again only when the data differ (a frame
change that only moves the bake's own keys reads the same Basis and starts nothing).
"""

import threading
import time

import bpy
import numpy as np
from bpy.app.handlers import persistent

from .. import core
from ..core.tetrahedralize import DEFAULT_RESOLUTION
from . import reading

#: Seconds the panel must show the same pair before the work starts.
DEBOUNCE = 0.5
#: Seconds between two looks at a running job.
POLL = 0.25

RUNNING = "RUNNING"
DONE = "DONE"
FAILED = "FAILED"
CANCELLED = "CANCELLED"


def resolutions(resolution):
    """The resolutions prepared for a bake at ``resolution``: its own (a preview's coarser
    one takes a moment)."""
    return (float(resolution or DEFAULT_RESOLUTION),)


class Prework:
    """``core.prepare_surface`` of one source at a few resolutions in a low-priority thread."""

    def __init__(self, signature, source_uid, points, faces, resolutions, cache_dir,
                 target=None, mesher=core.DEFAULT_MESHER):
        self.signature = signature
        self.mesher = mesher        # the engine's name of the volume mesher
        self.source_uid = source_uid
        self.points = points
        self.faces = faces
        self.target = target        # (n, 3) as the bake reads it, or None (no fit prepared)
        self.resolutions = tuple(float(r) for r in resolutions)
        self.cache_dir = cache_dir
        self.meshed = 0             # how many of the resolutions have their tet mesh
        self.finished = 0           # ... and their fit (or need none)
        self.state = RUNNING
        self.fraction = 0.0
        self.message = "waiting"
        self.error = None
        self._cancel = threading.Event()
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, name="strain-morph-prework",
                                        daemon=True)

    def _progress(self, fraction, message):
        self.fraction, self.message = float(fraction), str(message)

    def _run(self):
        try:
            for res in self.resolutions:
                self._in_lowered_thread(res)
                self.meshed += 1
                if self.target is not None:
                    core.prepare_surface(self.points, self.faces, target=self.target,
                                         resolution=res, cancel=self._cancel,
                                         cache_dir=self.cache_dir, mesher=self.mesher)
                self.finished += 1
        except core.Cancelled:
            self.state = CANCELLED
        except core.MorphError as e:      # the bake will say it again, where the user acts
            self.state, self.error = FAILED, str(e)
        except Exception as e:  # noqa: BLE001 - kept for the bake, which repeats the work
            self.state, self.error = FAILED, f"{type(e).__name__}: {e}"
        else:
            self.state = CANCELLED if self._cancel.is_set() else DONE
        finally:
            self._done.set()

    def _in_lowered_thread(self, res):
        """Contacts and tet mesh at ``res`` in a thread of its own, whose priority is lowered
        (this thread keeps its own for the fit)."""
        raised = []

        def run():
            try:
                core.prepare_surface(self.points, self.faces, resolution=res,
                                     cancel=self._cancel, cache_dir=self.cache_dir,
                                     progress=self._progress, low_priority=True,
                                     mesher=self.mesher)
            except BaseException as e:  # re-raised in the calling thread
                raised.append(e)

        helper = threading.Thread(target=run, name="strain-morph-prework-tets", daemon=True)
        helper.start()
        helper.join()
        if raised:
            raise raised[0]

    def start(self):
        self._thread.start()
        return self

    def cancel(self):
        self._cancel.set()

    @property
    def running(self):
        return not self._done.is_set()

    def join(self, timeout=None):
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def wait(self, resolution, fit=True, cancel=None, progress=None, interval=0.05):
        """Block until the volume mesh at ``resolution`` (and with ``fit`` its fit) is made
        or the work is over (from a bake's worker thread); ``Cancelled`` when ``cancel`` is
        set first. ``progress(fraction, message)`` follows the work."""
        need = self.resolutions.index(float(resolution)) + 1

        def done():
            return (self.finished if fit else self.meshed) >= need

        while not done() and not self._done.wait(interval):
            if cancel is not None and cancel.is_set():
                raise core.Cancelled()
            if progress is not None:
                progress(0.3 * self.fraction, self.message + " (started before the click)")
        return self.state

    def matches(self, inputs):
        """The resolution of ``inputs`` (``MorphInputs``) when this work makes exactly the
        volume mesh they need, else None."""
        res = float(inputs.resolution or DEFAULT_RESOLUTION)
        same = (inputs.source_uid == self.source_uid and res in self.resolutions
                and inputs.mesher == self.mesher
                and np.shape(inputs.source) == self.points.shape
                and np.array_equal(inputs.source, self.points)
                and np.shape(inputs.faces) == self.faces.shape
                and np.array_equal(inputs.faces, self.faces))
        return res if same else None

    def reads(self, points, faces, target):
        """Whether this work was started on exactly these source ``points``, ``faces`` and
        ``target`` (None: no fit)."""
        return (np.array_equal(points, self.points) and np.array_equal(faces, self.faces)
                and ((target is None and self.target is None)
                     or (target is not None and self.target is not None
                         and np.array_equal(target, self.target))))

    def same_target(self, inputs):
        """Whether this work fits the target of ``inputs`` (so the bake finds the fit too)."""
        return self.target is not None and np.shape(inputs.target) == self.target.shape \
            and np.array_equal(inputs.target, self.target)


_current = None          # the Prework running or last run
_pending = None          # (signature, source uid, due time)


def current():
    """The :class:`Prework` running or last run, or None."""
    return _current


def is_background():
    return bpy.app.background


def enabled():
    """Whether work may start before the click: the preference, and never in background mode."""
    if is_background():
        return False
    from .prefs import prework_enabled

    return prework_enabled()


def _register_timer(fn, delay):
    if not bpy.app.timers.is_registered(fn):
        bpy.app.timers.register(fn, first_interval=delay)


def signature(source, target, props):
    """A cheap identity of what the volume mesh depends on and of the pair (no mesh data read)."""
    mesh = source.data
    space = props.space
    world = tuple(v for row in source.matrix_world for v in row) if space == 'WORLD' else ()
    target_id = ("key", props.target_key) if props.target_key else \
        ("object", target.session_uid if target is not None else None)
    return (source.session_uid, mesh.session_uid, len(mesh.vertices), len(mesh.polygons),
            target_id, int(props.resolution), space, world, bool(props.use_evaluated),
            props.mesher.lower())


def notice(source, target, props, problem):
    """The panel shows ``source`` and ``target`` (or its ``props.target_key``); ``problem`` is
    why they cannot be baked, or None. Cheap: compares and schedules, never computes."""
    global _pending
    if problem is not None or source is None or not enabled():
        forget()
        return
    sig = signature(source, target, props)
    if _pending is not None and _pending[0] == sig:
        return
    if _current is not None and _current.signature == sig and _current.state != CANCELLED:
        return
    stop()
    _pending = (sig, source.session_uid, time.monotonic() + DEBOUNCE)
    _register_timer(tick, DEBOUNCE)


def _find(uid):
    return next((o for o in bpy.data.objects if o.session_uid == uid), None)


def _begin(sig, uid):
    """Copy the source out and start the work (main thread); None when it no longer fits."""
    global _current
    source = _find(uid)
    if source is None or source.type != 'MESH' or source.mode != 'OBJECT' \
            or len(source.data.vertices) != sig[2] or len(source.data.polygons) != sig[3]:
        return None
    points = reading.basis_positions(source)
    target = _target_points(source, sig)
    if sig[6] == 'WORLD':
        points = reading.apply(reading.matrix(source.matrix_world), points)
    faces = reading.triangles(source.data)
    if not np.isfinite(points).all() or len(faces) == 0:
        return None
    work = _current
    if work is not None and work.signature == sig and work.state in (RUNNING, DONE) \
            and work.reads(points, faces, target):
        return work  # seen again after an update that changed nothing it read
    if work is not None and work.running:
        work.cancel()
    from .prefs import cache_dir

    _current = Prework(sig, uid, points, faces, resolutions(sig[5]), cache_dir(),
                       target, mesher=sig[9]).start()
    return _current


def _target_points(source, sig):
    """The target of signature ``sig`` read as the bake reads it (``inputs.gather``), in the
    morph space; None when it cannot be read (the fit is then left to the bake)."""
    kind, which = sig[4]
    src_world = reading.matrix(source.matrix_world)
    if kind == "key":
        key = source.data.shape_keys
        kb = key.key_blocks.get(which) if key is not None else None
        if kb is None or len(kb.data) != len(source.data.vertices):
            return None
        points, world = reading.key_positions(kb), src_world
    else:
        target = _find(which)
        if target is None or target.type != 'MESH' \
                or len(target.data.vertices) != len(source.data.vertices):
            return None
        points, world, problem = reading.seen_mesh(target, sig[8])
        if problem:
            return None
    if sig[6] == 'WORLD':
        points = reading.apply(world, points)
    return points if np.isfinite(points).all() else None


def tick():
    """The timer callback: start the scheduled work once its debounce is over; seconds to the
    next call, or None when there is nothing left to do."""
    global _pending
    if _pending is not None:
        sig, uid, due = _pending
        now = time.monotonic()
        if now < due:
            return max(due - now, 0.01)
        _pending = None
        if enabled():
            _begin(sig, uid)
    if _current is not None and _current.running:
        return POLL
    return None


@persistent
def on_depsgraph_update(_scene, depsgraph):
    """After a change in the scene: when it touched what the work at hand read (the source
    object's geometry, which holds its shape keys; the target object's geometry, or its
    placement when the bake works in world space), schedule the same pair again
    (:func:`tick` reads it anew and starts only when it differs). Cheap: compares ids."""
    global _pending
    work = _current
    if work is None or _pending is not None:
        return
    sig = work.signature
    kind, which = sig[4]
    target_uid = which if kind == "object" else None
    for update in depsgraph.updates:
        ob = update.id.original if isinstance(update.id, bpy.types.Object) else None
        if ob is None:
            continue
        uid = ob.session_uid
        if (uid == work.source_uid and update.is_updated_geometry) or (
                uid == target_uid and (update.is_updated_geometry or
                                       (sig[6] == 'WORLD' and update.is_updated_transform))):
            _pending = (sig, work.source_uid, time.monotonic() + DEBOUNCE)
            _register_timer(tick, DEBOUNCE)
            return


def register():
    """Watch the scene for edits of what the work read."""
    if on_depsgraph_update not in bpy.app.handlers.depsgraph_update_post:
        bpy.app.handlers.depsgraph_update_post.append(on_depsgraph_update)


def unregister():
    if on_depsgraph_update in bpy.app.handlers.depsgraph_update_post:
        bpy.app.handlers.depsgraph_update_post.remove(on_depsgraph_update)


def stop():
    """Cancel the running work (its fTetWild child is killed) and the scheduled one."""
    global _pending
    _pending = None
    if _current is not None and _current.running:
        _current.cancel()


def forget():
    """:func:`stop`, and forget the pair, so the same pair seen again starts again."""
    global _current
    stop()
    _current = None


def handoff(inputs):
    """For a bake about to solve ``inputs``: (the running :class:`Prework` making exactly the
    volume mesh the bake needs, its resolution, whether it also fits the bake's target) to
    wait for, else None. Other running work goes on at its low priority."""
    global _pending
    _pending = None
    work = _current
    if work is None or not work.running:
        return None
    res = work.matches(inputs)
    return (work, res, work.same_target(inputs)) if res is not None else None


def shutdown(timeout=2.0):
    """Cancel everything and wait for the thread (add-on disabled, file closed)."""
    work = _current
    forget()
    if bpy.app.timers.is_registered(tick):
        bpy.app.timers.unregister(tick)
    if work is not None:
        work.join(timeout)
