"""Work before the click: the volume mesh prepared in the background while the panel shows a
pair that fits (blender/prework.py, panel.py, job.py, prefs.py)."""

import types

import bpy
import numpy as np
import pytest

from strain_morph import api
from strain_morph.blender import inputs as inputs_module
from strain_morph.blender import job, prefs, prework, reading
from strain_morph.core import surface as S
from test_ui import draw_panel

RES = inputs_module.PREVIEW_RESOLUTION


@pytest.fixture
def ui(monkeypatch, tmp_path):
    """Prework as in the UI: not background; timers recorded (they never run headless) and
    driven by hand; the source stage's runs (its contact searches) and the target fits
    counted; an empty cache."""
    monkeypatch.setenv("STRAIN_MORPH_CACHE", str(tmp_path / "cache"))
    timers = []
    runs = []
    fits = []
    separate = S.separate_contacts
    fit_target = S.fit_target

    def spy(*args, **kwargs):
        runs.append(args)
        return separate(*args, **kwargs)

    def spy_fit(*args, **kwargs):
        fits.append(args[4])
        return fit_target(*args, **kwargs)

    monkeypatch.setattr(S, "fit_target", spy_fit)

    monkeypatch.setattr(prework, "is_background", lambda: False)
    monkeypatch.setattr(prework, "_register_timer", lambda fn, delay: timers.append((fn, delay)))
    monkeypatch.setattr(prework, "DEBOUNCE", 0.0)
    monkeypatch.setattr(S, "separate_contacts", spy)
    yield types.SimpleNamespace(timers=timers, runs=runs, fits=fits)
    prework.shutdown()


def run_timer():
    """Call the timer callback as Blender would until it asks not to be called again."""
    delay = prework.tick()
    while delay is not None:
        prework.current().join(delay)
        delay = prework.tick()


def prepared(src):
    """Show the pair at the preview's resolution and run its work to the end; the Prework."""
    src.strain_morph.resolution = RES
    draw_panel()
    run_timer()
    return prework.current()


def start_work(src):
    """Show the pair at the preview's resolution and start its work; the running Prework."""
    src.strain_morph.resolution = RES
    draw_panel()
    prework.tick()
    work = prework.current()
    assert work.running
    return work


def test_a_valid_pair_is_prepared_and_the_bake_finds_it(pair, ui):
    src, _ = pair
    src.strain_morph.resolution = RES
    draw_panel()
    assert [fn for fn, _ in ui.timers] == [prework.tick]
    assert prework.current() is None            # nothing starts inside draw
    run_timer()
    work = prework.current()
    assert work.state == prework.DONE and work.resolutions == (RES,)
    assert len(ui.runs) == 1
    assert bpy.ops.strain_morph.bake(frames=3) == {'FINISHED'}
    assert len(ui.runs) == 1                    # the source stage did not run again
    draw_panel()                                # the same pair: nothing new
    assert prework.tick() is None and len(ui.runs) == 1


def test_the_bake_waits_for_running_work_instead_of_repeating_it(pair, helpers, ui):
    src, tgt = pair
    src.strain_morph.resolution = RES
    draw_panel()
    assert prework.tick() == prework.POLL       # started, running
    inputs = job.gather(src, tgt, frames=3, resolution=RES)
    j = job.start(inputs)
    assert j.prework == (prework.current(), RES, True)
    _, messages = helpers.drive(j)
    assert j.poll() == job.DONE
    assert any("started before the click" in m for m in messages)
    assert len(ui.runs) == 1
    result, keys = job.finish(j, lambda *a: None)
    assert result == {'FINISHED'} and len(keys) == 3


def test_the_bakes_resolution_is_prepared_and_a_preview_makes_its_own(pair, ui):
    src, tgt = pair
    src.strain_morph.resolution = RES + 3
    draw_panel()
    run_timer()
    assert prework.current().resolutions == (RES + 3.0,) and len(ui.runs) == 1
    api.bake(src, tgt, frames=3, preview=True)      # the preview's own coarser resolution
    assert len(ui.runs) == 2
    api.bake(src, tgt, frames=3, resolution=RES + 3)   # found in the cache
    assert len(ui.runs) == 2


@pytest.mark.parametrize("change", ["selection", "resolution", "target key", "edit mode",
                                    "volume mesh"])
def test_a_change_cancels_the_running_work(pair, helpers, ui, change):
    src, tgt = pair
    work = start_work(src)
    if change == "selection":
        other = helpers.link("Other", tgt.data.copy())
        helpers.select(src, other)
    elif change == "resolution":
        src.strain_morph.resolution = RES + 1
    elif change == "volume mesh":
        src.strain_morph.mesher = "FTETWILD"
    elif change == "target key":
        src.shape_key_add(name="Basis", from_mix=False)
        key = src.shape_key_add(name="Wide", from_mix=False)
        co = helpers.positions(src.data)
        co[:, 0] *= 1.5
        key.data.foreach_set("co", co.astype("float32").ravel())
        src.strain_morph.target_key = "Wide"
    else:
        bpy.context.view_layer.objects.active = src
        bpy.ops.object.mode_set(mode='EDIT')
    draw_panel()
    assert work.join(5.0) and work.state == prework.CANCELLED
    if change == "edit mode":
        assert prework.current() is None and prework.tick() is None
        bpy.ops.object.mode_set(mode='OBJECT')
        draw_panel()                            # back in Object Mode: prepared again
    run_timer()
    assert prework.current() is not work and prework.current().state == prework.DONE
    assert prework.current().mesher == ("ftetwild" if change == "volume mesh" else "lattice")


def test_an_invalid_pair_starts_nothing(pair, helpers, ui):
    src, tgt = pair
    helpers.select(src)                         # no target
    draw_panel()
    assert ui.timers == [] and prework.tick() is None and prework.current() is None


def test_off_with_the_preference(pair, ui, monkeypatch):
    monkeypatch.setattr(prefs, "preferences",
                        lambda: types.SimpleNamespace(prework=False, cache_dir=""))
    draw_panel()
    assert ui.timers == [] and prework.tick() is None and ui.runs == []


def test_off_in_background_mode(pair, monkeypatch):
    monkeypatch.setattr(prework, "_register_timer", lambda fn, delay: pytest.fail("scheduled"))
    assert bpy.app.background
    draw_panel()
    assert prework.current() is None


def test_the_panel_reads_no_mesh_data_for_it(pair, ui, monkeypatch):
    def refuse(*args):
        raise AssertionError("mesh data read while drawing")

    for name in ("basis_positions", "triangles"):
        monkeypatch.setattr(reading, name, refuse)
    draw_panel()                                # only compares and schedules
    assert len(ui.timers) == 1 and prework.current() is None


def test_unregister_stops_the_work(pair, ui):
    import strain_morph

    work = start_work(pair[0])
    strain_morph.unregister()
    try:
        assert not work.running and work.state == prework.CANCELLED
        assert prework.current() is None
    finally:
        strain_morph.register()


def test_world_space_work_is_what_the_bake_needs(pair, ui):
    src, tgt = pair
    src.strain_morph.resolution = RES
    src.strain_morph.space = 'WORLD'
    src.location = (0.5, -1.0, 2.0)
    src.rotation_euler = (0.3, 0.0, 0.7)
    bpy.context.view_layer.update()
    draw_panel()
    run_timer()
    assert prework.current().state == prework.DONE and len(ui.runs) == 1
    assert prework.current().matches(job.gather(src, tgt, frames=2, space='WORLD',
                                                resolution=RES)) == RES
    assert bpy.ops.strain_morph.bake(frames=3) == {'FINISHED'}
    assert len(ui.runs) == 1
    src.location = (0.0, 0.0, 0.0)      # moved only: the morph is computed at the source's
    bpy.context.view_layer.update()     # centre, so the work is the same and comes from the cache
    draw_panel()
    run_timer()
    assert prework.current().state == prework.DONE and len(ui.runs) == 1
    assert prework.current().matches(job.gather(src, tgt, frames=2, space='WORLD',
                                                resolution=RES)) == RES
    src.rotation_euler = (0.0, 0.0, 0.0)        # turned in the world: another volume mesh
    bpy.context.view_layer.update()
    draw_panel()
    run_timer()
    assert len(ui.runs) == 2


@pytest.mark.parametrize("how", ["operator", "api"])
def test_a_synchronous_bake_waits_for_running_work(pair, ui, how):
    src, tgt = pair
    work = start_work(src)
    if how == "operator":                       # a script's call: execute(), on this thread
        assert bpy.ops.strain_morph.bake(frames=3) == {'FINISHED'}
    else:
        api.bake(src, tgt, frames=3, resolution=RES, progress=lambda f, m: None)
    assert not work.running and work.state == prework.DONE
    assert len(ui.runs) == 1


@pytest.mark.parametrize("target_key", [False, True])
def test_the_fit_is_prepared_too(pair, helpers, ui, target_key):
    src, tgt = pair
    if target_key:
        src.shape_key_add(name="Basis", from_mix=False)
        key = src.shape_key_add(name="Bent", from_mix=False)
        key.data.foreach_set("co", helpers.positions(tgt.data).astype("float32").ravel())
        src.strain_morph.target_key = "Bent"
    src.strain_morph.resolution = RES
    draw_panel()
    run_timer()
    assert len(ui.runs) == 1 and len(ui.fits) == 1
    assert bpy.ops.strain_morph.bake(frames=3) == {'FINISHED'}
    assert len(ui.runs) == 1 and len(ui.fits) == 1      # the bake started with the solve


def test_an_edit_of_the_target_is_fitted_before_the_click(pair, helpers, ui):
    src, tgt = pair
    first = prepared(src)
    helpers.set_positions(tgt.data, helpers.bend(helpers.positions(src.data), 0.5))
    draw_panel()                                # the panel alone sees the same pair
    assert prework.tick() is None and len(ui.fits) == 1
    bpy.context.view_layer.update()             # the scene's update sees the edit
    run_timer()
    assert prework.current() is not first and prework.current().state == prework.DONE
    assert len(ui.runs) == 1 and len(ui.fits) == 2      # the source's stages from the cache
    assert bpy.ops.strain_morph.bake(frames=3) == {'FINISHED'}
    assert len(ui.runs) == 1 and len(ui.fits) == 2      # the bake started with the solve


def test_an_edit_of_the_source_is_prepared_again(pair, helpers, ui):
    src, _ = pair
    prepared(src)
    P = helpers.positions(src.data)
    P[:, 2] *= 1.2
    helpers.set_positions(src.data, P)
    bpy.context.view_layer.update()
    run_timer()
    assert len(ui.runs) == 2 and prework.current().state == prework.DONE
    np.testing.assert_allclose(prework.current().points, P, atol=1e-6)
    assert bpy.ops.strain_morph.bake(frames=3) == {'FINISHED'}
    assert len(ui.runs) == 2 and len(ui.fits) == 2


def test_updates_that_change_nothing_it_read_start_nothing(pair, helpers, ui):
    src, tgt = pair
    work, timers = prepared(src), len(ui.timers)
    src.location.x += 1.0                        # the morph is in the object's own space
    bpy.context.view_layer.update()
    assert len(ui.timers) == timers
    assert bpy.ops.strain_morph.bake(frames=3) == {'FINISHED'}
    for frame in (2, 3):                         # the bake's keys change the evaluated mesh
        bpy.context.scene.frame_set(frame)
    assert len(ui.timers) > timers               # seen, and scheduled to be read again
    run_timer()                                  # read again: the same Basis and target
    assert prework.current() is work and len(ui.runs) == 1 and len(ui.fits) == 1


