"""The Pick operator's mesh arrays and the click order of Reference Points from Selection
(blender/anchor_ops.py)."""

import bmesh
import bpy
import numpy as np
import pytest

from strain_morph.blender import anchor_ops as operators
from strain_morph.picking import nearest_vertex_on_ray
from strain_morph.blender.properties import get_anchors, set_anchors


def test_pick_arrays_follow_modifiers(helpers):
    """The ray is cast against the mesh as the user sees it: here a displacing modifier."""
    obj = helpers.link("Plane", helpers.bar_mesh("PlaneMesh", cuts=1, size=(2, 2, 2)))
    helpers.select(obj)
    mod = obj.modifiers.new("Move", 'DISPLACE')
    mod.direction = 'Z'
    mod.strength = 10.0          # displaces every vertex by +10 in z (texture-less = 1.0)
    mod.mid_level = 0.0
    arrays, matrix, exact = operators.pick_arrays(bpy.context, obj)
    assert exact
    co = arrays["co"]
    np.testing.assert_allclose(co[:, 2], helpers.positions(obj.data)[:, 2] + 10.0, atol=1e-5)
    # straight down onto the displaced top (z = 11): hits; at the undisplaced height: nothing
    hit = nearest_vertex_on_ray((0.9, 0.9, 50), (0, 0, -1), **arrays)
    assert hit is not None and hit[1][2] == pytest.approx(11.0, abs=1e-5)
    assert np.allclose(co[hit[0]][:2], (1.0, 1.0))
    assert nearest_vertex_on_ray((0.9, 0.9, 5), (0, 0, -1), **arrays) is None


def test_pick_arrays_fall_back_when_modifiers_change_vertex_count(helpers):
    obj = helpers.link("Cube", helpers.bar_mesh("CubeMesh", cuts=0, size=(2, 2, 2)))
    obj.modifiers.new("Subsurf", 'SUBSURF')
    arrays, _matrix, exact = operators.pick_arrays(bpy.context, obj)
    assert not exact and len(arrays["co"]) == len(obj.data.vertices) == 8


# --- From selection (edit mode, click order) -------------------------------

def _edit_select(obj, order, history=True):
    bpy.ops.object.mode_set(mode='EDIT')
    bm = bmesh.from_edit_mesh(obj.data)
    bm.verts.ensure_lookup_table()
    for v in bm.verts:
        v.select_set(False)
    bm.select_history.clear()
    for i in order:
        bm.verts[i].select_set(True)
        if history:
            bm.select_history.add(bm.verts[i])
    bm.select_flush(True)
    bmesh.update_edit_mesh(obj.data)


def test_from_selection_uses_click_order(helpers):
    obj = helpers.link("Bar", helpers.bar_mesh("BarMesh"))
    helpers.select(obj)
    _edit_select(obj, [17, 3, 40])
    assert bpy.ops.strain_morph.anchors_from_selection() == {'FINISHED'}
    assert get_anchors(obj.strain_morph) == (17, 3, 40)
    _edit_select(obj, [40, 17, 3])
    bpy.ops.strain_morph.anchors_from_selection()
    assert get_anchors(obj.strain_morph) == (40, 17, 3)
    bpy.ops.object.mode_set(mode='OBJECT')


@pytest.mark.parametrize("order, history, message", [
    ([1, 2], True, "exactly three"),
    ([1, 2, 3, 4], True, "exactly three"),
    ([5, 6, 7], False, "click order"),
])
def test_from_selection_refuses_unclear_selections(helpers, order, history, message):
    obj = helpers.link("Bar", helpers.bar_mesh("BarMesh"))
    helpers.select(obj)
    set_anchors(obj.strain_morph, (0, 1, 2))
    _edit_select(obj, order, history)
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.strain_morph.anchors_from_selection()
    assert get_anchors(obj.strain_morph) == (0, 1, 2)
    bpy.ops.object.mode_set(mode='OBJECT')


def test_from_selection_needs_edit_mode(helpers):
    obj = helpers.link("Bar", helpers.bar_mesh("BarMesh"))
    helpers.select(obj)
    assert not bpy.ops.strain_morph.anchors_from_selection.poll()
