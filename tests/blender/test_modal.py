"""The running bake's modal: Esc rules, results that wait for Object Mode, and cleanup on
unregister. The modal is driven by hand (background Blender has no event loop) on the
real window, screen, timers and status bar. The rule "no other modal operator runs"
reads ``Window.modal_operators``, which only the event loop fills: it is not exercised
here."""

import time
import types

import bpy
import pytest
from bl_ui.space_statusbar import STATUSBAR_HT_header

import strain_morph
from strain_morph import core
from strain_morph.blender import anchor_ops, bake, job, modal, operators


class Reports(list):
    def __call__(self, kind, message):
        self.append((set(kind), message))

    def of(self, kind):
        return [m for k, m in self if kind in k]


class Event:
    def __init__(self, type, value='PRESS', x=0, y=0):
        self.type, self.value, self.mouse_x, self.mouse_y = type, value, x, y


def _view3d():
    area = next(a for a in bpy.context.screen.areas if a.type == 'VIEW_3D')
    return area, next(r for r in area.regions if r.type == 'WINDOW')


def _start(src, tgt, frames=20, area=None):
    """A bake operator instance started as invoke() starts it, without the event loop."""
    cls = operators.STRAINMORPH_OT_bake
    op = types.SimpleNamespace(reports=Reports(), job_kind=job.BAKE)
    op.report = op.reports
    for name in ("modal", "cancel", "begin", "_status", "_end"):
        setattr(op, name, getattr(cls, name).__get__(op))
    override = dict(area=area) if area is not None else {}
    with bpy.context.temp_override(**override):
        op.begin(bpy.context, job.gather(src, tgt, frames=frames))
    return op


def _tick(op):
    return op.modal(bpy.context, Event('TIMER', 'NOTHING'))


def _tick_until(op, done, timeout=20.0):
    t0 = time.monotonic()
    while True:
        result = _tick(op)
        if done(result):
            return result
        assert time.monotonic() - t0 < timeout
        time.sleep(0.02)


def _draws_status():
    return STATUSBAR_HT_header.draw is operators.draw_status


@pytest.fixture(autouse=True)
def no_leftovers():
    yield
    modal.clear_all()


@pytest.fixture
def slow(monkeypatch, helpers):
    monkeypatch.setattr(core, "morph_surface", helpers.fake_morph(delay=0.02))


def test_status_bar_names_the_object_and_is_restored_at_the_end(pair, slow):
    src, tgt = pair
    op = _start(src, tgt, frames=6)
    assert _draws_status() and modal.live_count() == 1
    assert "Strain Morph 'Source':" in operators.status_line(op._job)
    assert _tick_until(op, lambda r: r != {'PASS_THROUGH'}) == {'FINISHED'}
    assert not _draws_status() and modal.live_count() == 0


def test_esc_cancels_only_over_the_3d_view_that_started_it(pair, slow, helpers):
    src, tgt = pair
    before = helpers.snapshot()
    area, region = _view3d()
    op = _start(src, tgt, area=area)
    inside = Event('ESC', x=region.x + region.width // 2, y=region.y + region.height // 2)
    elsewhere = Event('ESC', x=region.x - 5000, y=region.y - 5000)
    header = next(r for r in area.regions if r.type == 'HEADER' and r.width > 1)
    on_header = Event('ESC', x=header.x + header.width // 2, y=header.y + header.height // 2)
    for event in (elsewhere, on_header):
        assert op.modal(bpy.context, event) == {'PASS_THROUGH'}
        assert not op._job.cancelling
    assert op.modal(bpy.context, inside) == {'RUNNING_MODAL'} and op._job.cancelling
    assert _tick_until(op, lambda r: r != {'PASS_THROUGH'}) == {'CANCELLED'}
    assert helpers.snapshot() == before and modal.live_count() == 0


def test_esc_stops_playback_not_the_solve(pair, slow):
    src, tgt = pair
    area, region = _view3d()
    op = _start(src, tgt, area=area)
    inside = Event('ESC', x=region.x + region.width // 2, y=region.y + region.height // 2)
    with bpy.context.temp_override(area=area, region=region):
        bpy.ops.screen.animation_play()
    try:
        assert bpy.context.screen.is_animation_playing
        assert op.modal(bpy.context, inside) == {'PASS_THROUGH'} and not op._job.cancelling
    finally:
        with bpy.context.temp_override(area=area, region=region):
            bpy.ops.screen.animation_cancel(restore_frame=True)
    assert op.modal(bpy.context, inside) == {'RUNNING_MODAL'} and op._job.cancelling
    _tick_until(op, lambda r: r != {'PASS_THROUGH'})


def test_esc_passes_through_when_the_solve_was_not_started_from_a_view(pair, slow):
    src, tgt = pair
    _, region = _view3d()
    op = _start(src, tgt)                    # a script or another editor: no 3D View recorded
    inside = Event('ESC', x=region.x + region.width // 2, y=region.y + region.height // 2)
    assert op.modal(bpy.context, inside) == {'PASS_THROUGH'} and not op._job.cancelling
    op._job.cancel()
    _tick_until(op, lambda r: r != {'PASS_THROUGH'})


def test_result_arriving_in_edit_mode_waits_and_bakes_when_leaving(pair, slow, helpers):
    src, tgt = pair
    op = _start(src, tgt, frames=4)
    bpy.ops.object.mode_set(mode='EDIT')
    t0 = time.monotonic()
    while op._job.poll() == job.RUNNING:
        assert _tick(op) == {'PASS_THROUGH'} and time.monotonic() - t0 < 20
        time.sleep(0.02)
    for _ in range(3):                       # solved, and waiting
        assert _tick(op) == {'PASS_THROUGH'}
    assert job.waiting_for(op._job) == "Edit Mode"
    assert "bakes when it leaves Edit Mode" in operators.status_line(op._job)
    assert src.data.shape_keys is None and op.reports.of('ERROR') == []
    bpy.ops.object.mode_set(mode='OBJECT')
    assert _tick(op) == {'FINISHED'}
    assert len(bake.key_names(src, "Morph")) == 4 and modal.live_count() == 0
    helpers.select(src)
    assert abs(helpers.evaluated_positions(src, 4) - helpers.positions(tgt.data)).max() < 1e-5


def test_bake_now_leaves_sculpt_mode_and_bakes(pair, slow, helpers):
    src, tgt = pair
    op = _start(src, tgt, frames=3)
    bpy.ops.object.mode_set(mode='SCULPT')
    _tick_until(op, lambda r: job.waiting_for(op._job) is not None)
    assert job.waiting_for(op._job) == "Sculpt Mode"
    assert bpy.ops.strain_morph.bake_waiting(source="Source") == {'FINISHED'}
    assert src.mode == 'OBJECT'
    assert _tick(op) == {'FINISHED'} and len(bake.key_names(src, "Morph")) == 3


def test_cancel_while_waiting_drops_the_result(pair, slow, helpers):
    src, tgt = pair
    op = _start(src, tgt, frames=3)
    bpy.ops.object.mode_set(mode='EDIT')
    _tick_until(op, lambda r: job.waiting_for(op._job) is not None)
    assert bpy.ops.strain_morph.cancel(source="Source") == {'FINISHED'}
    assert _tick(op) == {'CANCELLED'}
    bpy.ops.object.mode_set(mode='OBJECT')
    assert src.data.shape_keys is None and job.job_for(src) is None


def test_unregister_mid_solve_leaves_no_timer_status_or_header(pair, slow, helpers):
    src, tgt = pair
    area, region = _view3d()
    op = _start(src, tgt, frames=50, area=area)
    entry = modal.entry_of(op)
    assert entry.timer is not None and entry.status and _draws_status()
    # a pick running at the same time sets the header text and the eyedropper cursor
    picker = types.SimpleNamespace(first=0, single=False, reports=[])
    picker.report = lambda kind, msg: picker.reports.append((kind, msg))
    cls = anchor_ops.STRAINMORPH_OT_pick_anchors
    for name in ("begin", "modal", "cancel", "_pick", "_header", "_finish"):
        setattr(picker, name, getattr(cls, name).__get__(picker))
    with bpy.context.temp_override(area=area, region=region):
        picker.begin(bpy.context)
    pick_entry = modal.entry_of(picker)
    assert pick_entry.header_area == area.as_pointer() and pick_entry.cursor
    worker = op._job
    strain_morph.unregister()                # Blender would drop both handlers, no cancel()
    try:
        assert modal.live_count() == 0 and not _draws_status()
        assert entry.timer is None and not entry.status
        assert pick_entry.header_area is None and not pick_entry.cursor
        assert not worker._thread.is_alive() and worker.poll() == job.CANCELLED
    finally:
        strain_morph.register()


def test_clear_all_counts_what_it_removes(pair, slow):
    src, tgt = pair
    _start(src, tgt, frames=50)
    assert modal.clear_all() == 2            # the timer and the status text
    assert modal.clear_all() == 0
    job.stop_all()


def test_closing_the_file_mid_solve_leaves_no_status(pair, slow):
    src, tgt = pair
    op = _start(src, tgt, frames=50)
    worker = op._job
    assert _draws_status()
    bpy.ops.wm.read_factory_settings(use_empty=True)        # runs the load_pre handlers
    assert modal.live_count() == 0 and not _draws_status()
    assert not worker._thread.is_alive()
    assert _tick(op) == {'CANCELLED'}                        # the modal, if it ticks again
