"""The stages of a surface morph that depend on the source alone, run ahead of the morph.

:func:`prepare_surface` runs the contact search and the tetrahedralization of
``morph_surface`` for a source surface and a resolution, with the same cache keys,
so a later ``morph_surface`` of that source at that resolution (into any target)
finds both in the cache and starts with the target fit. Used to do this work while
the user is still choosing settings.

``low_priority`` lowers the scheduling priority of the calling thread, after the
contact search and before fTetWild starts, where the operating system has
per-thread priorities (Linux: ``os.setpriority`` on the thread's id); the fTetWild
child process started from that thread inherits it. Elsewhere it does nothing. The
contact search runs first at normal priority because it holds Python's GIL for
stretches: a lowered thread holding it would keep other threads waiting longer. The
thread keeps the lower priority: call it from a thread made for this work.
"""

import os
import sys
import threading

import numpy as np

from . import surface as _surface
from .errors import MorphError
from .tetrahedralize import tetrahedralize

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


def _tet_input(source, faces, edge, cache_dir):
    """(tet_input, moved) of ``separate_contacts``, through morph_surface's contacts cache."""
    s = _surface
    if hasattr(s, "ContentCache"):
        cache = s.ContentCache(cache_dir)
        settings = s._DEFAULTS.contacts
        key = cache.key("contacts", s.VERSION, settings, source, faces, np.array([edge]))
        hit = cache.load(key, ("tet_input", "moved"))
        if hit is None:
            tet_input, moved = s.separate_contacts(source, faces, edge, settings)
            cache.save(key, tet_input=tet_input, moved=moved)
            return tet_input, moved, cache
        return hit["tet_input"], hit["moved"].astype(bool), cache
    store = s._Store(cache_dir)
    key = store.key("contacts", source, faces, edge, s._CONTACT_RADIUS, s._CONTACT_GEODESIC,
                    s._CONTACT_DETOUR, s._CONTACT_SHIFT, s._CONTACT_FALLOFF)
    hit = store.load(key, ("tet_input", "moved"))
    if hit is None:
        tet_input, moved = s.separate_contacts(source, faces, edge)
        store.save(key, tet_input=tet_input, moved=moved)
        return tet_input, moved, None
    return hit["tet_input"], hit["moved"].astype(bool), None


def prepare_surface(source, faces, *, resolution=None, cancel=None, cache_dir=None,
                    in_process=False, progress=None, low_priority=False):
    """Contacts and tet mesh of ``source`` at ``resolution``, cached as ``morph_surface`` does.

    source : (n, 3) float, the surface as ``morph_surface`` gets it; faces : (f, 3) int;
    resolution : tet edges along the bounding-box diagonal (None: the default);
    cancel : threading.Event (raises ``Cancelled``; kills a running fTetWild);
    cache_dir : the cache directory (the one the morph will use); in_process : run
    fTetWild in this process; progress(fraction, message) : the tetrahedralization's;
    low_priority : lower this thread's priority before fTetWild (see the module notes).

    Returns (tet_points (p, 3), tets (m, 4)). Raises ``MorphError`` for bad input.
    """
    source, _, faces, _ = _surface._check_input(source, source, faces, np.zeros(1))
    check = getattr(_surface, "check_resolution", None)
    if check is not None:
        res = check(resolution)
    else:
        try:
            res = float(_surface.DEFAULT_RESOLUTION if resolution is None else resolution)
        except (TypeError, ValueError) as exc:
            raise MorphError(f"resolution must be a number, not {resolution!r}") from exc
        if not np.isfinite(res) or res <= 0:
            raise MorphError(f"resolution must be a positive number, not {resolution!r}")
    _surface._check_cancel(cancel)
    diag = float(np.linalg.norm(source.max(0) - source.min(0)))
    tet_input, _moved, cache = _tet_input(source, faces, diag / res, cache_dir)
    _surface._check_cancel(cancel)
    if low_priority:
        lower_thread_priority()
    if cache is not None:
        return tetrahedralize(tet_input, faces, resolution=res, progress=progress,
                              cancel=cancel, in_process=in_process, cache=cache,
                              warnings=cache.warnings)
    return tetrahedralize(tet_input, faces, resolution=resolution, progress=progress,
                          cancel=cancel, in_process=in_process, cache_dir=cache_dir)
