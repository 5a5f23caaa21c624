"""The stages of a surface morph that can run before the morph is asked for.

:func:`prepare_surface` runs the contact search and the tetrahedralization of
``morph_surface`` for a source surface and a resolution (``surface.source_tet_mesh``,
the same stages with the same cache keys), and with a ``target`` also the embedding
and the target fit (``surface.fit_stage``). A later ``morph_surface`` of that source
at that resolution finds them in the cache and starts with the fit, or with the
solve when the target was given. Used to do this work while the user is still
choosing settings.

``low_priority`` lowers the scheduling priority of the calling thread, after the
contact search and before fTetWild starts, where the operating system has
per-thread priorities (Linux: ``os.setpriority`` on the thread's id); the fTetWild
child process started from that thread inherits it. Elsewhere it does nothing. The
contact search runs first at normal priority because it holds Python's GIL for
stretches: a lowered thread holding it would keep other threads waiting longer. For
the same reason the fit should run in a thread whose priority was not lowered (call
this twice: without ``target`` and ``low_priority``, then with ``target``). The
thread keeps the lower priority: call it from a thread made for this work.
"""

import os
import sys
import threading

import numpy as np

from . import surface as _surface
from .cache import ContentCache
from .tetrahedralize import DEFAULT_MESHER, check_resolution
from .weld import Weld

__all__ = ["prepare_surface", "lower_thread_priority", "LOW_PRIORITY"]

#: Niceness added to a background thread (and its fTetWild child) by ``low_priority``.
LOW_PRIORITY = 10


def lower_thread_priority(increment=LOW_PRIORITY):
    """Lower the calling thread's priority by ``increment`` (Linux); True when it was lowered."""
    if not sys.platform.startswith("linux") or not hasattr(os, "setpriority"):
        return False
    try:
        tid = threading.get_native_id()
        now = os.getpriority(os.PRIO_PROCESS, tid)
        os.setpriority(os.PRIO_PROCESS, tid, min(now + int(increment), 19))
    except OSError:
        return False
    return True


def prepare_surface(source, faces, *, target=None, resolution=None, cancel=None,
                    cache_dir=None, in_process=False, progress=None, low_priority=False,
                    mesher=DEFAULT_MESHER):
    """Contacts and tet mesh of ``source`` at ``resolution`` (and the fit to ``target``),
    cached as ``morph_surface`` does.

    source : (n, 3) float, the surface as ``morph_surface`` gets it; faces : (f, 3) int;
    target : (n, 3) float or None, the target as ``morph_surface`` will get it: the
    embedding and the target fit are prepared too; resolution : tet edges along the
    bounding-box diagonal (None: the default); cancel : threading.Event (raises
    ``Cancelled``; kills a running fTetWild); cache_dir : the cache directory (the one the
    morph will use); in_process : run fTetWild in this process; progress(fraction,
    message) : the tetrahedralization's; low_priority : lower this thread's priority
    before fTetWild (see the module notes); mesher : as ``morph_surface``'s.

    Returns (tet_points (p, 3), tets (m, 4)). Raises ``MorphError`` for bad input.
    """
    given_target = target is not None
    source, target, faces, _ = _surface._check_input(
        source, target if given_target else source, faces, np.zeros(1))
    res = check_resolution(resolution)
    # welded and moved as the morph welds and moves them (without a target: the copies in the
    # source)
    weld = Weld([source, target], faces)
    (source, target), faces = weld.keys, weld.faces
    _surface._check_cancel(cancel)
    cache = ContentCache(cache_dir)
    lowered = []

    def report(fraction, message):
        # tetrahedralize reports first, before fTetWild starts: after the contact search
        if low_priority and not lowered:
            lowered.append(lower_thread_priority())
        if progress is not None:
            progress(fraction, message)

    tet_input, moved, tet_points, tets, hosts = _surface.source_tet_mesh(
        source, faces, res, cache=cache, warnings=[], progress=report, cancel=cancel,
        in_process=in_process, mesher=mesher)
    if given_target:
        _surface._check_cancel(cancel)
        _surface.fit_stage(source, target, tet_input, moved, tet_points, tets, faces=faces,
                           cache=cache, clock=_surface._Clock(), cancel=cancel, hosts=hosts)
    return weld.moved_back(tet_points), tets
