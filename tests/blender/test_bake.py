"""Writing solved frames as a named bake: shape keys driven by one slider (blender/bake.py).

These tests feed the writer a known set of frames (the writer's job is to put
exactly those on the timeline and under the slider); the solver itself is
exercised in test_morph_bake.py and test_named_bakes.py.
"""

import math
import tracemalloc

import bpy
import numpy as np
import pytest

from strain_morph import core
from strain_morph.blender import bake, job
from strain_morph.blender.properties import get_anchors


def gather(src, tgt, **kw):
    args = dict(frames=5, frame_start=10, anchors=None, interpolation="LINEAR", rigid="SLERP",
                space="LOCAL", resolution=0)
    args.update(kw)
    return job.gather(src, tgt, **args)


def slider_fcurve(obj, name="Morph"):
    return bake.fcurve_collection(obj).find(bake.slider_path(name))


def test_keys_drivers_slider_and_playback(pair, helpers):
    src, tgt = pair
    inputs = gather(src, tgt)
    result = helpers.known_frames(inputs)
    keys = bake.write_bake(src, inputs, result)
    key = src.data.shape_keys
    assert [k.name for k in keys] == [f"Morph {i:04d}" for i in range(1, 6)]
    assert key.key_blocks[0].name == "Basis" and len(key.key_blocks) == 6
    assert all(k.relative_key == key.reference_key for k in keys)
    # one slider on the object, range 0-1, keyed linearly from frame 10 to frame 14
    assert src["Morph"] == 0.0
    ui = src.id_properties_ui("Morph").as_dict()
    assert (ui["min"], ui["max"], ui["soft_min"], ui["soft_max"]) == (0.0, 1.0, 0.0, 1.0)
    assert ui["description"]
    fc = slider_fcurve(src)
    co = np.empty(4, np.float32)
    fc.keyframe_points.foreach_get("co", co)
    assert co.tolist() == [10.0, 0.0, 14.0, 1.0]
    assert [kp.interpolation for kp in fc.keyframe_points] == ['LINEAR', 'LINEAR']
    # the keys are driven (not keyframed): nothing on the Key's own action
    assert bake.fcurve_collection(key) is None
    frames = result.frames
    for i in range(5):
        got = helpers.evaluated_positions(src, 10 + i)
        np.testing.assert_allclose(got, frames[i], atol=1e-5)
        assert src["Morph"] == pytest.approx(i / 4)
        values = [k.value for k in keys]
        np.testing.assert_allclose(values, [1.0 if j == i else 0.0 for j in range(5)], atol=1e-6)
    # in between, the two neighbours blend linearly
    for i, u in ((0, 0.5), (2, 0.25), (3, 0.75)):
        got = helpers.evaluated_positions(src, 10 + i, subframe=u)
        np.testing.assert_allclose(got, (1 - u) * frames[i] + u * frames[i + 1], atol=1e-5)
    # before the first frame: the source; after the last: the target
    np.testing.assert_allclose(helpers.evaluated_positions(src, 0), frames[0], atol=1e-5)
    np.testing.assert_allclose(helpers.evaluated_positions(src, 40), frames[-1], atol=1e-5)
    np.testing.assert_allclose(frames[-1], helpers.positions(tgt.data), atol=1e-6)


def test_every_driver_is_a_simple_expression_of_the_slider(pair, helpers):
    src, tgt = pair
    for frames in (2, 3, 7):
        inputs = gather(src, tgt, frames=frames, name=f"M{frames}")
        keys = bake.write_bake(src, inputs, helpers.known_frames(inputs))
        helpers.evaluated_positions(src, 11)          # drivers are checked once evaluated
        drivers = {fc.data_path: fc.driver for fc in src.data.shape_keys.animation_data.drivers}
        for kb in keys:
            d = drivers[bake.data_path(kb.name)]
            assert d.type == 'SCRIPTED' and d.is_valid, d.expression
            assert d.is_simple_expression, d.expression
            (var,) = d.variables
            assert (var.type, var.targets[0].id, var.targets[0].data_path) == \
                ('SINGLE_PROP', src, f'["M{frames}"]')


@pytest.mark.parametrize("value", [0.0, 0.37, 1.0, 0.5])
def test_the_slider_shows_the_blend_of_the_two_neighbouring_frames(pair, helpers, value):
    src, tgt = pair
    inputs = gather(src, tgt, frames=5)
    result = helpers.known_frames(inputs)
    bake.write_bake(src, inputs, result)
    slider_fcurve(src).mute = True            # the artist sets the slider by hand
    helpers.evaluated_positions(src, 1)
    src["Morph"] = value
    got = helpers.evaluated_now(src)           # tagged as the property field in the UI does
    x = value * 4                              # position among the 5 frames
    i = min(int(math.floor(x)), 3)
    u = x - i
    expected = (1 - u) * result.frames[i] + u * result.frames[i + 1]
    np.testing.assert_allclose(got, expected, atol=1e-5)
    if value == 0.37:                          # really between frames 1 and 2, not at one
        assert np.abs(got - result.frames[1]).max() > 1e-3
        assert np.abs(got - result.frames[2]).max() > 1e-3


def test_settings_and_record_are_stored_on_the_object(pair, helpers):
    src, tgt = pair
    inputs = gather(src, tgt, frames=4, frame_start=3, anchors=(0, 5, 9),
                    interpolation="LENGTH", rigid="PAPER", volume="STRAIN", space="WORLD",
                    resolution=500)
    assert inputs.volume == "strain" and inputs.solve_kwargs()["volume"] == "strain"
    bake.write_bake(src, inputs, helpers.known_frames(inputs))
    p = src.strain_morph
    assert (get_anchors(p), p.frames, p.frame_start) == ((0, 5, 9), 4, 3)
    assert src.strain_morph_target is None  # the Target field is left to the user
    assert (p.interpolation, p.rigid, p.space, p.resolution) == ("LENGTH", "PAPER", "WORLD", 500)
    assert p.volume == "STRAIN" and "strain volume" in p.bake_info
    (rec,) = p.bakes
    assert rec.name == "Morph" and [k.name for k in rec.keys] == \
        ["Morph 0001", "Morph 0002", "Morph 0003", "Morph 0004"]
    assert (rec.frame_start, rec.frames, rec.target, rec.target_key) == (3, 4, "Target", "")
    assert "4 keys on frames 3-6" in p.bake_info and "'Target'" in p.bake_info
    assert rec.info == p.bake_info
    assert bake.bakes(src) == ["Morph"]


def test_the_volume_mesh_setting_is_stored_and_sent_to_the_engine(pair, helpers):
    src, tgt = pair
    inputs = gather(src, tgt, frames=3, mesher="ftetwild")
    assert inputs.mesher == "ftetwild" and inputs.solve_kwargs()["mesher"] == "ftetwild"
    bake.write_bake(src, inputs, helpers.known_frames(inputs))
    p = src.strain_morph
    assert p.mesher == "FTETWILD" and "fTetWild mesh" in p.bake_info
    plain = gather(src, tgt, frames=3)           # the default: the engine's own, not passed
    assert plain.mesher == core.DEFAULT_MESHER and "mesher" not in plain.solve_kwargs()
    del plain.settings["mesher"]                 # settings recorded before the option existed
    bake.write_bake(src, plain, helpers.known_frames(plain))
    assert p.mesher == "LATTICE" and "fTetWild" not in p.bake_info
    preview = gather(src, tgt, frames=3, mesher="FTETWILD", preview=True)
    assert preview.mesher == core.DEFAULT_MESHER          # a preview is always the lattice
    with pytest.raises(core.MorphError, match="Volume Mesh must be LATTICE or FTETWILD"):
        gather(src, tgt, frames=3, mesher="voxels")


def test_settings_without_a_volume_read_as_linear(pair, helpers):
    src, tgt = pair
    src.strain_morph.volume = "STRAIN"
    inputs = gather(src, tgt, frames=3)
    del inputs.settings["volume"]          # settings recorded before there was a volume option
    bake.write_bake(src, inputs, helpers.known_frames(inputs))
    p = src.strain_morph
    assert p.volume == "LINEAR" and "linear volume" in p.bake_info


def test_the_volume_is_saved_with_the_file_and_older_files_read_as_linear(pair, helpers,
                                                                          tmp_path):
    src, tgt = pair
    inputs = gather(src, tgt, frames=3, volume="strain")
    bake.write_bake(src, inputs, helpers.known_frames(inputs))
    path = str(tmp_path / "baked.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    src = bpy.data.objects["Source"]
    assert src.strain_morph.volume == "STRAIN"
    assert "strain volume" in src.strain_morph.bakes["Morph"].info
    # a file saved before the option existed has no stored value
    del src.strain_morph["volume"]
    older = str(tmp_path / "older.blend")
    bpy.ops.wm.save_as_mainfile(filepath=older)
    bpy.ops.wm.open_mainfile(filepath=older)
    src = bpy.data.objects["Source"]
    assert src.strain_morph.volume == "LINEAR"
    assert not src.strain_morph.is_property_set("volume")


def _user_keys(src, helpers):
    """The artist's own work, plus a key with a name our bake would use (animated)."""
    smile = helpers.artist_setup(src)
    taken = src.shape_key_add(name="Morph 0002", from_mix=False)
    taken.value = 0.3
    taken.keyframe_insert("value", frame=5)
    src.active_shape_key_index = 1
    bpy.context.scene.frame_set(1)
    return smile, taken


def _without_bakes(snap, obj):
    """``snap`` of ``obj`` with everything of its bakes left out: what the user owns."""
    ours = {n for _, names in snap["settings"][obj.name][2] for n in names}
    sliders = {b for b, _ in snap["settings"][obj.name][2]}
    blocks, curves, drivers, _active = snap["keys"][obj.name]
    props, names, obj_curves, _ = snap["object"][obj.name]
    return ([b for b in blocks if b[0] not in ours],
            [c for c in curves if not any(f'"{n}"' in c[0] for n in ours)],
            [d for d in drivers if not any(f'"{n}"' in d[0] for n in ours)],
            [p for p in props if p[0] not in sliders], [n for n in names if n not in sliders],
            [c for c in obj_curves if c[0] not in {f'["{s}"]' for s in sliders}])


def test_user_keys_and_animation_survive_bake_and_rebake(pair, helpers):
    src, tgt = pair
    smile, taken = _user_keys(src, helpers)
    key_action = src.data.shape_keys.animation_data.action
    obj_action = src.animation_data.action
    before = helpers.snapshot()
    inputs = gather(src, tgt, frames=5)
    keys = bake.write_bake(src, inputs, helpers.known_frames(inputs))
    names = [k.name for k in keys]
    assert names[1] == "Morph 0002.001" and "Morph 0002" not in names
    after = helpers.snapshot()
    assert _without_bakes(after, src) == _without_bakes(before, src)
    assert src.data.shape_keys.animation_data.action == key_action
    assert src.animation_data.action == obj_action               # the slider joined the user's
    assert len(bake.fcurve_collection(src)) == 3 + 1
    assert src.active_shape_key_index == 1

    inputs = gather(src, tgt, frames=3, frame_start=50)
    keys2 = bake.write_bake(src, inputs, helpers.known_frames(inputs, seed=1))
    again = helpers.snapshot()
    assert _without_bakes(again, src) == _without_bakes(before, src)
    present = [kb.name for kb in src.data.shape_keys.key_blocks]
    assert present == ["Basis", "Smile", "Morph 0002"] + ["Morph 0001", "Morph 0002.001",
                                                          "Morph 0003"]
    assert [k.name for k in keys2] == present[3:]
    assert len(src.data.shape_keys.animation_data.drivers) == 3
    assert src.active_shape_key_index == 1
    # the user's key and transform still animate as before
    bpy.context.scene.frame_set(20)
    assert src.data.shape_keys.key_blocks["Smile"].value == pytest.approx(0.7)
    bpy.context.scene.frame_set(30)
    assert tuple(src.location) == pytest.approx((0.0, 2.0, 0.0))

    bake.remove_bake(src, "Morph")
    helpers.assert_removed(before)


def test_remove_bake_on_a_clean_object_leaves_no_trace(pair, helpers):
    src, tgt = pair
    before = helpers.snapshot()
    inputs = gather(src, tgt)
    bake.write_bake(src, inputs, helpers.known_frames(inputs))
    assert src.animation_data.action.name == "SourceAction"
    bake.remove_bake(src)
    after = helpers.snapshot()
    # only the Basis stays (the mesh now has shape keys); no slider, action or drivers
    assert [b[0] for b in after["keys"]["Source"][0]] == ["Basis"]
    assert after["object"] == before["object"] and after["actions"] == before["actions"]
    assert src.animation_data is None and src.data.shape_keys.animation_data is None
    assert bake.bakes(src) == []
    with pytest.raises(core.MorphError, match="no bake named 'Morph'"):
        bake.remove_bake(src, "Morph")


def test_a_rebake_resets_a_retimed_slider(pair, helpers):
    src, tgt = pair
    inputs = gather(src, tgt, frames=5)
    bake.write_bake(src, inputs, helpers.known_frames(inputs))
    fc = slider_fcurve(src)
    fc.keyframe_points.insert(30, 0.0)                             # the artist reverses it
    inputs = gather(src, tgt, frames=4, frame_start=2)
    bake.write_bake(src, inputs, helpers.known_frames(inputs))
    fc = slider_fcurve(src)
    co = np.empty(2 * len(fc.keyframe_points), np.float32)
    fc.keyframe_points.foreach_get("co", co)
    assert co.tolist() == [2.0, 0.0, 5.0, 1.0]


def test_the_basis_edited_during_the_solve_is_refused(pair, helpers):
    src, tgt = pair
    src.shape_key_add(name="Basis", from_mix=False)
    inputs = gather(src, tgt)
    result = helpers.known_frames(inputs)
    co = helpers.positions(src.data)
    co[3] += (0.0, 0.0, 0.01)                                         # a sculpt stroke, say
    src.data.shape_keys.reference_key.data.foreach_set("co", co.astype(np.float32).ravel())
    before = helpers.snapshot()
    with pytest.raises(core.MorphError, match="Basis of 'Source' changed"):
        bake.write_bake(src, inputs, result)
    assert helpers.snapshot() == before


@pytest.mark.parametrize("bad, message", [("short", "shape"), ("nan", "frame 4 .*not finite")])
def test_frames_that_do_not_fit_are_refused_before_writing(pair, helpers, bad, message):
    src, tgt = pair
    inputs = gather(src, tgt)
    result = helpers.known_frames(inputs)
    if bad == "short":
        result.frames = [f for f in result.frames[:4]] + [result.frames[4][:-1]]
    else:
        result.frames[3, 7, 1] = np.nan
    before = helpers.snapshot()
    with pytest.raises(core.MorphError, match=message):
        bake.write_bake(src, inputs, result)
    assert helpers.snapshot() == before


@pytest.mark.parametrize("name, message", [
    ("", "Give the bake a name"),
    (" Morph", "space"),
    ("x" * 59, "too long"),
    ("rig_level", "custom property 'rig_level' that is not a Strain Morph bake"),
    ("strain_morph", "a property an add-on keeps on objects"),
])
def test_bad_names_are_refused_and_change_nothing(pair, helpers, name, message):
    src, tgt = pair
    src["rig_level"] = 0.5
    inputs = gather(src, tgt)
    inputs.name = name                   # the writer checks by itself, whoever made the inputs
    before = helpers.snapshot()
    with pytest.raises(core.MorphError, match=message):
        bake.write_bake(src, inputs, helpers.known_frames(inputs))
    assert helpers.snapshot() == before


def test_world_space_frames_are_written_in_object_coordinates(pair, helpers):
    src, tgt = pair
    src.location = (1.0, -2.0, 0.5)
    src.rotation_euler = (0.3, 0.2, 1.1)
    src.scale = (1.0, 2.0, 1.0)
    tgt.rotation_euler = (0.0, 0.0, math.radians(90))
    bpy.context.view_layer.update()
    inputs = gather(src, tgt, space="WORLD")
    result = helpers.known_frames(inputs)
    bake.write_bake(src, inputs, result)
    m = np.array(src.matrix_world)
    for i in (0, 2, 4):
        local = helpers.evaluated_positions(src, 10 + i)
        world = local @ m[:3, :3].T + m[:3, 3]
        np.testing.assert_allclose(world, result.frames[i], atol=1e-4)
    # the last frame is where the target is in the world
    mt = np.array(tgt.matrix_world)
    world_target = helpers.positions(tgt.data) @ mt[:3, :3].T + mt[:3, 3]
    np.testing.assert_allclose(world, world_target, atol=1e-4)


def test_frames_are_converted_one_at_a_time(helpers):
    """No float32 or transformed float64 copy of all frames at once (World space, the costly case)."""
    src = helpers.link("Big", helpers.bar_mesh("Big", cuts=12))
    tgt = helpers.link("Big.target", src.data.copy())
    src.location = (1.0, 2.0, 3.0)
    bpy.context.view_layer.update()
    inputs = gather(src, tgt, frames=24, space="WORLD")
    result = helpers.known_frames(inputs)
    all_frames = result.frames.nbytes                           # float64, as the solver gives
    tracemalloc.start()
    try:
        bake.write_bake(src, inputs, result)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    one_frame = all_frames // len(result.frames)
    assert peak < 6 * one_frame, (peak, one_frame, all_frames)   # a few frames, never all 24


def test_saved_file_keeps_keys_drivers_slider_and_settings(pair, helpers, tmp_path):
    src, tgt = pair
    inputs = gather(src, tgt, frames=4, frame_start=2, anchors=(1, 7, 12), interpolation="LENGTH")
    result = helpers.known_frames(inputs)
    bake.write_bake(src, inputs, result)
    bpy.context.scene.frame_set(3)          # key values are driven: compare at one frame
    before = helpers.snapshot()
    path = str(tmp_path / "baked.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert "Source" not in bpy.data.objects
    bpy.ops.wm.open_mainfile(filepath=path)
    src = bpy.data.objects["Source"]
    bpy.context.scene.frame_set(3)
    assert helpers.snapshot() == before
    p = src.strain_morph
    assert (p.bakes[0].target, get_anchors(p), p.interpolation, p.frames) == \
        ("Target", (1, 7, 12), "LENGTH", 4)
    assert bake.bakes(src) == ["Morph"]
    for i in range(4):
        np.testing.assert_allclose(helpers.evaluated_positions(src, 2 + i), result.frames[i],
                                   atol=1e-5)


def test_nothing_is_written_or_removed_in_edit_mode(pair, helpers):
    src, tgt = pair
    inputs = gather(src, tgt)
    bake.write_bake(src, inputs, helpers.known_frames(inputs))
    bpy.context.view_layer.objects.active = src
    bpy.ops.object.mode_set(mode='EDIT')
    try:
        with pytest.raises(core.MorphError, match="Edit Mode; switch to Object Mode to bake"):
            bake.write_bake(src, inputs, helpers.known_frames(inputs, seed=1))
        with pytest.raises(core.MorphError, match="Edit Mode; switch to Object Mode to remove"):
            bake.remove_bake(src)
    finally:
        bpy.ops.object.mode_set(mode='OBJECT')
    assert bake.bakes(src) == ["Morph"] and len(bake.key_names(src)) == 5


def test_a_bake_leaves_the_target_field_to_the_user(pair, helpers):
    # baking from the selection must not pin the target: the next bake follows the selection
    from strain_morph.blender import operators

    src, tgt = pair
    bake.write_bake(src, gather(src, tgt, frames=3), helpers.known_frames(gather(src, tgt, frames=3)))
    assert src.strain_morph_target is None
    other = helpers.link("Other", helpers.bar_mesh("OtherMesh"))
    helpers.select(src, other)
    assert operators.context_target(bpy.context, src) == other
