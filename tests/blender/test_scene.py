"""The target as the viewport shows it, shape-key targets, and pairs that would do harm."""

import math

import bpy
import numpy as np
import pytest

from strain_morph import core
from strain_morph.blender import bake, job


def _seen(obj):
    depsgraph = bpy.context.evaluated_depsgraph_get()
    mesh = obj.evaluated_get(depsgraph).to_mesh()
    try:
        buf = np.empty(len(mesh.vertices) * 3, np.float32)
        mesh.vertices.foreach_get("co", buf)
    finally:
        obj.evaluated_get(depsgraph).to_mesh_clear()
    return buf.reshape(-1, 3).astype(np.float64)


def _rig(helpers, name="Rig"):
    """An armature of two bones along z, jointed at the origin, in rest pose."""
    arm = helpers.link(name, bpy.data.armatures.new(name))
    helpers.select(arm)
    bpy.ops.object.mode_set(mode='EDIT')
    lower = arm.data.edit_bones.new("Lower")
    lower.head, lower.tail = (0, 0, -1.5), (0, 0, 0)
    upper = arm.data.edit_bones.new("Upper")
    upper.head, upper.tail = (0, 0, 0), (0, 0, 1.5)
    upper.parent = lower
    bpy.ops.object.mode_set(mode='OBJECT')
    return arm


def _skin(helpers, obj, arm):
    co = helpers.positions(obj.data)
    top = [int(i) for i in np.flatnonzero(co[:, 2] > 0)]
    bottom = [int(i) for i in np.flatnonzero(co[:, 2] <= 0)]
    obj.vertex_groups.new(name="Upper").add(top, 1.0, 'REPLACE')
    obj.vertex_groups.new(name="Lower").add(bottom, 1.0, 'REPLACE')
    obj.modifiers.new("Armature", 'ARMATURE').object = arm


@pytest.fixture
def rigged(helpers):
    """A skinned bar and its duplicate (Shift+D: own mesh, own armature) posed differently."""
    rig = _rig(helpers)
    src = helpers.link("Character", helpers.bar_mesh("CharacterMesh"))
    _skin(helpers, src, rig)
    rig2 = helpers.link("Rig.001", rig.data.copy())
    tgt = helpers.link("Character.001", src.data.copy())
    tgt.data.name = "CharacterMesh.001"
    _skin(helpers, tgt, rig2)
    bpy.context.view_layer.update()             # gives the new armature object its pose
    bone = rig2.pose.bones["Upper"]
    bone.rotation_mode = 'XYZ'
    bone.rotation_euler = (math.radians(40), 0.0, 0.0)
    bpy.context.view_layer.update()
    helpers.select(src, tgt)
    return src, tgt


def test_posed_duplicate_bake_ends_exactly_at_the_target_as_seen(rigged, helpers):
    src, tgt = rigged
    seen, raw = _seen(tgt), helpers.positions(tgt.data)
    diag = float(np.linalg.norm(raw.max(0) - raw.min(0)))
    assert np.abs(seen - raw).max() > 0.1 * diag          # the pose moves it a lot
    assert bpy.ops.strain_morph.bake(frames=3, frame_start=1) == {'FINISHED'}
    tol = 1e-5 * diag
    np.testing.assert_allclose(helpers.evaluated_positions(src, 3), seen, atol=tol)
    np.testing.assert_allclose(helpers.evaluated_positions(src, 1), helpers.positions(src.data),
                               atol=tol)


def test_posed_duplicate_moved_aside_in_world_space(rigged, helpers):
    src, tgt = rigged
    rig2 = tgt.modifiers["Armature"].object
    tgt.parent = rig2
    rig2.location = (4.0, 0.0, 1.0)
    rig2.rotation_euler = (0.0, 0.0, math.radians(30))
    bpy.context.view_layer.update()
    m_tgt = np.array(tgt.matrix_world)
    seen_world = _seen(tgt) @ m_tgt[:3, :3].T + m_tgt[:3, 3]
    assert bpy.ops.strain_morph.bake(frames=3, frame_start=1, space="WORLD") == {'FINISHED'}
    m_src = np.array(src.matrix_world)
    end = helpers.evaluated_positions(src, 3) @ m_src[:3, :3].T + m_src[:3, 3]
    diag = float(np.linalg.norm(seen_world.max(0) - seen_world.min(0)))
    np.testing.assert_allclose(end, seen_world, atol=1e-5 * diag)


def test_modifier_on_the_target_is_honoured_and_use_evaluated_off_reads_the_raw_mesh(pair,
                                                                                     helpers):
    src, tgt = pair
    mod = tgt.modifiers.new("Bend", 'SIMPLE_DEFORM')
    mod.deform_method, mod.angle = 'TWIST', math.radians(50)
    tgt.shape_key_add(name="Basis", from_mix=False)
    fat = tgt.shape_key_add(name="Fat", from_mix=False)
    fat.data.foreach_set("co", (helpers.positions(tgt.data) * 1.2).astype(np.float32).ravel())
    fat.value = 0.5
    bpy.context.view_layer.update()
    seen = job.gather(src, tgt, frames=3)
    np.testing.assert_allclose(seen.target, _seen(tgt), atol=1e-6)
    raw = job.gather(src, tgt, frames=3, use_evaluated=False)
    np.testing.assert_allclose(raw.target, helpers.positions(tgt.data), atol=1e-6)
    assert np.abs(seen.target - raw.target).max() > 0.1
    # the source is always morphed from its Basis, whatever its own modifiers do
    src.modifiers.new("Twist", 'SIMPLE_DEFORM')
    np.testing.assert_allclose(job.gather(src, tgt, frames=3).source,
                               helpers.positions(src.data), atol=1e-6)


def test_shape_key_target(pair, helpers, monkeypatch):
    monkeypatch.setattr(core, "morph_surface", helpers.fake_morph())
    src, _ = pair
    src.shape_key_add(name="Basis", from_mix=False)
    smile = src.shape_key_add(name="Smile", from_mix=False)
    shape = helpers.bend(helpers.positions(src.data), math.radians(30))
    smile.data.foreach_set("co", shape.astype(np.float32).ravel())
    smile.value, smile.slider_max = 0.25, 2.0
    before = (helpers.positions(src.data), smile.value, smile.slider_max, smile.relative_key.name)
    src.strain_morph.target_key = "Smile"
    helpers.select(src)                         # no second object needed
    assert bpy.ops.strain_morph.bake(frames=4, frame_start=1, name="Smile Morph") == {'FINISHED'}
    smile = src.data.shape_keys.key_blocks["Smile"]
    assert (smile.value, smile.slider_max, smile.relative_key.name) == before[1:]
    smile.value = 0.0                           # look at the bake alone
    np.testing.assert_allclose(helpers.evaluated_positions(src, 4), shape, atol=1e-5)
    np.testing.assert_allclose(helpers.evaluated_positions(src, 1), before[0], atol=1e-6)
    assert bake.bakes(src) == ["Smile Morph"]


def test_non_uniform_scale_in_local_space_is_a_warning(pair, helpers, monkeypatch, capsys):
    monkeypatch.setattr(core, "morph_surface", helpers.fake_morph())
    src, tgt = pair
    tgt.scale = (1.0, 1.0, 2.5)
    bpy.context.view_layer.update()
    warnings = job.gather(src, tgt, frames=2).warnings
    assert len(warnings) == 1 and "'Target' has a non-uniform scale (1, 1, 2.5)" in warnings[0]
    assert job.gather(src, tgt, frames=2, space="WORLD").warnings == []
    tgt.scale = (2.0, 2.0, 2.0)
    bpy.context.view_layer.update()
    assert job.gather(src, tgt, frames=2).warnings == []


@pytest.mark.parametrize("kw, match", [
    (dict(name=""), "name"),
    (dict(name=" Morph"), "space"),
    (dict(frames=1), "at least 2"),
    (dict(space="SIDEWAYS"), "Space must be"),
])
def test_bad_settings_change_nothing(pair, helpers, kw, match):
    with pytest.raises(core.MorphError, match=match):
        job.gather(*pair, **kw)

