"""Work ahead of a morph: core.prepare_surface (strain_morph/core/prepare.py)."""

import sys
import threading

import numpy as np
import pytest

from strain_morph import core
from strain_morph.core import Cancelled, MorphError
from strain_morph.core import prepare as P
from strain_morph.core import surface as S
from strain_morph.core import ftetwild as T
from test_surface import icosphere

RES = 10


def stretched():
    v, f = icosphere(2)
    src = v * [1.0, 0.6, 0.4]
    tgt = src.copy()
    tgt[:, 0] += 0.3 * src[:, 1] ** 2
    return src, tgt, f


@pytest.fixture
def counted(monkeypatch):
    """Counts of fTetWild child processes and contact searches started."""
    counts = {"ftetwild": 0, "contacts": 0}
    popen = T.subprocess.Popen
    separate = S.separate_contacts

    def spy_popen(*args, **kwargs):
        counts["ftetwild"] += 1
        return popen(*args, **kwargs)

    def spy_separate(*args, **kwargs):
        counts["contacts"] += 1
        return separate(*args, **kwargs)

    monkeypatch.setattr(T.subprocess, "Popen", spy_popen)
    monkeypatch.setattr(S, "separate_contacts", spy_separate)
    return counts


@pytest.mark.parametrize("mesher", core.MESHERS)
def test_morph_after_prepare_runs_neither_ftetwild_nor_the_contact_search(tmp_path, counted,
                                                                          mesher):
    src, tgt, f = stretched()
    pts, tets = core.prepare_surface(src, f, resolution=RES, cache_dir=tmp_path, mesher=mesher)
    runs = {"ftetwild": int(mesher == "ftetwild"), "contacts": 1}   # the lattice: no fTetWild
    assert counted == runs
    r = core.morph_surface(src, tgt, f, np.linspace(0, 1, 3), resolution=RES, cache_dir=tmp_path,
                           mesher=mesher)
    assert counted == runs
    # the morph solved on exactly the prepared tet mesh
    np.testing.assert_array_equal(r.tet_mesh[0], pts)
    np.testing.assert_array_equal(r.tet_mesh[1], tets)


def test_the_default_resolution_and_mesher_are_the_morphs_defaults(tmp_path, counted):
    src, tgt, f = stretched()
    core.prepare_surface(src, f, cache_dir=tmp_path)
    core.morph_surface(src, tgt, f, np.linspace(0, 1, 2), cache_dir=tmp_path)
    assert counted == {"ftetwild": 0, "contacts": 1}
    core.prepare_surface(src, f, cache_dir=tmp_path, mesher="ftetwild")
    core.morph_surface(src, tgt, f, np.linspace(0, 1, 2), cache_dir=tmp_path, mesher="ftetwild")
    assert counted == {"ftetwild": 1, "contacts": 1}


def test_another_resolution_is_another_tet_mesh(tmp_path, counted):
    src, tgt, f = stretched()
    core.prepare_surface(src, f, resolution=RES, cache_dir=tmp_path, mesher="ftetwild")
    core.morph_surface(src, tgt, f, np.linspace(0, 1, 2), resolution=RES + 2, cache_dir=tmp_path,
                       mesher="ftetwild")
    assert counted == {"ftetwild": 2, "contacts": 2}


def test_cancel_raises_cancelled_and_caches_nothing(tmp_path, counted):
    src, _, f = stretched()
    cancel = threading.Event()
    cancel.set()
    with pytest.raises(Cancelled):
        core.prepare_surface(src, f, resolution=RES, cache_dir=tmp_path, cancel=cancel)
    assert counted["ftetwild"] == 0
    assert not any(p.name.startswith("tets-") for p in tmp_path.iterdir())


def test_cancel_while_ftetwild_runs(tmp_path):
    src, _, f = stretched()
    cancel = threading.Event()

    def progress(fraction, message):
        cancel.set()            # the first report comes before fTetWild is done

    with pytest.raises(Cancelled):
        core.prepare_surface(src, f, resolution=RES, cache_dir=tmp_path, cancel=cancel,
                             progress=progress, mesher="ftetwild")


@pytest.mark.parametrize("bad", [dict(resolution=-1), dict(resolution="fine")])
def test_bad_resolution_is_a_morph_error(tmp_path, bad):
    src, _, f = stretched()
    with pytest.raises(MorphError):
        core.prepare_surface(src, f, cache_dir=tmp_path, **bad)


def test_bad_faces_are_a_morph_error(tmp_path):
    src, _, f = stretched()
    with pytest.raises(MorphError):
        core.prepare_surface(src, f + len(src), resolution=RES, cache_dir=tmp_path)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="per-thread priority is Linux's")
def test_low_priority_lowers_only_the_calling_thread():
    import os

    seen = {}

    def work():
        tid = threading.get_native_id()
        seen["before"] = os.getpriority(os.PRIO_PROCESS, tid)
        seen["lowered"] = P.lower_thread_priority()
        seen["after"] = os.getpriority(os.PRIO_PROCESS, tid)

    main = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    t = threading.Thread(target=work)
    t.start()
    t.join()
    assert seen["lowered"]
    assert seen["after"] == min(seen["before"] + P.LOW_PRIORITY, 19)
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == main


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="per-thread priority is Linux's")
def test_low_priority_ftetwild_child_runs_at_the_lower_priority(tmp_path, monkeypatch):
    import os

    src, _, f = stretched()
    popen = T.subprocess.Popen
    nice = []

    def spy(*args, **kwargs):
        proc = popen(*args, **kwargs)
        nice.append(os.getpriority(os.PRIO_PROCESS, proc.pid))
        return proc

    monkeypatch.setattr(T.subprocess, "Popen", spy)
    base = os.getpriority(os.PRIO_PROCESS, 0)
    errors = []

    def work():
        try:
            core.prepare_surface(src, f, resolution=RES, cache_dir=tmp_path, low_priority=True,
                                 mesher="ftetwild")
        except Exception as e:  # reported by the assertion below
            errors.append(e)

    t = threading.Thread(target=work)
    t.start()
    t.join()
    assert errors == []
    assert nice == [min(base + P.LOW_PRIORITY, 19)]


@pytest.mark.parametrize("mesher", core.MESHERS)
def test_with_the_target_the_morph_starts_with_the_solve(tmp_path, counted, monkeypatch, mesher):
    src, tgt, f = stretched()
    fits = []
    real_fit = S.fit_target

    def spy_fit(*args, **kwargs):
        fits.append(1)
        return real_fit(*args, **kwargs)

    monkeypatch.setattr(S, "fit_target", spy_fit)
    runs = {"ftetwild": int(mesher == "ftetwild"), "contacts": 1}
    core.prepare_surface(src, f, resolution=RES, cache_dir=tmp_path, mesher=mesher)
    assert fits == []                               # without a target: no fit
    core.prepare_surface(src, f, target=tgt, resolution=RES, cache_dir=tmp_path, mesher=mesher)
    assert counted == runs and fits == [1]
    r = core.morph_surface(src, tgt, f, np.linspace(0, 1, 3), resolution=RES, cache_dir=tmp_path,
                           mesher=mesher)
    assert counted == runs and fits == [1]
    # another target needs its own fit, on the same tet mesh
    core.morph_surface(src, tgt * 1.1, f, np.linspace(0, 1, 2), resolution=RES,
                       cache_dir=tmp_path, mesher=mesher)
    assert counted == runs and fits == [1, 1]
    assert len(r.tet_mesh[0]) > 0


def test_a_target_of_another_size_is_a_morph_error(tmp_path):
    src, tgt, f = stretched()
    with pytest.raises(MorphError):
        core.prepare_surface(src, f, target=tgt[:-1], resolution=RES, cache_dir=tmp_path)


def test_a_seamed_mesh_is_prepared_as_the_morph_welds_it(tmp_path, counted):
    from test_surface import seamed

    P, F, _ = seamed(2)
    tgt = P * [1.1, 1.0, 0.9]
    pts, tets = core.prepare_surface(P, F, target=tgt, resolution=RES, cache_dir=tmp_path)
    r = core.morph_surface(P, tgt, F, np.linspace(0, 1, 3), resolution=RES, cache_dir=tmp_path)
    assert counted == {"ftetwild": 0, "contacts": 1}
    np.testing.assert_array_equal(r.tet_mesh[1], tets)
