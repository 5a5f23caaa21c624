"""Independent work on threads (strain_morph/core/parallel.py)."""

import threading

import pytest

from strain_morph.core import parallel


def test_results_in_order_on_any_number_of_threads(monkeypatch):
    for threads in (1, 2, 5):
        monkeypatch.setattr(parallel, "workers", lambda threads=threads: threads)
        assert parallel.parallel_map(lambda i: i * i, 7) == [i * i for i in range(7)]
    assert parallel.parallel_map(lambda i: i, 0) == []


def test_work_runs_on_several_threads(monkeypatch):
    monkeypatch.setattr(parallel, "workers", lambda: 3)
    names = set()
    barrier = threading.Barrier(3, timeout=10)

    def work(i):  # three pieces that can only finish together
        names.add(threading.current_thread().name)
        barrier.wait()
        return i

    assert parallel.parallel_map(work, 3) == [0, 1, 2]
    assert len(names) == 3


def test_one_thread_runs_in_the_caller(monkeypatch):
    monkeypatch.setattr(parallel, "workers", lambda: 1)
    here = threading.current_thread()
    assert parallel.parallel_map(lambda i: threading.current_thread() is here, 3) == [True] * 3


def test_workers_counts_the_cores_of_this_process():
    assert parallel.workers() >= 1


def test_aside_runs_beside_the_caller_and_hands_back_result_or_error():
    started, release = threading.Event(), threading.Event()

    def side(x):
        started.set()
        assert release.wait(10)     # finishes only once the caller has gone on
        return threading.current_thread().name, 2 * x

    future = parallel.aside(side, 21)
    assert started.wait(10)         # running while this thread goes on
    release.set()
    name, value = future.result(10)
    assert value == 42 and name != threading.current_thread().name

    def fails():
        raise ValueError("side")

    with pytest.raises(ValueError, match="side"):
        parallel.aside(fails).result(10)


def test_single_threaded_blas_inside_the_block_and_restored_after(two_blas_threads):
    blas_threads = two_blas_threads
    with parallel.single_threaded_blas():
        assert blas_threads() == {1}
        with parallel.single_threaded_blas():   # nested
            assert blas_threads() == {1}
        assert blas_threads() == {1}
    assert blas_threads() == {2}
    with pytest.raises(ValueError):
        with parallel.single_threaded_blas():
            raise ValueError("inside")
    assert blas_threads() == {2}        # restored on an error too


def test_single_threaded_blas_holds_until_the_last_thread_leaves(two_blas_threads):
    blas_threads = two_blas_threads
    inside, leave_a, a_left = threading.Event(), threading.Event(), threading.Event()

    def a():
        with parallel.single_threaded_blas():
            inside.set()
            assert leave_a.wait(10)
        a_left.set()

    thread = threading.Thread(target=a)
    thread.start()
    assert inside.wait(10)
    with parallel.single_threaded_blas():       # b enters while a is inside ...
        leave_a.set()
        assert a_left.wait(10)
        assert blas_threads() == {1}      # ... and a leaving first does not lift it
    thread.join(10)
    assert blas_threads() == {2}


def test_parallel_map_runs_with_one_blas_thread(two_blas_threads, monkeypatch):
    blas_threads = two_blas_threads
    monkeypatch.setattr(parallel, "workers", lambda: 2)
    assert parallel.parallel_map(lambda i: blas_threads(), 2) == [{1}, {1}]
    assert blas_threads() == {2}


def test_without_threadpoolctl_blas_keeps_its_threads_and_work_runs(two_blas_threads, monkeypatch):
    import sys

    blas_threads = two_blas_threads
    monkeypatch.setitem(sys.modules, "threadpoolctl", None)   # the package's import fails
    monkeypatch.setattr(parallel, "workers", lambda: 2)
    with parallel.single_threaded_blas():
        assert blas_threads() == {2}
    assert parallel.parallel_map(lambda i: i + 1, 3) == [1, 2, 3]


def test_child_processes_get_no_console_window_on_windows(monkeypatch):
    """Both children (fTetWild's and CHOLMOD's) are started with ``CREATE_NO_WINDOW`` where
    subprocess has it (Windows: Blender is a windowed program), with 0 elsewhere."""
    import subprocess

    import numpy as np

    from strain_morph.core import cholesky_child, ftetwild

    flags = []

    def refuse(*args, creationflags=None, **kwargs):
        flags.append(creationflags)
        raise OSError("not started in this test")

    monkeypatch.setattr(subprocess, "Popen", refuse)
    assert parallel.child_flags() == getattr(subprocess, "CREATE_NO_WINDOW", 0)
    monkeypatch.setattr(subprocess, "CREATE_NO_WINDOW", 0x08000000, raising=False)
    monkeypatch.setattr(ftetwild, "require_pytetwild", lambda: None)
    monkeypatch.setattr(ftetwild, "run_in_process", lambda *a: "in process")
    said = []
    points, faces = np.eye(3), np.array([[0, 1, 2]])
    assert ftetwild.run_child(points, faces, {}, lambda *a: None, None, 1.0, said.append) == "in process"
    with pytest.raises(cholesky_child.ChildFailed):
        cholesky_child.CholeskyProcess(np.zeros(1), np.zeros(1), 1)
    assert flags == [0x08000000, 0x08000000] and said
