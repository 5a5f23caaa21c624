"""Independent pieces of work on threads: numpy's loops and SuperLU release the GIL, so pieces
of vectorised work (chunks of tets, frames of a surface) run on the cores the process may use.
Results come back in order and do not depend on the number of threads."""

import os
from concurrent.futures import ThreadPoolExecutor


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
