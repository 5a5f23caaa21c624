"""Independent work on threads (strain_morph/core/parallel.py)."""

import threading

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
