"""The interactive pieces, driven without a window: pick operator events, panel drawing, markers.

Background Blender has a screen with a real 3D View region (size and view matrices), so
mouse positions are projected exactly as in the UI; only the event loop is missing, so
the operator's methods are called with stand-in events.
"""

import math
import types

import bpy
import numpy as np
import pytest
from bpy_extras import view3d_utils
from mathutils import Vector

from strain_morph.blender import anchor_ops, draw, job, panel, selection
from strain_morph.blender.properties import get_anchors, set_anchors


def view3d():
    area = next(a for a in bpy.context.screen.areas if a.type == 'VIEW_3D')
    region = next(r for r in area.regions if r.type == 'WINDOW')
    return area, region


class Event:
    """A stand-in event at region pixel (x, y) of ``region`` (window pixels are what count)."""

    def __init__(self, type, value='PRESS', x=0, y=0, region=None):
        self.type, self.value = type, value
        self.mouse_region_x, self.mouse_region_y = int(round(x)), int(round(y))
        ox, oy = (region.x, region.y) if region is not None else (0, 0)
        self.mouse_x, self.mouse_y = self.mouse_region_x + ox, self.mouse_region_y + oy


def make_picker(context, first=0, single=False):
    """The pick operator's methods bound to a stand-in instance."""
    cls = anchor_ops.STRAINMORPH_OT_pick_anchors
    op = types.SimpleNamespace(first=first, single=single, reports=[])
    op.report = lambda kind, msg: op.reports.append((kind, msg))
    for name in ("begin", "modal", "cancel", "_pick", "_header", "_finish"):
        setattr(op, name, getattr(cls, name).__get__(op))
    op.begin(context)
    return op


@pytest.fixture
def picking_scene(helpers):
    obj = helpers.link("Bar", helpers.bar_mesh("BarMesh", cuts=2, size=(1.0, 1.0, 1.0)))
    obj.location = (0.3, -0.2, 0.1)
    obj.rotation_euler = (0.0, 0.0, math.radians(20))
    helpers.select(obj)
    area, region = view3d()
    rv3d = area.spaces.active.region_3d
    rv3d.view_location = obj.location
    rv3d.view_distance = 6.0
    bpy.context.view_layer.update()
    return obj, area, region, rv3d


def _screen(region, rv3d, obj, i):
    return view3d_utils.location_3d_to_region_2d(region, rv3d,
                                                 obj.matrix_world @ obj.data.vertices[i].co)


def _front_vertices(obj, rv3d, k=3):
    """The k vertices nearest the viewer (visible on this convex box), far apart from each other."""
    eye = rv3d.view_matrix.inverted().translation
    co = np.array([tuple(obj.matrix_world @ v.co) for v in obj.data.vertices])
    order = np.argsort(np.linalg.norm(co - np.array(eye), axis=1))
    picked = [int(order[0])]
    for i in order[1:]:
        if all(np.linalg.norm(co[i] - co[j]) > 0.3 for j in picked):
            picked.append(int(i))
        if len(picked) == k:
            break
    return picked


def test_clicks_set_a_b_c_in_turn(picking_scene):
    obj, area, region, rv3d = picking_scene
    targets = _front_vertices(obj, rv3d)
    with bpy.context.temp_override(area=area, region=region):
        ctx = bpy.context
        op = make_picker(ctx)
        for n, v in enumerate(targets):
            xy = _screen(region, rv3d, obj, v)
            # click a little off the vertex: still snaps to it (nearest vertex of the hit face)
            result = op.modal(ctx, Event('LEFTMOUSE', x=xy.x + 1, y=xy.y - 1, region=region))
            assert result == ({'FINISHED'} if n == 2 else {'RUNNING_MODAL'})
        assert get_anchors(obj.strain_morph) == tuple(targets)


def test_picking_works_when_started_from_the_sidebar(picking_scene):
    """The Pick button is in the sidebar: the click lands in the viewport's main region."""
    obj, area, region, rv3d = picking_scene
    sidebar = next(r for r in area.regions if r.type == 'UI')
    v = _front_vertices(obj, rv3d, 1)[0]
    xy = _screen(region, rv3d, obj, v)
    with bpy.context.temp_override(area=area, region=sidebar):
        ctx = bpy.context
        op = make_picker(ctx, single=True)
        # a click outside every 3D viewport (here: left of the screen) is not ours to take,
        # nor one on the toolbar that overlaps the viewport's main region
        assert op.modal(ctx, Event('LEFTMOUSE', x=-5000, y=-5000)) == {'PASS_THROUGH'}
        tools = next(r for r in area.regions if r.type == 'TOOLS')
        assert tools.width > 1 and tools.x < region.x + region.width
        at_tools = Event('LEFTMOUSE', x=tools.width // 2, y=tools.height // 2, region=tools)
        assert op.modal(ctx, at_tools) == {'PASS_THROUGH'}
        assert op.modal(ctx, Event('LEFTMOUSE', x=xy.x, y=xy.y, region=region)) == {'FINISHED'}
    assert get_anchors(obj.strain_morph)[0] == v


def test_navigation_passes_through_and_misses_change_nothing(picking_scene):
    obj, area, region, rv3d = picking_scene
    with bpy.context.temp_override(area=area, region=region):
        ctx = bpy.context
        op = make_picker(ctx)
        for kind in ('MIDDLEMOUSE', 'WHEELUPMOUSE', 'WHEELDOWNMOUSE', 'MOUSEMOVE'):
            assert op.modal(ctx, Event(kind)) == {'PASS_THROUGH'}
        corner = dict(x=region.width - 10, y=10, region=region)        # empty, no toolbar there
        assert op.modal(ctx, Event('LEFTMOUSE', **corner)) == {'RUNNING_MODAL'}
        assert get_anchors(obj.strain_morph) == (-1, -1, -1)
        assert op.reports and "Missed" in op.reports[-1][1]


@pytest.mark.parametrize("key", ['ESC', 'RIGHTMOUSE'])
def test_cancel_keeps_the_previous_points(picking_scene, key):
    obj, area, region, rv3d = picking_scene
    set_anchors(obj.strain_morph, (1, 2, 3))
    v = _front_vertices(obj, rv3d, 1)[0]
    with bpy.context.temp_override(area=area, region=region):
        ctx = bpy.context
        op = make_picker(ctx)
        xy = _screen(region, rv3d, obj, v)
        assert op.modal(ctx, Event('LEFTMOUSE', x=xy.x, y=xy.y, region=region)) == {'RUNNING_MODAL'}
        assert get_anchors(obj.strain_morph) == (v, 2, 3)
        assert op.modal(ctx, Event(key)) == {'CANCELLED'}
    assert get_anchors(obj.strain_morph) == (1, 2, 3)


def test_single_point_pick(picking_scene):
    obj, area, region, rv3d = picking_scene
    set_anchors(obj.strain_morph, (1, 2, 3))
    v = _front_vertices(obj, rv3d, 1)[0]
    with bpy.context.temp_override(area=area, region=region):
        ctx = bpy.context
        op = make_picker(ctx, first=2, single=True)
        xy = _screen(region, rv3d, obj, v)
        assert op.modal(ctx, Event('LEFTMOUSE', x=xy.x, y=xy.y, region=region)) == {'FINISHED'}
    assert get_anchors(obj.strain_morph) == (1, 2, v)


def test_pick_poll_needs_a_3d_view(picking_scene):
    assert not bpy.ops.strain_morph.pick_anchors.poll()     # no area in a script context
    area, region = view3d()
    with bpy.context.temp_override(area=area, region=region):
        assert bpy.ops.strain_morph.pick_anchors.poll()


# --- markers -----------------------------------------------------------------------

def test_markers_follow_the_mesh_as_seen(helpers):
    obj = helpers.link("Bar", helpers.bar_mesh("BarMesh"))
    obj.location = (1, 2, 3)
    bpy.context.view_layer.update()
    set_anchors(obj.strain_morph, (0, 5, -1))
    pts = draw.marker_points(obj)
    assert [label for label, _ in pts] == ["A", "B"]
    assert (pts[0][1] - (obj.data.vertices[0].co + Vector((1, 2, 3)))).length < 1e-6
    obj.shape_key_add(name="Basis", from_mix=False)
    up = obj.shape_key_add(name="Up", from_mix=False)
    co = helpers.positions(obj.data)
    co[:, 2] += 1.0
    up.data.foreach_set("co", co.astype(np.float32).ravel())
    up.value = 1.0
    bpy.context.view_layer.update()
    seen = draw.marker_points(obj, bpy.context.evaluated_depsgraph_get())
    assert abs((seen[0][1] - pts[0][1]).z - 1.0) < 1e-5


def test_markers_only_while_the_sidebar_is_open():
    area, _ = view3d()
    area.spaces.active.show_region_ui = False
    assert not draw.panel_open(area)
    area.spaces.active.show_region_ui = True
    assert draw.panel_open(area)


# --- panel drawing ------------------------------------------------------------------

class FakeLayout:
    """Records what a panel draws (labels, props, operators with their settings) into one list."""

    def __init__(self, log):
        self.log = log

    def __getattr__(self, name):
        if name in ("row", "column", "box", "split", "column_flow", "grid_flow"):
            return lambda *a, **k: FakeLayout(self.log)
        if name == "operator":
            def operator(idname, **k):
                op = types.SimpleNamespace()
                self.log.append(("operator", idname, k.get("text"), op))
                return op
            return operator
        if name in ("label", "prop", "progress", "prop_search"):
            return lambda *a, **k: self.log.append(
                (name, a[1] if name in ("prop", "prop_search") else None, k.get("text")))
        if name == "separator":
            return lambda *a, **k: None
        raise AttributeError(name)

    def __setattr__(self, name, value):
        object.__setattr__(self, name, value)


PANELS = (panel.STRAINMORPH_PT_main, panel.STRAINMORPH_PT_reference_points,
          panel.STRAINMORPH_PT_settings)


def draw_panel():
    log = []
    fake = types.SimpleNamespace(layout=FakeLayout(log))
    for cls in PANELS:
        if cls is PANELS[0] or cls.poll(bpy.context):
            cls.draw(fake, bpy.context)
    return log


def labels(log):
    return [e[2] for e in log if e[0] == "label"]


def operators_drawn(log, idname):
    return [e[3] for e in log if e[0] == "operator" and e[1] == idname]


def test_panel_shows_pair_settings_and_bake(pair):
    bpy.context.scene.frame_start = 5
    log = draw_panel()
    props = [e[1] for e in log if e[0] == "prop"]
    for name in ("strain_morph_source", "strain_morph_target", "name", "anchor_a", "anchor_b",
                 "anchor_c", "frames", "interpolation", "rigid", "volume", "space", "resolution",
                 "use_evaluated"):
        assert name in props
    ops = [e[1] for e in log if e[0] == "operator"]
    assert "strain_morph.bake" in ops and ops.count("strain_morph.pick_anchors") == 4
    assert "strain_morph.anchors_from_selection" in ops and "strain_morph.anchors_auto" in ops
    assert "Selected: Target" in labels(log)
    # the start is the scene's until set; the end frame is shown
    assert "Start Frame: 5 (the scene's)" in labels(log) and "End Frame: 34" in labels(log)
    pair[0].strain_morph.frame_start = 2
    log = draw_panel()
    assert "frame_start" in [e[1] for e in log if e[0] == "prop"]
    assert "End Frame: 31" in labels(log)


def test_advanced_settings_are_closed_sub_panels():
    for cls in PANELS[1:]:
        assert cls.bl_parent_id == "STRAINMORPH_PT_main" and 'DEFAULT_CLOSED' in cls.bl_options


def test_shape_key_target_field_searches_the_sources_keys(pair):
    src, _ = pair
    assert "target_key" not in [e[1] for e in draw_panel() if e[0] == "prop_search"]
    src.shape_key_add(name="Basis", from_mix=False)
    src.shape_key_add(name="Smile", from_mix=False)
    assert "target_key" in [e[1] for e in draw_panel() if e[0] == "prop_search"]
    src.strain_morph.target_key = "Smile"
    log = draw_panel()
    assert "strain_morph_target" not in [e[1] for e in log if e[0] == "prop"]
    # Smile equals the Basis here: the one-line reason says so
    assert selection.context_problem(bpy.context) is None
    src.strain_morph.target_key = "Nope"
    assert "no shape key named 'Nope'" in " ".join(labels(draw_panel()))


def test_panel_says_why_in_one_line(pair, helpers):
    src, _ = pair
    other = helpers.link("Other", helpers.bar_mesh("OtherMesh", cuts=3))
    src.strain_morph_target = other
    reason = [t for t in labels(draw_panel()) if "vertices" in t]
    assert len(reason) == 1
    # ... and the bake button's poll carries the same reason in the UI (not in background)
    assert selection.context_problem(bpy.context) == reason[0]


def test_shared_mesh_offers_make_single_user(pair, helpers):
    src, tgt = pair
    tgt.data = src.data
    log = draw_panel()
    assert any("share the mesh" in t for t in labels(log))
    op, = operators_drawn(log, "strain_morph.make_single_user")
    assert op.object == "Target"


def test_panel_warns_about_scale_and_modifiers(pair):
    src, tgt = pair
    tgt.scale = (1.0, 2.0, 1.0)
    src.modifiers.new("Bevel", 'BEVEL')
    bpy.context.view_layer.update()
    text = labels(draw_panel())
    assert any("'Target' has a non-uniform scale" in t for t in text)
    assert any("Modifiers on 'Source' (Bevel) act on top of the morph" in t for t in text)
    src.strain_morph.space = "WORLD"
    assert not any("non-uniform" in t for t in labels(draw_panel()))


def test_panel_shows_every_running_job_whatever_is_active(pair, helpers, monkeypatch):
    from strain_morph import core
    monkeypatch.setattr(core, "morph_surface", helpers.fake_morph(delay=0.05))
    src, tgt = pair
    j = job.start(job.gather(src, tgt, frames=20))
    try:
        other = helpers.link("Unrelated", helpers.bar_mesh("UnrelatedMesh", cuts=1))
        helpers.select(other)                   # the user clicks another object
        log = draw_panel()
        assert any(e[0] == "progress" and "'Source'" in e[2] for e in log)
        op, = operators_drawn(log, "strain_morph.cancel")
        assert op.source == "Source"
        with bpy.context.temp_override(active_object=other):
            assert bpy.ops.strain_morph.cancel(source="Source") == {'FINISHED'}
        assert j.cancelling
    finally:
        j.cancel()
        j.join(2)


def test_panel_lists_the_bakes_with_remove_buttons(pair, helpers, monkeypatch):
    from strain_morph import core
    monkeypatch.setattr(core, "morph_surface", helpers.fake_morph())
    src, _ = pair
    assert bpy.ops.strain_morph.bake(frames=3, name="Grow") == {'FINISHED'}
    assert bpy.ops.strain_morph.bake(frames=3, name="Shrink") == {'FINISHED'}
    log = draw_panel()
    assert [op.name for op in operators_drawn(log, "strain_morph.remove_bake")] == \
        ["Grow", "Shrink"]
    assert "Grow" in labels(log) and "Shrink" in labels(log)


def test_markers_scale_with_the_interface():
    def sizes(scale):
        return draw.marker_sizes(types.SimpleNamespace(system=types.SimpleNamespace(ui_scale=scale)))

    assert sizes(2.0) == tuple(2 * v for v in sizes(1.0))
    assert sizes(0.0) == sizes(1.0)          # background Blender reports no scale
    assert sizes(bpy.context.preferences.system.ui_scale)[0] > 0
