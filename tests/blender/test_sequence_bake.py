"""A bake through several keys (blender/sequence.py): operator, API, slider, panel, errors."""

import math
import types

import bpy
import numpy as np
import pytest

from strain_morph import api, core
from strain_morph.blender import sequence
from test_ui import FakeLayout, draw_panel, operators_drawn

RES = 8  # a coarse solver mesh keeps the real solve quick


@pytest.fixture
def keyed(pair, helpers):
    """The pair, plus a shape key 'Half' of the source bent half as far as the target."""
    src, tgt = pair
    src.shape_key_add(name="Basis", from_mix=False)
    half = src.shape_key_add(name="Half", from_mix=False)
    co = helpers.bend(helpers.positions(src.data), math.radians(30))
    half.data.foreach_set("co", co.astype(np.float32).ravel())
    half.value = 0.0
    src.data.update()
    return src, tgt, co


@pytest.fixture
def recorder(monkeypatch):
    """Wrap the real core.morph_sequence and keep what it returned."""
    real = core.morph_sequence
    results = []

    def morph(*args, **kwargs):
        r = real(*args, **kwargs)
        results.append((args, kwargs, r))
        return r

    monkeypatch.setattr(core, "morph_sequence", morph)
    return results


def _tol(co):
    return 1e-6 * float(np.linalg.norm(co.max(0) - co.min(0))) + 1e-6  # float32 shape keys


def test_operator_bakes_one_morph_through_a_shape_key_and_an_object(keyed, helpers, recorder):
    src, tgt, half = keyed
    result = bpy.ops.strain_morph.bake_sequence(
        targets=[{"name": "Half", "frame": 5}, {"name": "Target", "frame": 15}],
        frame_start=1, overshoot=1.2, resolution=RES)
    assert result == {'FINISHED'}
    (args, kwargs, r), = recorder
    keys, _faces, key_times, times = args
    assert list(key_times) == [1.0, 5.0, 15.0] and list(times) == list(range(1, 18))
    assert kwargs["tangents"] == "smooth" and kwargs["resolution"] == RES
    names = [kb.name for kb in src.data.shape_keys.key_blocks]
    assert names == ["Basis", "Half"] + [f"Morph {i:04d}" for i in range(1, 18)]
    source, target = helpers.positions(src.data), helpers.positions(tgt.data)
    tol = _tol(source)
    # every frame is the solved one, the keys' frames are the keys
    for i, frame in enumerate(range(1, 18)):
        np.testing.assert_allclose(helpers.evaluated_positions(src, frame), r.frames[i], atol=tol)
    np.testing.assert_allclose(helpers.evaluated_positions(src, 1), source, atol=tol)
    np.testing.assert_allclose(helpers.evaluated_positions(src, 5), half, atol=tol)
    np.testing.assert_allclose(helpers.evaluated_positions(src, 15), target, atol=tol)
    # the slider runs 0 .. K - 1 over the keys, and on past the last key with the overshoot
    for frame, value in ((1, 0.0), (3, 0.5), (5, 1.0), (10, 1.5), (15, 2.0), (17, 2.2)):
        bpy.context.scene.frame_set(frame)
        assert src["Morph"] == pytest.approx(value, abs=1e-6), frame
    ui = src.id_properties_ui("Morph").as_dict()
    assert ui["min"] == 0.0 and ui["max"] == pytest.approx(2.2)
    # past the last key the shape moves on (it is not held at the target)
    assert np.abs(r.frames[-1] - target).max() > 100 * tol
    # the user's key is untouched; the bake's record and summary name the keys
    co = np.empty(len(source) * 3, np.float32)
    src.data.shape_keys.key_blocks["Half"].data.foreach_get("co", co)
    np.testing.assert_array_equal(co, half.astype(np.float32).ravel())
    assert "key 'Half', 'Target'" in src.strain_morph.bakes["Morph"].info
    assert src.strain_morph.frames == 30          # the pair's settings stay the pair's


def test_slider_between_baked_frames_blends_its_two_neighbours(keyed, helpers, recorder):
    src, tgt, _ = keyed
    keys = api.bake(src, targets=["Half", tgt], key_frames=[4, 10], frame_start=2,
                    resolution=RES, name="Curl", tangents="MONOTONE")
    assert recorder[0][1]["tangents"] == "monotone"
    assert [k.name for k in keys] == [f"Curl {i:04d}" for i in range(1, 10)]
    frames = [helpers.positions(src.data)]
    for kb in keys:
        co = np.empty(len(frames[0]) * 3, np.float32)
        kb.data.foreach_get("co", co)
        frames.append(co.reshape(-1, 3).astype(np.float64))
    values = sequence.slider_values([2, 4, 10], range(2, 11))
    np.testing.assert_allclose(values, [0.0, 0.5, 1.0] + [1 + k / 6 for k in range(1, 7)],
                               rtol=0, atol=1e-12)
    bpy.context.scene.frame_set(1)
    tol = _tol(frames[0])
    for a, b in ((0, 1), (2, 3), (5, 6)):
        src["Curl"] = 0.5 * (values[a] + values[b])
        src.data.update()
        got = helpers.positions(src.evaluated_get(bpy.context.evaluated_depsgraph_get()).data)
        np.testing.assert_allclose(got, 0.5 * (frames[1 + a] + frames[1 + b]), atol=tol)
    api.remove_bake(src, "Curl")
    assert [kb.name for kb in src.data.shape_keys.key_blocks] == ["Basis", "Half"]
    assert "Curl" not in src.keys()


@pytest.mark.parametrize("kwargs,message", [
    (dict(targets=[], key_frames=[]), "at least one key"),
    (dict(targets=["Half", "Target"], key_frames=[10, 5]), "not after key 1"),
    (dict(targets=["Half"], key_frames=[1]), "not after the start frame"),
    (dict(targets=["Half", "Target"], key_frames=[5]), "one frame per key"),
    (dict(targets=["Half"], key_frames=[5], overshoot=0.5), "overshoot must be at least 1"),
    (dict(targets=["Nope"], key_frames=[5]), "Key 1"),
    (dict(targets=["Half"], key_frames=[5], target_key="Half"), "not both"),
    (dict(targets=["Half"], key_frames=[5], tangents="CUBIC"), "Through Keys"),
])
def test_bad_sequences_are_refused_and_change_nothing(keyed, helpers, kwargs, message):
    src, tgt, _ = keyed
    kwargs = dict(kwargs)
    kwargs["targets"] = [tgt if t == "Target" else t for t in kwargs["targets"]]
    before = helpers.snapshot()
    with pytest.raises(core.MorphError, match=message):
        api.bake(src, frame_start=1, resolution=RES, **kwargs)
    assert helpers.snapshot() == before


def test_operator_reports_a_bad_key_and_changes_nothing(keyed, helpers):
    src, tgt, _ = keyed
    before = helpers.snapshot()
    with pytest.raises(RuntimeError, match="nor an object named 'Gone'"):
        bpy.ops.strain_morph.bake_sequence(targets=[{"name": "Gone", "frame": 9}])
    assert helpers.snapshot() == before


def test_panel_lists_the_keys_and_its_bake_button_bakes_through_them(keyed):
    src, tgt, _ = keyed
    props = src.strain_morph
    assert operators_drawn(draw_panel(), "strain_morph.bake_sequence") == []
    assert bpy.ops.strain_morph.sequence_add() == {'FINISHED'}
    assert bpy.ops.strain_morph.sequence_add() == {'FINISHED'}
    assert [k.frame for k in props.sequence_keys] == [30, 59]  # one pair's frames apart
    props.sequence_keys[0].target_key = "Half"
    props.sequence_keys[1].target = "Target"
    props.use_sequence = True
    log = draw_panel()
    assert len(operators_drawn(log, "strain_morph.bake_sequence")) == 1
    assert operators_drawn(log, "strain_morph.bake") == []
    fake = types.SimpleNamespace(layout=FakeLayout(log := []))
    sequence.STRAINMORPH_PT_sequence.draw(fake, bpy.context)
    drawn = [e[1] for e in log if e[0] in ("prop", "prop_search")]
    assert drawn.count("frame") == 2 and "target_key" in drawn and "target" in drawn
    assert "overshoot" in drawn and "tangents" in drawn
    assert len(operators_drawn(log, "strain_morph.sequence_remove")) == 2
    # the list is what the operator bakes when it is given no keys
    props.sequence_keys[0].frame, props.sequence_keys[1].frame = 3, 6
    props.resolution = RES
    assert bpy.ops.strain_morph.bake_sequence() == {'FINISHED'}
    assert len(api.baked_keys(src)) == 6
    assert bpy.ops.strain_morph.sequence_remove(index=0) == {'FINISHED'}
    assert [k.target for k in props.sequence_keys] == ["Target"]


def test_the_volume_option_is_passed_to_the_solver_and_stored(keyed, monkeypatch):
    src, tgt, _ = keyed
    calls = []

    def blend(keys, faces, key_times, times, **kwargs):
        calls.append(kwargs)
        keys = np.asarray(keys)
        frames = [keys[min(int(np.searchsorted(key_times, t, side="right")) - 1, len(keys) - 1)]
                  for t in times]
        return core.pipeline.MorphResult(times=np.asarray(times, float), frames=np.array(frames),
                                         stats=[{} for _ in times], warnings=[],
                                         anchors=(0, 1, 2))

    monkeypatch.setattr(core, "morph_sequence", blend)
    inputs = sequence.gather_sequence(src, ["Half", tgt], [5, 9], frame_start=1, volume="STRAIN")
    assert inputs.volume == "strain" and inputs.settings["volume"] == "STRAIN"
    api.bake(src, targets=["Half", tgt], key_frames=[3, 5], frame_start=1, volume="strain")
    assert calls[-1]["volume"] == "strain" and src.strain_morph.volume == "STRAIN"
    assert "strain volume" in src.strain_morph.bakes["Morph"].info
    # the operator falls back to the panel's setting, and its own argument wins
    assert bpy.ops.strain_morph.bake_sequence(
        targets=[{"name": "Half", "frame": 3}, {"name": "Target", "frame": 5}]) == {'FINISHED'}
    assert calls[-1]["volume"] == "strain"
    assert bpy.ops.strain_morph.bake_sequence(
        targets=[{"name": "Half", "frame": 3}, {"name": "Target", "frame": 5}],
        volume="LINEAR") == {'FINISHED'}
    assert calls[-1]["volume"] == "linear" and src.strain_morph.volume == "LINEAR"
    with pytest.raises(core.MorphError, match="Volume must be LINEAR or STRAIN"):
        api.bake(src, targets=["Half"], key_frames=[3], frame_start=1, volume="swell")
    # the volume mesh too, through the API and the panel
    api.bake(src, targets=["Half", tgt], key_frames=[3, 5], frame_start=1, mesher="ftetwild")
    assert calls[-1]["mesher"] == "ftetwild" and src.strain_morph.mesher == "FTETWILD"
    assert bpy.ops.strain_morph.bake_sequence(
        targets=[{"name": "Half", "frame": 3}, {"name": "Target", "frame": 5}]) == {'FINISHED'}
    assert calls[-1]["mesher"] == "ftetwild"
    api.bake(src, targets=["Half", tgt], key_frames=[3, 5], frame_start=1)
    assert "mesher" not in calls[-1] and src.strain_morph.mesher == "LATTICE"


def test_a_sequence_solved_in_the_worker_bakes_and_cancelled_changes_nothing(keyed, helpers,
                                                                              monkeypatch):
    from strain_morph.blender import job

    src, tgt, half = keyed
    fake = helpers.fake_morph(delay=0.02)

    def through(keys, faces, key_times, times, *, tangents="smooth", cache_dir=None, **kwargs):
        # piecewise linear blend of the keys, with the fake's progress, cancel and thread
        keys = np.asarray(keys)
        frames = []
        for t in times:
            k = min(int(np.searchsorted(key_times, t, side="right")) - 1, len(keys) - 2)
            u = (t - key_times[k]) / (key_times[k + 1] - key_times[k])
            frames.append(fake(keys[k], keys[k + 1], faces, [u], **kwargs).frames[0])
        return core.pipeline.MorphResult(times=np.asarray(times, float), frames=np.array(frames),
                                         stats=[{} for _ in times], warnings=[],
                                         anchors=(0, 1, 2))

    monkeypatch.setattr(core, "morph_sequence", through)
    before = helpers.snapshot()
    inputs = sequence.gather_sequence(src, ["Half", tgt], [5, 9], frame_start=1, resolution=RES)
    j = job.start(inputs)
    helpers.drive(j, until=lambda j: "frame" in j.message)
    j.cancel()
    helpers.drive(j)
    assert j.poll() == job.CANCELLED
    assert job.finish(j, lambda *a: None) == ({'CANCELLED'}, [])
    assert helpers.snapshot() == before
    assert any(c["thread"] == "strain-morph-solve" for c in fake.calls)

    j = job.start(sequence.gather_sequence(src, ["Half", tgt], [5, 9], frame_start=1,
                                           resolution=RES))
    helpers.drive(j)
    result, keys = job.finish(j, lambda *a: None)
    assert result == {'FINISHED'} and len(keys) == 9
    tol = _tol(half)
    np.testing.assert_allclose(helpers.evaluated_positions(src, 5), half, atol=tol)
    np.testing.assert_allclose(helpers.evaluated_positions(src, 9), helpers.positions(tgt.data),
                               atol=tol)
