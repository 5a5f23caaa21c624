"""Operators that set the reference points A, B, C: pick in the viewport, from the
selection, the engine's automatic choice, clear."""

import bmesh
import bpy
import numpy as np

from bpy.props import BoolProperty, IntProperty

from .. import core, picking
from . import job as job_runner, modal
from .operators import _JobModal
from .properties import get_anchors, set_anchors
from .selection import context_source, context_target, poll_fail, tag_redraw


def _source_or_fail(cls, context):
    source = context_source(context)
    if source is None or source.type != 'MESH':
        return poll_fail(cls, "Make the source mesh the active object")
    return True


def pick_arrays(context, obj):
    """Arrays of ``obj``'s mesh as the user sees it, for :func:`picking.nearest_vertex_on_ray`.

    Returns (arrays dict, matrix_world, exact) where ``exact`` is False when
    modifiers change the vertex count, in which case the undeformed mesh is used
    (evaluated vertex indices would not be the mesh's).
    """
    depsgraph = context.evaluated_depsgraph_get()
    obj_eval = obj.evaluated_get(depsgraph)
    mesh = obj_eval.to_mesh()
    try:
        exact = len(mesh.vertices) == len(obj.data.vertices)
        if exact:
            arrays = mesh_pick_arrays(mesh)
    finally:
        obj_eval.to_mesh_clear()
    if not exact:
        arrays = mesh_pick_arrays(obj.data)
    return arrays, obj_eval.matrix_world.copy(), exact


def mesh_pick_arrays(mesh):
    """co, tris, tri_polygon, poly_loop_start, poly_loop_total, loop_vertex of ``mesh``."""
    mesh.calc_loop_triangles()
    nt = len(mesh.loop_triangles)
    tris = np.empty(nt * 3, np.int32)
    mesh.loop_triangles.foreach_get("vertices", tris)
    tri_poly = np.empty(nt, np.int32)
    mesh.loop_triangles.foreach_get("polygon_index", tri_poly)
    starts = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("loop_start", starts)
    totals, loops = job_runner.polygon_layout(mesh)
    return dict(co=job_runner.vertex_positions(mesh), tris=tris.reshape(-1, 3),
                tri_polygon=tri_poly, poly_loop_start=starts, poly_loop_total=totals,
                loop_vertex=loops)


def view3d_region_at(screen, x, y):
    """(region, region_3d, (x, y) in region pixels) of the 3D View under window pixel (x, y).

    The Pick button lives in the sidebar, so the operator's own region is the sidebar's;
    the click that picks lands in a viewport's main region, found here. None elsewhere.
    """
    if screen is None:
        return None
    def inside(region):
        return (region.width > 1 and region.height > 1
                and region.x <= x < region.x + region.width
                and region.y <= y < region.y + region.height)

    for area in screen.areas:
        if area.type != 'VIEW_3D':
            continue
        # sidebar, toolbar and headers may overlap the main region: a click there is theirs
        if any(r.type != 'WINDOW' and inside(r) for r in area.regions):
            return None
        for region in area.regions:
            if region.type == 'WINDOW' and inside(region):
                rv3d = region.data if region.data is not None else area.spaces.active.region_3d
                return region, rv3d, (x - region.x, y - region.y)
    return None


NAVIGATION_EVENTS = {
    'MIDDLEMOUSE', 'WHEELUPMOUSE', 'WHEELDOWNMOUSE', 'WHEELINMOUSE', 'WHEELOUTMOUSE',
    'MOUSEMOVE', 'INBETWEEN_MOUSEMOVE', 'TRACKPADPAN', 'TRACKPADZOOM', 'MOUSEROTATE',
    'MOUSESMARTZOOM', 'NDOF_MOTION', 'NUMPAD_0', 'NUMPAD_1', 'NUMPAD_2', 'NUMPAD_3',
    'NUMPAD_4', 'NUMPAD_5', 'NUMPAD_6', 'NUMPAD_7', 'NUMPAD_8', 'NUMPAD_9', 'NUMPAD_PERIOD',
    'NUMPAD_PLUS', 'NUMPAD_MINUS', 'NUMPAD_SLASH', 'HOME',
}


class STRAINMORPH_OT_pick_anchors(bpy.types.Operator):
    """Click A, B and C on the source mesh in the viewport; Enter keeps the points so far"""

    bl_idname = "strain_morph.pick_anchors"
    bl_label = "Strain Morph: Pick Reference Points"
    bl_options = {'UNDO'}

    first: IntProperty(
        name="First", default=0, min=0, max=2, options={'SKIP_SAVE'},
        description="Which point the first click sets (0 = A, 1 = B, 2 = C); later clicks set "
                    "the following ones")
    single: BoolProperty(
        name="Single", default=False, options={'SKIP_SAVE'},
        description="Set only the first point, then stop")

    @classmethod
    def poll(cls, context):
        if context.area is None or context.area.type != 'VIEW_3D':
            return poll_fail(cls, "Use this in a 3D Viewport")
        return _source_or_fail(cls, context)

    def _header(self, context):
        iface = bpy.app.translations.pgettext_iface
        context.area.header_text_set(
            iface("Strain Morph: click reference point {} on '{}'   (Enter: done, Esc / right "
                  "click: keep the previous points, middle mouse / wheel: navigate)").format(
                "ABC"[self._index], self._obj.name))
        entry = modal.entry_of(self)
        if entry is not None:
            entry.header_area = context.area.as_pointer()

    def begin(self, context):
        """Remember the current points and copy the mesh as the user sees it (modifiers)."""
        self._obj = context_source(context)
        self._previous = get_anchors(self._obj.strain_morph)
        self._index = self.first
        self._arrays, self._matrix, exact = pick_arrays(context, self._obj)
        if not exact:
            self.report({'WARNING'}, "Modifiers change the vertex count; picking on the mesh "
                                     "without modifiers")
        entry = modal.begin(self, getattr(context, "window", None))
        window = getattr(context, "window", None)
        if window is not None:
            window.cursor_modal_set('EYEDROPPER')
            entry.cursor = True
        self._header(context)

    def invoke(self, context, event):
        self.begin(context)
        context.window_manager.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def _finish(self, context):
        modal.end(self)          # header text and cursor
        tag_redraw(context)

    def cancel(self, context):
        """Blender stops the pick (file closed, window closed): keep the previous points."""
        set_anchors(self._obj.strain_morph, self._previous)
        self._finish(context)

    def modal(self, context, event):
        if event.type in NAVIGATION_EVENTS:
            return {'PASS_THROUGH'}
        if event.type in {'ESC', 'RIGHTMOUSE'} and event.value == 'PRESS':
            self.cancel(context)
            return {'CANCELLED'}
        if event.type in {'RET', 'NUMPAD_ENTER'} and event.value == 'PRESS':
            self._finish(context)
            return {'FINISHED'}
        if event.type == 'LEFTMOUSE' and event.value == 'PRESS':
            under = view3d_region_at(context.screen, event.mouse_x, event.mouse_y)
            if under is None:
                return {'PASS_THROUGH'}          # a click on the sidebar, a header, ...
            vertex = self._pick(*under)
            if vertex is None:
                self.report({'INFO'}, "Missed the mesh; click on its surface")
                return {'RUNNING_MODAL'}
            values = list(get_anchors(self._obj.strain_morph))
            values[self._index] = vertex
            set_anchors(self._obj.strain_morph, values)
            self._index += 1
            tag_redraw(context)
            if self._index > 2 or self.single:
                self._finish(context)
                return {'FINISHED'}
            self._header(context)
        return {'RUNNING_MODAL'}

    def _pick(self, region, rv3d, coord):
        """The vertex under ``coord`` (region pixels) of the 3D View ``region``, or None."""
        from bpy_extras import view3d_utils

        direction = view3d_utils.region_2d_to_vector_3d(region, rv3d, coord)
        origin = view3d_utils.region_2d_to_origin_3d(region, rv3d, coord)
        inv = self._matrix.inverted()
        o = inv @ origin
        d = (inv @ (origin + direction)) - o
        hit = picking.nearest_vertex_on_ray(tuple(o), tuple(d), **self._arrays)
        return None if hit is None else hit[0]


class STRAINMORPH_OT_anchors_from_selection(bpy.types.Operator):
    """Use the three selected vertices, in the order they were clicked, as A, B, C"""

    bl_idname = "strain_morph.anchors_from_selection"
    bl_label = "Strain Morph: Reference Points from Selection"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        obj = context.edit_object
        if obj is None or obj.type != 'MESH':
            return poll_fail(cls, "In Edit Mode, click three vertices in the order A, B, C")
        return True

    def execute(self, context):
        obj = context.edit_object
        bm = bmesh.from_edit_mesh(obj.data)
        bm.verts.index_update()
        selected = obj.data.total_vert_sel
        history = [e for e in bm.select_history if isinstance(e, bmesh.types.BMVert) and e.select]
        if selected != 3:
            self.report({'ERROR'}, f"Select exactly three vertices (A, then B, then C); "
                                   f"{selected} are selected")
            return {'CANCELLED'}
        if len(history) != 3:
            self.report({'ERROR'}, "The click order of the selection is unknown (box select "
                                   "does not record it): shift-click A, B, C one after another")
            return {'CANCELLED'}
        set_anchors(obj.strain_morph, [v.index for v in history])
        tag_redraw(context)
        return {'FINISHED'}


class STRAINMORPH_OT_anchors_auto(_JobModal, bpy.types.Operator):
    """Set A, B, C to three points on the part that deforms least, a start for choosing them by hand"""

    bl_idname = "strain_morph.anchors_auto"
    bl_label = "Strain Morph: Auto Reference Points"
    bl_options = {'UNDO'}
    job_kind = job_runner.ANCHORS

    @classmethod
    def poll(cls, context):
        source = context_source(context)
        if source is not None and job_runner.job_for(source) is not None:
            return poll_fail(cls, f"'{source.name}' is already being morphed")
        return _source_or_fail(cls, context)

    def _inputs(self, context):
        """Towards the bake's target when the pair fits (the choice depends on the motion)."""
        source = context_source(context)
        if source.mode == 'EDIT':
            source.update_from_editmode()
        props = source.strain_morph
        target = context_target(context, source)
        key = props.target_key or None
        alone = dict(resolution=props.resolution, mesher=props.mesher)
        if (target is None and key is None) or source.mode != 'OBJECT':
            return job_runner.gather_for_anchors(source, **alone)
        try:
            return job_runner.gather_for_anchors(
                source, target, target_key=key, resolution=props.resolution,
                space=props.space, use_evaluated=props.use_evaluated, mesher=props.mesher)
        except core.MorphError:    # the pair cannot bake yet: choose on the source alone
            return job_runner.gather_for_anchors(source, **alone)

    def execute(self, context):
        try:
            inputs = self._inputs(context)
            anchors = job_runner.solve_anchors_blocking(inputs)
        except core.MorphError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        set_anchors(context_source(context).strain_morph, anchors)
        tag_redraw(context)
        return {'FINISHED'}


class STRAINMORPH_OT_anchors_clear(bpy.types.Operator):
    """Unset A, B, C so the bake chooses them automatically"""

    bl_idname = "strain_morph.anchors_clear"
    bl_label = "Strain Morph: Clear Reference Points"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return _source_or_fail(cls, context)

    def execute(self, context):
        set_anchors(context_source(context).strain_morph, (-1, -1, -1))
        tag_redraw(context)
        return {'FINISHED'}


classes = (
    STRAINMORPH_OT_pick_anchors,
    STRAINMORPH_OT_anchors_from_selection,
    STRAINMORPH_OT_anchors_auto,
    STRAINMORPH_OT_anchors_clear,
)
