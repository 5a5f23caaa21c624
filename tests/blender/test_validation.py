"""Unsuitable or inconsistent objects: one error report, and the scene exactly as before."""

import bpy
import numpy as np
import pytest

from strain_morph.blender import selection as operators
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
