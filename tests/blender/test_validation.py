"""Unsuitable or inconsistent objects: one error report, and the scene exactly as before."""

import bpy
import numpy as np
import pytest

from strain_morph import api, core
from strain_morph.blender import job, selection as operators
from strain_morph.blender.properties import set_anchors


def _bake_fails(helpers, match, **kw):
    before = helpers.snapshot()
    with pytest.raises(RuntimeError, match=match) as info:
        bpy.ops.strain_morph.bake(**kw)
    assert str(info.value).count("Error:") == 1, str(info.value)
    assert helpers.snapshot() == before
    return str(info.value)


def _with_user_key(obj):
    obj.shape_key_add(name="Basis", from_mix=False)
    obj.shape_key_add(name="Mine", from_mix=False).value = 0.4


def test_target_not_a_mesh(pair, helpers):
    src, _ = pair
    _with_user_key(src)
    empty = bpy.data.objects.new("Empty", None)
    bpy.context.scene.collection.objects.link(empty)
    _bake_fails(helpers, "'Empty' is not a mesh", target="Empty")


def test_source_not_a_mesh(pair, helpers):
    _, tgt = pair
    empty = bpy.data.objects.new("Empty", None)
    bpy.context.scene.collection.objects.link(empty)
    _bake_fails(helpers, "'Empty' is not a mesh", source="Empty", target="Target")


def test_empty_meshes(helpers):
    a = helpers.link("A", bpy.data.meshes.new("A"))
    helpers.link("B", bpy.data.meshes.new("B"))
    helpers.select(a)
    _bake_fails(helpers, "'A' has no vertices", target="B")


def test_no_target(pair, helpers):
    src, _ = pair
    helpers.select(src)
    _bake_fails(helpers, "Select a second mesh")


def test_same_object(pair, helpers):
    _bake_fails(helpers, "same object", target="Source")


def test_unknown_object(pair, helpers):
    _bake_fails(helpers, "no object named 'Nope'", target="Nope")


def test_vertex_count_mismatch(pair, helpers):
    src, _ = pair
    _with_user_key(src)
    other = helpers.link("Other", helpers.bar_mesh("OtherMesh", cuts=3))
    msg = _bake_fails(helpers, "vertices", target="Other")
    assert str(len(src.data.vertices)) in msg and str(len(other.data.vertices)) in msg


def test_face_mismatch_names_the_face(helpers):
    # two grids with the same vertices and face count; face 3 uses other vertices
    verts = [(x, y, 0.0) for y in range(3) for x in range(3)]
    faces = [(0, 1, 4, 3), (1, 2, 5, 4), (3, 4, 7, 6), (4, 5, 8, 7)]
    other = faces[:3] + [(4, 5, 8, 6)]
    ma, mb = bpy.data.meshes.new("GA"), bpy.data.meshes.new("GB")
    ma.from_pydata(verts, [], faces)
    mb.from_pydata(verts, [], other)
    a, b = helpers.link("GA", ma), helpers.link("GB", mb)
    helpers.select(a, b)
    _bake_fails(helpers, "Face 3 uses different vertices")


def test_nan_coordinates(pair, helpers):
    _, tgt = pair
    co = helpers.positions(tgt.data)
    co[5, 1] = np.nan
    helpers.set_positions(tgt.data, co)
    _bake_fails(helpers, "not finite")


def _collinear(src):
    co = np_positions(src)
    line = np.flatnonzero((np.abs(co[:, 0] + 0.5) < 1e-6) & (np.abs(co[:, 1] + 0.5) < 1e-6))
    assert len(line) >= 3
    return tuple(int(i) for i in line[:3])


def np_positions(obj):
    buf = np.empty(len(obj.data.vertices) * 3, np.float32)
    obj.data.vertices.foreach_get("co", buf)
    return buf.reshape(-1, 3)


def test_collinear_anchors(pair, helpers):
    src, _ = pair
    _bake_fails(helpers, "collinear", anchors=_collinear(src))


def test_collinear_anchors_from_the_panel(pair, helpers):
    src, _ = pair
    set_anchors(src.strain_morph, _collinear(src))
    _bake_fails(helpers, "collinear")


@pytest.mark.parametrize("anchors, match", [((0, -1, 3), "all three"),
                                             ((0, 0, 3), "three different"),
                                             ((0, 1, 100000), "only")])
def test_bad_anchors(pair, helpers, anchors, match):
    _bake_fails(helpers, match, anchors=anchors)


def test_edit_mode_refused(pair, helpers):
    bpy.ops.object.mode_set(mode='EDIT')
    assert operators.context_problem(bpy.context) == \
        "'Source' is in Edit Mode; switch to Object Mode to bake"
    with pytest.raises(RuntimeError, match="Object Mode"):
        bpy.ops.strain_morph.bake()
    bpy.ops.object.mode_set(mode='OBJECT')


def test_panel_line_names_the_problem(pair, helpers):
    src, tgt = pair
    assert operators.context_problem(bpy.context) is None
    third = helpers.link("Third", helpers.bar_mesh("ThirdMesh", cuts=1))
    helpers.select(src, tgt, third)
    assert "only the source and one target" in operators.context_problem(bpy.context)
    src.strain_morph_target = third                  # an explicit field wins over selection
    assert "vertices" in operators.context_problem(bpy.context)
    src.strain_morph_target = tgt
    assert operators.context_problem(bpy.context) is None
    assert operators.context_target(bpy.context, src) == tgt


def test_modifiers_that_change_the_topology_are_a_clear_error(pair, helpers):
    _, tgt = pair
    tgt.modifiers.new("Subdivision", 'SUBSURF')
    msg = _bake_fails(helpers, "change its vertex count")
    assert "'Target'" in msg and "Evaluated Target" in msg
    assert job.gather(*pair, frames=2, use_evaluated=False) is not None


@pytest.mark.parametrize("key, match", [("Nope", "no shape key named 'Nope'"),
                                        ("Basis", "is the Basis of 'Source'")])
def test_bad_shape_key_target(pair, helpers, key, match):
    src, _ = pair
    src.shape_key_add(name="Basis", from_mix=False)
    src.shape_key_add(name="Other", from_mix=False)
    _bake_fails(helpers, match, target_key=key)


def test_shape_key_target_of_the_bake_being_replaced(pair, helpers, monkeypatch):
    from strain_morph import core

    monkeypatch.setattr(core, "morph_surface", helpers.fake_morph())
    assert bpy.ops.strain_morph.bake(frames=3, name="Grow") == {'FINISHED'}
    _bake_fails(helpers, "is a key of the bake 'Grow'", name="Grow", target_key="Grow 0003")
    assert bpy.ops.strain_morph.bake(frames=3, name="Regrow", target_key="Grow 0003") == \
        {'FINISHED'}


def test_shape_key_target_without_keys(pair, helpers):
    _bake_fails(helpers, "'Source' has no shape keys", target_key="Smile")


def test_pair_identical_as_seen_is_refused(pair, helpers):
    src, tgt = pair
    tgt.data = src.data.copy()                  # same shape, moved aside
    _bake_fails(helpers, "identical as seen in Local space")
    # the same pair in World space is a rigid move, which is fine
    mod = tgt.modifiers.new("Twist", 'SIMPLE_DEFORM')
    mod.show_viewport = False
    assert job.gather(src, tgt, frames=2, space="WORLD") is not None
    src.shape_key_add(name="Basis", from_mix=False)
    src.shape_key_add(name="Same", from_mix=False)
    helpers.select(src)
    _bake_fails(helpers, "its shape key 'Same' are identical", target_key="Same")


def test_shared_mesh_is_refused_with_the_names(pair, helpers):
    src, tgt = pair
    tgt_mesh = tgt.data
    tgt.data = src.data                          # a linked duplicate (Alt+D)
    msg = _bake_fails(helpers, "share the mesh 'SourceMesh'")
    assert "'Source' and 'Target'" in msg
    assert bpy.ops.strain_morph.make_single_user(object="Target") == {'FINISHED'}
    assert tgt.data != src.data and tgt.data.users == 1
    tgt.data = tgt_mesh
    third = helpers.link("Crowd.001", src.data)  # another object shows the source's mesh
    helpers.link("Crowd.002", src.data)
    helpers.select(src, tgt)
    msg = _bake_fails(helpers, "also used by 'Crowd.001', 'Crowd.002'")
    assert "make 'Source' single-user" in msg
    assert bpy.ops.strain_morph.make_single_user(object="Source") == {'FINISHED'}
    assert third.data != src.data and job.pair_problem(src, tgt) is None


@pytest.mark.parametrize("volume", ["SWELL", "", None])
def test_bad_volume_is_refused_and_changes_nothing(pair, helpers, volume):
    src, tgt = pair
    before = helpers.snapshot()
    with pytest.raises(core.MorphError, match="Volume must be LINEAR or STRAIN, not "):
        api.bake(src, tgt, frames=3, volume=volume)
    with pytest.raises(core.MorphError, match="Volume must be LINEAR or STRAIN"):
        job.gather(src, tgt, frames=3, volume=volume)
    assert helpers.snapshot() == before


def test_volume_case_does_not_matter(pair):
    src, tgt = pair
    inputs = job.gather(src, tgt, frames=3, volume="strain")
    assert inputs.volume == "strain" and inputs.settings["volume"] == "STRAIN"
    assert job.gather(src, tgt, frames=3).volume == "linear"


def test_bad_operator_name_changes_nothing(pair, helpers):
    _bake_fails(helpers, "name", name="")
