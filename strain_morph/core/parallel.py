"""Independent pieces of work on threads: numpy's loops and SuperLU release the GIL, so pieces
of vectorised work (chunks of tets, frames of a surface) run on the cores the process may use.
Results come back in order and do not depend on the number of threads."""

import os
import threading
from concurrent.futures import ThreadPoolExecutor

_aside = None  # the side thread of :func:`aside`, made on first use
_aside_lock = threading.Lock()


def workers():
    """Threads for independent work: the cores this process may use."""
    cores = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else range(os.cpu_count() or 1)
    return max(1, len(cores))


def parallel_map(work, count):
    """``[work(i) for i in range(count)]``, on up to :func:`workers` threads."""
    threads = min(workers(), count)
    if threads <= 1:
        return [work(i) for i in range(count)]
    with ThreadPoolExecutor(threads) as pool:
        return list(pool.map(work, range(count)))


def aside(work, *args):
    """A Future of ``work(*args)`` computed on a thread shared by every caller (created on first
    use), for a side result wanted only at the end of a longer computation on this thread."""
    global _aside
    with _aside_lock:
        if _aside is None:
            _aside = ThreadPoolExecutor(1, thread_name_prefix="strain-morph-aside")
    return _aside.submit(work, *args)
