"""The background-thread job runner (strain_morph/blender/job.py) and the operator's plumbing.

These tests replace ``core.morph_surface`` by a fake (linear blend, progress
calls, cancel checks, sleeps): they test threads, polling, cancel and error
reporting, not the morph. The real solver's responsiveness is tested in
test_morph_bake.py.
"""

import time

import bpy
import numpy as np
import pytest

import strain_morph
from strain_morph import core
from strain_morph.blender import bake, job, modal, operators
from strain_morph.blender import inputs as inputs_module
from strain_morph.blender.properties import get_anchors, set_anchors


def _inputs(src, tgt, frames=6):
    return job.gather(src, tgt, frames=frames, frame_start=1, anchors=None,
                      interpolation="LINEAR", rigid="SLERP", space="LOCAL", resolution=0)


class Reports(list):
    def __call__(self, kind, message):
        self.append((set(kind), message))

    def of(self, kind):
        return [m for k, m in self if kind in k]


def test_worker_runs_off_the_main_thread_and_result_is_baked(pair, helpers, monkeypatch):
    fake = helpers.fake_morph(delay=0.01)
    monkeypatch.setattr(core, "morph_surface", fake)
    src, tgt = pair
    j = job.start(_inputs(src, tgt))
    assert job.job_for(src) is j
    assert j.status_line() != ""
    longest, _ = helpers.drive(j)
    assert j.poll() == job.DONE
    assert fake.calls[0]["thread"] == "strain-morph-solve"
    # beside the interface the solver bounds CHOLMOD's factorizations
    assert fake.calls[0]["solver_options"] == job.INTERFACE_SOLVER
    assert job.INTERFACE_SOLVER == {"cholesky_max_flops": core.linear_solve.CHOLESKY_MAX_FLOPS}
    assert longest < 0.1
    reports = Reports()
    result, keys = job.finish(j, reports)
    assert result == {'FINISHED'} and len(keys) == 6
    assert reports.of('ERROR') == [] and len(reports.of('INFO')) == 1
    assert job.job_for(src) is None
    np.testing.assert_allclose(helpers.evaluated_positions(src, 6), helpers.positions(tgt.data),
                               atol=1e-6)


def _id_props(obj):
    group = obj.get("strain_morph")
    return group.to_dict() if group is not None else None


def test_progress_is_visible_from_the_main_thread_and_not_saved(pair, helpers, monkeypatch):
    monkeypatch.setattr(core, "morph_surface", helpers.fake_morph(delay=0.02))
    src, tgt = pair
    stored = _id_props(src)
    j = job.start(_inputs(src, tgt))
    seen = []

    def look(j):
        seen.append((j.fraction, operators.status_line(j)))     # what the status bar shows
        return False

    helpers.drive(j, until=look)
    fractions = [f for f, _ in seen]
    assert fractions == sorted(fractions) and fractions[-1] > 0.5 and fractions[0] < 0.5
    assert all("'Source'" in line and "frame" in line for _, line in seen[5:])
    # the progress lives in Python, not in the object's (saved) properties
    assert _id_props(src) == stored
    job.finish(j, Reports())


def test_cancel_half_way_leaves_the_scene_unchanged(pair, helpers, monkeypatch):
    monkeypatch.setattr(core, "morph_surface", helpers.fake_morph(delay=0.02))
    src, tgt = pair
    src.shape_key_add(name="Basis", from_mix=False)
    src.shape_key_add(name="Mine", from_mix=False).value = 0.25
    before = helpers.snapshot()
    j = job.start(_inputs(src, tgt))
    helpers.drive(j, until=lambda j: j.fraction >= 0.5)
    assert j.poll() == job.RUNNING
    j.cancel()
    helpers.drive(j)
    assert j.poll() == job.CANCELLED
    reports = Reports()
    assert job.finish(j, reports) == ({'CANCELLED'}, [])
    assert reports.of('ERROR') == []
    assert helpers.snapshot() == before


@pytest.mark.parametrize("error, expected", [
    (None, "ZeroDivisionError: fake failure in the worker"),
    (core.MorphError("the target folds over itself; fix face 12"),
     "the target folds over itself; fix face 12"),
])
def test_worker_exception_arrives_as_one_error_report(pair, helpers, monkeypatch, error,
                                                      expected):
    if error is None:
        fake = helpers.fake_morph(fail_at=2)
    else:
        def fake(*a, **k):
            raise error
    monkeypatch.setattr(core, "morph_surface", fake)
    src, tgt = pair
    before = helpers.snapshot()
    j = job.start(_inputs(src, tgt))
    helpers.drive(j)
    assert j.poll() == job.ERROR
    reports = Reports()
    assert job.finish(j, reports) == ({'CANCELLED'}, [])
    errors = reports.of('ERROR')
    assert len(errors) == 1 and expected in errors[0]
    assert helpers.snapshot() == before


def test_one_job_per_source(pair, helpers, monkeypatch):
    monkeypatch.setattr(core, "morph_surface", helpers.fake_morph(delay=0.05))
    src, tgt = pair
    j = job.start(_inputs(src, tgt))
    with pytest.raises(core.MorphError, match="already being morphed"):
        job.start(_inputs(src, tgt))
    assert "already being morphed" in operators.context_problem(bpy.context)
    with pytest.raises(RuntimeError, match="already being morphed"):
        bpy.ops.strain_morph.bake()
    # another source may run at the same time
    other = helpers.link("Other", src.data.copy())
    j2 = job.start(_inputs(other, tgt))
    j.cancel()
    j2.cancel()
    helpers.drive(j)
    helpers.drive(j2)


def test_cancel_operator(pair, helpers, monkeypatch):
    monkeypatch.setattr(core, "morph_surface", helpers.fake_morph(delay=0.05))
    src, tgt = pair
    assert not bpy.ops.strain_morph.cancel.poll()
    j = job.start(_inputs(src, tgt))
    assert bpy.ops.strain_morph.cancel() == {'FINISHED'}
    helpers.drive(j)
    assert j.poll() == job.CANCELLED


def test_closing_the_file_stops_the_worker(pair, helpers, monkeypatch):
    monkeypatch.setattr(core, "morph_surface", helpers.fake_morph(delay=0.05))
    src, tgt = pair
    j = job.start(_inputs(src, tgt, frames=50))
    bpy.ops.wm.read_factory_settings(use_empty=True)         # runs the load_pre handlers
    assert not j._thread.is_alive()
    assert j.poll() == job.CANCELLED and job._jobs == {}


def test_unregister_stops_the_worker(pair, helpers, monkeypatch):
    monkeypatch.setattr(core, "morph_surface", helpers.fake_morph(delay=0.05))
    src, tgt = pair
    j = job.start(_inputs(src, tgt, frames=50))
    strain_morph.unregister()
    try:
        assert not j._thread.is_alive() and j.poll() == job.CANCELLED
    finally:
        strain_morph.register()


def test_background_operator_is_synchronous_and_prints_progress(pair, helpers, monkeypatch,
                                                               capsys):
    fake = helpers.fake_morph()
    monkeypatch.setattr(core, "morph_surface", fake)
    src, tgt = pair
    assert bpy.ops.strain_morph.bake(frames=4) == {'FINISHED'}
    out = capsys.readouterr().out
    assert "Strain Morph:" in out and "100.0%" in out
    assert fake.calls[0]["thread"] == "MainThread"
    assert len(bake.key_names(src, "Morph")) == 4


def test_operator_falls_back_to_panel_settings(pair, helpers, monkeypatch):
    fake = helpers.fake_morph()
    monkeypatch.setattr(core, "morph_surface", fake)
    src, tgt = pair
    p = src.strain_morph
    p.frames, p.frame_start, p.interpolation, p.rigid, p.resolution = 3, 7, "LENGTH", "PAPER", 300
    p.volume = "STRAIN"
    set_anchors(p, (0, 9, 20))
    p.name = "Grow"
    bpy.ops.strain_morph.bake()
    assert fake.calls[-1] == dict(anchors=(0, 9, 20), interpolation="length", rigid="paper",
                                  volume="strain", resolution=300, thread="MainThread")
    assert bake.bakes(src) == ["Grow"] and len(bake.key_names(src, "Grow")) == 3
    # explicit operator arguments win, and are stored for the next bake
    bpy.ops.strain_morph.bake(frames=2, anchors=(1, 2, 30), interpolation="LINEAR")
    assert fake.calls[-1]["anchors"] == (1, 2, 30) and fake.calls[-1]["rigid"] == "paper"
    assert (p.frames, get_anchors(p), p.interpolation) == (2, (1, 2, 30), "LINEAR")
    assert bake.bakes(src) == ["Grow"] and len(bake.key_names(src, "Grow")) == 2
    assert fake.calls[-1]["volume"] == "strain" and p.volume == "STRAIN"
    bpy.ops.strain_morph.bake(volume="LINEAR")
    assert fake.calls[-1]["volume"] == "linear" and p.volume == "LINEAR"
    p.mesher = "FTETWILD"                         # the panel's Volume Mesh reaches the engine
    bpy.ops.strain_morph.bake()
    assert fake.calls[-1]["mesher"] == "ftetwild" and p.mesher == "FTETWILD"
    bpy.ops.strain_morph.bake(mesher="LATTICE")
    assert "mesher" not in fake.calls[-1] and p.mesher == "LATTICE"


def test_start_frame_is_the_scenes_until_set(pair, helpers, monkeypatch):
    monkeypatch.setattr(core, "morph_surface", helpers.fake_morph())
    src, tgt = pair
    bpy.context.scene.frame_start = 12
    assert bpy.ops.strain_morph.bake(frames=3) == {'FINISHED'}
    np.testing.assert_allclose(helpers.evaluated_positions(src, 14), helpers.positions(tgt.data),
                               atol=1e-6)
    np.testing.assert_allclose(helpers.evaluated_positions(src, 12), helpers.positions(src.data),
                               atol=1e-6)


def test_auto_anchor_job_sets_the_engines_choice(pair, helpers, monkeypatch):
    fake = helpers.fake_morph(delay=0.01, chosen=(4, 8, 15))
    monkeypatch.setattr(core, "morph_surface", fake)
    src, _ = pair
    j = job.start(job.gather_for_anchors(src, resolution=20), job.ANCHORS)
    assert helpers.drive(j)[0] < 0.1 and j.poll() == job.DONE
    reports = Reports()
    assert job.finish(j, reports) == ({'FINISHED'}, [])
    assert get_anchors(src.strain_morph) == (4, 8, 15)
    assert "4, 8, 15" in reports.of('INFO')[0]
    assert src.data.shape_keys is None                      # nothing baked
    # the background operator does the same synchronously
    set_anchors(src.strain_morph, (-1, -1, -1))
    assert bpy.ops.strain_morph.anchors_auto() == {'FINISHED'}
    assert get_anchors(src.strain_morph) == (4, 8, 15)
    assert fake.calls[-1]["anchors"] is None and fake.calls[-1]["resolution"] == 20


def test_auto_anchor_job_without_a_choice_reports_an_error(pair, helpers, monkeypatch):
    monkeypatch.setattr(core, "morph_surface", helpers.fake_morph(chosen=()))
    src, _ = pair
    with pytest.raises(RuntimeError, match="does not report"):
        bpy.ops.strain_morph.anchors_auto()
    assert get_anchors(src.strain_morph) == (-1, -1, -1)


def _modal_op(j=None):
    """The bake operator's modal methods bound to a stand-in instance (running ``j`` if given)."""
    import types

    cls = operators.STRAINMORPH_OT_bake
    op = types.SimpleNamespace(_job=j, _area=None, reports=Reports())
    op.report = op.reports
    for name in ("modal", "cancel", "begin", "_status", "_end"):
        setattr(op, name, getattr(cls, name).__get__(op))
    if j is not None:
        modal.begin(op, None)
    return op


class _Event:
    def __init__(self, type, value='NOTHING', x=0, y=0):
        self.type, self.value = type, value
        self.mouse_x, self.mouse_y = x, y


def _tick_until_done(op, timeout=20):
    result, t0 = {'PASS_THROUGH'}, time.monotonic()
    while result == {'PASS_THROUGH'}:
        time.sleep(0.02)
        result = op.modal(bpy.context, _Event('TIMER'))
        assert time.monotonic() - t0 < timeout
    return result


def test_modal_timer_drives_the_job_to_a_bake(pair, helpers, monkeypatch):
    monkeypatch.setattr(core, "morph_surface", helpers.fake_morph(delay=0.01))
    src, tgt = pair
    op = _modal_op(job.start(_inputs(src, tgt)))
    assert op.modal(bpy.context, _Event('MOUSEMOVE')) == {'PASS_THROUGH'}
    assert _tick_until_done(op) == {'FINISHED'}
    assert len(bake.key_names(src, "Morph")) == 6 and op.reports.of('ERROR') == []
    assert job.job_for(src) is None and modal.live_count() == 0


def test_modal_notices_a_job_stopped_from_outside(pair, helpers, monkeypatch):
    monkeypatch.setattr(core, "morph_surface", helpers.fake_morph(delay=0.05))
    src, tgt = pair
    j = job.start(_inputs(src, tgt, frames=30))
    op = _modal_op(j)
    job.stop_all()                                   # what closing the file does
    assert op.modal(bpy.context, _Event('TIMER')) == {'CANCELLED'}
    assert not j._thread.is_alive() and modal.live_count() == 0


def test_a_previews_warnings_point_to_the_full_bake_not_to_another_resolution(pair):
    # a preview of a bake above the preview's resolution has a coarser volume mesh of its
    # own: its warnings about that mesh say the full bake builds its own instead; at the
    # bake's own resolution the mesh is the bake's, and the advice stands
    from types import SimpleNamespace

    from strain_morph.core.surface import RESOLUTION_ADVICE

    src, tgt = pair
    left_out = f"3 tetrahedra of the fitted target tet mesh were inverted; {RESOLUTION_ADVICE}"
    result = SimpleNamespace(warnings=[left_out, "at t = 0.5 the reference point C ..."])
    full = job.gather(src, tgt, frames=3)
    assert job.bake_warnings(full, result) == result.warnings
    same = job.gather(src, tgt, frames=3, preview=True)
    assert same.resolution == inputs_module.PREVIEW_RESOLUTION
    assert job.bake_warnings(same, result) == result.warnings
    preview = job.gather(src, tgt, frames=3, preview=True, resolution=40)
    said = job.bake_warnings(preview, result)
    assert RESOLUTION_ADVICE not in said[0] and said[0].endswith(job.PREVIEW_ADVICE)
    assert said[1] == result.warnings[1]
