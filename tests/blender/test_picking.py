"""Ray to nearest vertex of the hit face (strain_morph/blender/picking.py), and edit-mode order."""


import bmesh
import bpy
import numpy as np
import pytest

from strain_morph.blender import anchor_ops as operators
from strain_morph.blender.picking import nearest_vertex_on_ray
from strain_morph.blender.properties import get_anchors, set_anchors

# a unit quad in the z = 0 plane made of two triangles, plus a second quad at z = -1
CO = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
               [0, 0, -1], [1, 0, -1], [1, 1, -1], [0, 1, -1]], float)
TRIS = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
TRI_POLY = np.array([0, 0, 1, 1])
LOOP_START = np.array([0, 4])
LOOP_TOTAL = np.array([4, 4])
LOOPS = np.array([0, 1, 2, 3, 4, 5, 6, 7])


def cast(origin, direction, polys=True):
    kw = dict(tri_polygon=TRI_POLY, poly_loop_start=LOOP_START, poly_loop_total=LOOP_TOTAL,
              loop_vertex=LOOPS) if polys else {}
    return nearest_vertex_on_ray(origin, direction, CO, TRIS, **kw)


@pytest.mark.parametrize("xy, vertex", [((0.1, 0.2), 0), ((0.8, 0.1), 1), ((0.9, 0.7), 2),
                                         ((0.2, 0.9), 3)])
def test_straight_down_hits_top_quad_nearest_corner(xy, vertex):
    v, point, poly = cast((*xy, 5.0), (0, 0, -1))
    assert (v, poly) == (vertex, 0)
    np.testing.assert_allclose(point, (*xy, 0.0), atol=1e-12)


def test_nearest_vertex_is_taken_over_the_whole_polygon():
    # quad 0-1-2-3 split along the diagonal 0-2; the point lies in triangle (0, 2, 3) but its
    # nearest corner is 1, which only the polygon data reveals
    co = np.array([[0, 0, 0], [1, 0, 0], [3, 1, 0], [0, 1, 0]], float)
    tris = np.array([[0, 1, 2], [0, 2, 3]])
    point = np.array([1.1, 0.45])
    assert point[1] > point[0] / 3                    # above the diagonal: triangle (0, 2, 3)
    d = np.linalg.norm(co[:, :2] - point, axis=1)
    assert np.argmin(d) == 1 and np.argmin(d[[0, 2, 3]]) == 0
    kw = dict(tri_polygon=np.array([0, 0]), poly_loop_start=np.array([0]),
              poly_loop_total=np.array([4]), loop_vertex=np.array([0, 1, 2, 3]))
    v, _, poly = nearest_vertex_on_ray((*point, 1), (0, 0, -1), co, tris, **kw)
    assert (v, poly) == (1, 0)
    v, _, tri = nearest_vertex_on_ray((*point, 1), (0, 0, -1), co, tris)
    assert (v, tri) == (0, 1)                         # triangles alone: the hit triangle's nearest


def test_first_hit_along_the_ray_wins_from_either_side():
    assert cast((0.9, 0.9, 5), (0, 0, -1))[2] == 0          # from above: top quad
    v, point, poly = cast((0.9, 0.9, -5), (0, 0, 1))        # from below: bottom quad first
    assert poly == 1 and v == 6
    np.testing.assert_allclose(point, (0.9, 0.9, -1))


def test_direction_length_does_not_matter_and_behind_origin_misses():
    a = cast((0.3, 0.3, 2), (0, 0, -1))
    b = cast((0.3, 0.3, 2), (0, 0, -1e-3))
    assert a[0] == b[0] and np.allclose(a[1], b[1])
    assert cast((0.3, 0.3, 2), (0, 0, 1)) is None           # both quads are behind the origin
    assert cast((3, 3, 2), (0, 0, -1)) is None               # beside the mesh


def test_oblique_ray():
    origin = np.array([-1.0, 0.8, 1.0])
    target = np.array([0.85, 0.8, 0.0])
    v, point, poly = cast(origin, target - origin)
    assert poly == 0 and v == 2
    np.testing.assert_allclose(point, target, atol=1e-12)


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
