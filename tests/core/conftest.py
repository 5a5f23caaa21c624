"""Fixtures of the engine's tests."""

import pytest


def blas_threads():
    """The thread counts of the BLAS libraries loaded in this process (a set)."""
    from threadpoolctl import threadpool_info
    return {lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"}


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
        if blas_threads() != {2}:
            pytest.skip("no BLAS library whose threads threadpoolctl can set")
        yield blas_threads
    finally:
        parallel.on_blas_thread(limits.restore_original_limits)
