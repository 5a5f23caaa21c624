"""Independent pieces of work on threads: numpy's loops and SuperLU release the GIL, so pieces
of vectorised work (chunks of tets, frames of a surface) run on the cores the process may use.
Results come back in order and do not depend on the number of threads.

While this package's threads share the cores, the BLAS libraries (numpy's and scipy's
OpenBLAS) run one thread each (:func:`single_threaded_blas`): a BLAS call that splits itself
over the cores waits for threads whose cores are busy with the other pieces of work, and its
idle threads spin on them. That takes threadpoolctl (a dependency of the package, bundled in
the extension); without it the BLAS libraries keep their threads, with the same answers. The
limit is set and undone on one thread of its own: OpenBLAS's thread count is one setting for
the whole process, and threadpoolctl (from 3.7) lets only one Python thread at a time change it.
"""

import os
import subprocess
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager

_aside = None  # the side thread of :func:`aside`, made on first use
_aside_lock = threading.Lock()
_blas_lock = threading.Lock()
_blas = {"users": 0, "limits": None}  # callers inside single_threaded_blas; the limits to undo
_blas_thread = None  # the thread that sets and undoes BLAS limits, made on first use


def child_flags():
    """``creationflags`` for a child process: on Windows no console window of its own (Blender
    is a windowed program, and a console would flash up for every child); 0 elsewhere."""
    return getattr(subprocess, "CREATE_NO_WINDOW", 0)


def python_executable():
    """The interpreter to start a child process with (the same ``sys.path`` passed on):
    ``sys.executable`` when it is a Python binary (in Blender 2.91+ it is Blender's bundled
    Python, not Blender itself), else None."""
    exe = sys.executable
    if exe and os.path.basename(exe).lower().startswith("python") and os.path.isfile(exe):
        return exe
    return None


def workers():
    """Threads for independent work: the cores this process may use."""
    cores = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else range(os.cpu_count() or 1)
    return max(1, len(cores))


def parallel_map(work, count):
    """``[work(i) for i in range(count)]``, on up to :func:`workers` threads."""
    threads = min(workers(), count)
    if threads <= 1:
        return [work(i) for i in range(count)]
    with single_threaded_blas(), ThreadPoolExecutor(threads) as pool:
        return list(pool.map(work, range(count)))


@contextmanager
def single_threaded_blas():
    """One BLAS thread in this process while the block runs (while this package's threads
    share the cores), then the BLAS libraries' own thread counts again. Blocks may nest and run
    on several threads at once: the limit holds until the last one ends."""
    with _blas_lock:
        if _blas["users"] == 0:
            _blas["limits"] = on_blas_thread(_limit_blas, 1)
        _blas["users"] += 1
    try:
        yield
    finally:
        with _blas_lock:
            _blas["users"] -= 1
            if _blas["users"] == 0 and _blas["limits"] is not None:
                on_blas_thread(_blas["limits"].restore_original_limits)
                _blas["limits"] = None


def on_blas_thread(work, *args):
    """``work(*args)`` on the one thread that sets BLAS thread counts (see the module)."""
    global _blas_thread
    with _aside_lock:
        if _blas_thread is None:
            _blas_thread = ThreadPoolExecutor(1, thread_name_prefix="strain-morph-blas")
    return _blas_thread.submit(work, *args).result()


def _limit_blas(threads):
    """threadpoolctl's limit of every loaded BLAS library to ``threads`` (undone by its
    ``restore_original_limits()``), or None without threadpoolctl."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return None
    return threadpool_limits(limits=threads, user_api="blas")


def aside(work, *args):
    """A Future of ``work(*args)`` computed on a thread shared by every caller (created on first
    use), for a side result wanted only at the end of a longer computation on this thread."""
    global _aside
    with _aside_lock:
        if _aside is None:
            _aside = ThreadPoolExecutor(1, thread_name_prefix="strain-morph-aside")
    return _aside.submit(work, *args)
