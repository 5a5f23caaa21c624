"""Fixtures of the engine's tests."""

import pytest
from threadpoolctl import threadpool_info


def blas_threads(libraries=None):
    """The thread counts of the BLAS libraries loaded in this process (a set); ``libraries``:
    of those (file paths) alone."""
    return {lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"
            and (libraries is None or lib["filepath"] in libraries)}


def _settable():
    """The BLAS libraries (file paths) that now run two threads: those whose thread count
    threadpoolctl set (a library built single-threaded, as cvxopt's, keeps one)."""
    return {lib["filepath"] for lib in threadpool_info()
            if lib["user_api"] == "blas" and lib["num_threads"] == 2}


@pytest.fixture
def two_blas_threads():
    """BLAS libraries at two threads (whatever this machine's default), so that a limit to one
    is visible; gives :func:`blas_threads`. Set and undone on the thread the engine sets BLAS limits on (threadpoolctl 3.7+
    lets one Python thread at a time change OpenBLAS's setting)."""
    import numpy  # noqa: F401  (loads numpy's BLAS)
    import scipy.linalg  # noqa: F401  (and scipy's)
    from threadpoolctl import threadpool_limits

    from strain_morph.core import parallel

    limits = parallel.on_blas_thread(threadpool_limits, 2, "blas")
    try:
        settable = _settable()
        if not settable:
            pytest.skip("no BLAS library whose threads threadpoolctl can set")
        yield lambda: blas_threads(settable)
    finally:
        parallel.on_blas_thread(limits.restore_original_limits)
