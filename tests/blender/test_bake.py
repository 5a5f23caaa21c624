"""Writing solved frames as shape keys on the timeline (strain_morph/blender/bake.py).

These tests feed the writer a known set of frames (the writer's job is to put
exactly those on the timeline); the solver itself is exercised in
test_morph_bake.py.
"""

import math

import bpy
import numpy as np
import pytest

from strain_morph.blender import bake, job
from strain_morph.core.pipeline import MorphResult
from strain_morph.blender.properties import get_anchors


def known_frames(inputs, seed=0):
    """k distinct frames: the linear blend plus a per-frame random wobble (not a blend)."""
    rng = np.random.default_rng(seed)
    t = inputs.times[:, None, None]
    frames = (1 - t) * inputs.source + t * inputs.target
    wobble = rng.normal(scale=0.05, size=frames.shape)
    wobble[0] = wobble[-1] = 0.0
    return MorphResult(times=inputs.times, frames=frames + wobble, stats=[], warnings=[])


def gather(src, tgt, **kw):
    args = dict(frames=5, frame_start=10, anchors=None, interpolation="LINEAR", rigid="SLERP",
                space="LOCAL", resolution=0)
    args.update(kw)
    return job.gather(src, tgt, **args)


def test_keys_names_values_and_blending(pair, helpers):
    src, tgt = pair
    inputs = gather(src, tgt)
    result = known_frames(inputs)
    keys = bake.write_bake(src, inputs, result)
    key = src.data.shape_keys
    assert [k.name for k in keys] == [f"SM_{i:04d}" for i in range(1, 6)]
    assert key.key_blocks[0].name == "Basis" and len(key.key_blocks) == 6
    assert all(k.relative_key == key.reference_key for k in keys)
    assert len(bake.fcurve_collection(key)) == 5
    frames = result.frames
    # at each baked frame the evaluated mesh is exactly that frame, and only its key is 1
    for i in range(5):
        got = helpers.evaluated_positions(src, 10 + i)
        np.testing.assert_allclose(got, frames[i], atol=1e-5)
        values = [k.value for k in keys]
        assert values == [1.0 if j == i else 0.0 for j in range(5)]
    # in between, the two neighbours blend linearly
    for i, u in ((0, 0.5), (2, 0.25), (3, 0.75)):
        got = helpers.evaluated_positions(src, 10 + i, subframe=u)
        np.testing.assert_allclose(got, (1 - u) * frames[i] + u * frames[i + 1], atol=1e-5)
    # before the first frame: the source; after the last: the target
    np.testing.assert_allclose(helpers.evaluated_positions(src, 0), frames[0], atol=1e-5)
    np.testing.assert_allclose(helpers.evaluated_positions(src, 40), frames[-1], atol=1e-5)
    np.testing.assert_allclose(frames[-1], helpers.positions(tgt.data), atol=1e-6)


def test_settings_are_stored_on_the_object(pair):
    src, tgt = pair
    inputs = gather(src, tgt, frames=4, frame_start=3, anchors=(0, 5, 9),
                    interpolation="LENGTH", rigid="PAPER", space="WORLD", resolution=500)
    bake.write_bake(src, inputs, known_frames(inputs))
    p = src.strain_morph
    assert (p.target, get_anchors(p), p.frames, p.frame_start) == (tgt, (0, 5, 9), 4, 3)
    assert (p.interpolation, p.rigid, p.space, p.resolution) == ("LENGTH", "PAPER", "WORLD", 500)
    assert [k.name for k in p.baked_keys] == ["SM_0001", "SM_0002", "SM_0003", "SM_0004"]
    assert "4 keys on frames 3-6" in p.bake_info and "'Target'" in p.bake_info


def _user_keys(src, helpers):
    """The user's own shape keys with animation, made before any bake."""
    src.shape_key_add(name="Basis", from_mix=False)
    smile = src.shape_key_add(name="Smile", from_mix=False)
    co = helpers.positions(src.data)
    co[:, 0] *= 1.5
    smile.data.foreach_set("co", co.astype(np.float32).ravel())
    taken = src.shape_key_add(name="SM_0002", from_mix=False)     # a name our bake would use
    smile.value = 0.0
    smile.keyframe_insert("value", frame=1)
    smile.value = 0.7
    smile.keyframe_insert("value", frame=20)
    taken.value = 0.3
    taken.keyframe_insert("value", frame=5)
    return smile, taken


def _user_part(snap, obj):
    blocks, curves = snap["keys"][obj.name]
    ours = set(snap["settings"][obj.name][2])
    return ([b for b in blocks if b[0] not in ours],
            [c for c in curves if not any(f'"{n}"' in c[0] for n in ours)])


def test_user_keys_and_animation_survive_bake_and_rebake(pair, helpers):
    src, tgt = pair
    smile, taken = _user_keys(src, helpers)
    action = src.data.shape_keys.animation_data.action
    before = helpers.snapshot()
    inputs = gather(src, tgt, frames=5)
    keys = bake.write_bake(src, inputs, known_frames(inputs))
    names = [k.name for k in keys]
    assert names[1] == "SM_0002.001" and "SM_0002" not in names
    after = helpers.snapshot()
    assert _user_part(after, src) == _user_part(before, src)
    assert src.data.shape_keys.animation_data.action == action      # our curves joined theirs
    assert len(bake.fcurve_collection(src.data.shape_keys)) == 2 + 5

    inputs = gather(src, tgt, frames=3, frame_start=50)
    keys2 = bake.write_bake(src, inputs, known_frames(inputs, seed=1))
    again = helpers.snapshot()
    assert _user_part(again, src) == _user_part(before, src)
    present = [kb.name for kb in src.data.shape_keys.key_blocks]
    assert present == ["Basis", "Smile", "SM_0002"] + [k.name for k in keys2]
    assert len(bake.fcurve_collection(src.data.shape_keys)) == 2 + 3
    assert not any(n in present for n in names if n not in [k.name for k in keys2])
    # the user's key still animates as before
    bpy.context.scene.frame_set(20)
    assert src.data.shape_keys.key_blocks["Smile"].value == pytest.approx(0.7)


def test_remove_bake_removes_only_ours(pair, helpers):
    src, tgt = pair
    _user_keys(src, helpers)
    before = helpers.snapshot()
    inputs = gather(src, tgt)
    bake.write_bake(src, inputs, known_frames(inputs))
    bake.remove_bake(src)
    assert helpers.snapshot()["keys"] == before["keys"]


def test_world_space_frames_are_written_in_object_coordinates(pair, helpers):
    src, tgt = pair
    src.location = (1.0, -2.0, 0.5)
    src.rotation_euler = (0.3, 0.2, 1.1)
    src.scale = (1.0, 2.0, 1.0)
    tgt.rotation_euler = (0.0, 0.0, math.radians(90))
    bpy.context.view_layer.update()
    inputs = gather(src, tgt, space="WORLD")
    result = known_frames(inputs)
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


def test_saved_file_keeps_keys_animation_and_settings(pair, helpers, tmp_path):
    src, tgt = pair
    inputs = gather(src, tgt, frames=4, frame_start=2, anchors=(1, 7, 12), interpolation="LENGTH")
    result = known_frames(inputs)
    bake.write_bake(src, inputs, result)
    bpy.context.scene.frame_set(3)          # key values are animated: compare at one frame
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
    assert (p.target.name, get_anchors(p), p.interpolation, p.frames) == \
        ("Target", (1, 7, 12), "LENGTH", 4)
    for i in range(4):
        np.testing.assert_allclose(helpers.evaluated_positions(src, 2 + i), result.frames[i],
                                   atol=1e-5)
