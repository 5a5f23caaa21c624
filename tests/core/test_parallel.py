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
