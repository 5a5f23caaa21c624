"""Operators: Morph & Bake, cancel, and the three ways of setting A, B, C."""

import traceback

import bmesh
import bpy
import numpy as np
from bpy.props import EnumProperty, IntProperty, IntVectorProperty, StringProperty

from .. import core
from . import bake, job as job_runner, picking
from .properties import (INTERPOLATION_ITEMS, RIGID_ITEMS, SPACE_ITEMS, get_anchors,
                         set_anchors)


# ---------------------------------------------------------------------------
# Which objects

def context_source(context):
    """The source: the scene's explicit Source field, else the active object."""
    scene_props = getattr(context.scene, "strain_morph", None)
    if scene_props is not None and scene_props.source is not None:
        return scene_props.source
    return context.active_object


def context_target(context, source):
    """The target: the source's explicit Target field, else the one other selected mesh."""
    if source is None:
        return None
    props = getattr(source, "strain_morph", None)
    if props is not None and props.target is not None:
        return props.target
    others = [o for o in (context.selected_objects or ())
              if o != source and o.type == 'MESH']
    return others[0] if len(others) == 1 else None


def context_problem(context, *, check_pair=True):
    """Why the bake button cannot run in this context, or None."""
    source = context_source(context)
    if source is None:
        return "Make the source mesh the active object"
    if source.type != 'MESH':
        return f"Source '{source.name}' is not a mesh"
    if context.mode != 'OBJECT':
        return "Switch to Object Mode to bake"
    if job_runner.job_for(source) is not None:
        return f"'{source.name}' is already being morphed"
    if not check_pair:
        return None
    target = context_target(context, source)
    if target is None:
        others = [o for o in (context.selected_objects or ())
                  if o != source and o.type == 'MESH']
        if len(others) > 1:
            return "Select only the source and one target mesh, or set the Target field"
    return job_runner.pair_problem_cached(source, target)


def _poll_fail(cls, message):
    if hasattr(cls, "poll_message_set"):
        cls.poll_message_set(message)
    return False


def _tag_redraw(context):
    screen = getattr(context, "screen", None)
    if screen is None:
        return
    for area in screen.areas:
        if area.type == 'VIEW_3D':
            area.tag_redraw()


# ---------------------------------------------------------------------------
# Morph & Bake

def publish(job, ended=False):
    """Copy a job's progress into its source's ``job_progress``/``job_status`` (main thread).

    With ``ended`` they are reset (0 and empty), so a cancelled job leaves nothing behind.
    """
    obj = next((o for o in bpy.data.objects if o.session_uid == job.inputs.source_uid), None)
    if obj is None or not hasattr(obj, "strain_morph"):
        return
    props = obj.strain_morph
    fraction, status = (0.0, "") if ended else (job.fraction, job.status_line())
    if props.job_progress != fraction:
        props.job_progress = fraction
    if props.job_status != status:
        props.job_status = status


class _JobModal:
    """Modal-timer plumbing shared by operators that run a :class:`job_runner.Job`."""

    _job = None
    _timer = None
    job_kind = job_runner.BAKE

    def invoke(self, context, event):
        """In the UI: start the job and poll it with a modal timer; in background: execute()."""
        if bpy.app.background or context.window is None:
            return self.execute(context)
        try:
            return self._start_modal(context, self._inputs(context), self.job_kind)
        except core.MorphError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}

    def _start_modal(self, context, inputs, kind):
        self._job = job_runner.start(inputs, kind)
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.05, window=context.window)
        wm.modal_handler_add(self)
        self._status(context)
        return {'RUNNING_MODAL'}

    def _status(self, context, text=None):
        if self._job is not None:
            publish(self._job)
        workspace = getattr(context, "workspace", None)
        if workspace is None:
            return
        if text is None and self._job is not None:
            text = f"Strain Morph: {self._job.status_line()}  (Esc to cancel)"
        workspace.status_text_set(text)

    def _cleanup(self, context):
        if self._timer is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None
        if self._job is not None:
            publish(self._job, ended=True)
        workspace = getattr(context, "workspace", None)
        if workspace is not None:
            workspace.status_text_set(None)
        _tag_redraw(context)

    def modal(self, context, event):
        job = self._job
        if event.type == 'ESC' and event.value == 'PRESS':
            job.cancel()
            self._status(context)
            return {'RUNNING_MODAL'}
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        if job_runner.job_for_uid(job.inputs.source_uid) is not job:
            # stopped from outside (file closed, add-on disabled)
            job.cancel()
            self._cleanup(context)
            return {'CANCELLED'}
        if job.poll() == job_runner.RUNNING:
            self._status(context)
            _tag_redraw(context)
            return {'PASS_THROUGH'}
        self._cleanup(context)
        result, _keys = job_runner.finish(job, self.report)
        return result

    def cancel(self, context):
        if self._job is not None:
            self._job.cancel()
            job_runner.forget(self._job)
        self._cleanup(context)


class STRAINMORPH_OT_bake(_JobModal, bpy.types.Operator):
    """Morph the source into the target and bake the frames to shape keys on the timeline"""

    bl_idname = "strain_morph.bake"
    bl_label = "Morph & Bake"
    bl_options = {'UNDO'}

    source: StringProperty(
        name="Source", options={'SKIP_SAVE'}, default="",
        description="Name of the mesh object that morphs; empty uses the panel's source "
                    "(the active object)")
    target: StringProperty(
        name="Target", options={'SKIP_SAVE'}, default="",
        description="Name of the mesh object to morph into; empty uses the panel's target "
                    "(the other selected mesh)")
    frames: IntProperty(
        name="Frames", options={'SKIP_SAVE'}, default=30, min=2,
        description="Number of baked frames, counting the source and the target")
    frame_start: IntProperty(
        name="Start Frame", options={'SKIP_SAVE'}, default=1,
        description="Timeline frame of the first baked shape key")
    anchors: IntVectorProperty(
        name="Anchors", options={'SKIP_SAVE'}, size=3, default=(-1, -1, -1), min=-1,
        description="Vertex indices of reference points A, B, C; -1s use the panel's points "
                    "(or the automatic choice)")
    interpolation: EnumProperty(
        name="Interpolation", options={'SKIP_SAVE'}, items=INTERPOLATION_ITEMS, default="LINEAR",
        description="How the strain is blended over time")
    rigid: EnumProperty(
        name="Rigid Motion", options={'SKIP_SAVE'}, items=RIGID_ITEMS, default="SLERP",
        description="How the overall rotation and translation are blended over time")
    space: EnumProperty(
        name="Space", options={'SKIP_SAVE'}, items=SPACE_ITEMS, default="LOCAL",
        description="Which coordinates are morphed")
    resolution: IntProperty(
        name="Resolution", options={'SKIP_SAVE'}, default=20, min=2, max=1000,
        description="Solver mesh edges along the object's bounding-box diagonal")

    @classmethod
    def poll(cls, context):
        # A script may name the objects explicitly, so in background mode only the
        # context-independent checks apply; execute() validates everything.
        problem = context_problem(context, check_pair=not bpy.app.background)
        return True if problem is None else _poll_fail(cls, problem)

    # --- settings -------------------------------------------------------
    def _value(self, props, name):
        if self.properties.is_property_set(name) or props is None:
            return getattr(self, name)
        return getattr(props, name)

    def _inputs(self, context):
        if self.source:
            source = bpy.data.objects.get(self.source)
            if source is None:
                raise core.MorphError(f"There is no object named '{self.source}'")
        else:
            source = context_source(context)
        props = getattr(source, "strain_morph", None) if source is not None else None
        if self.target:
            target = bpy.data.objects.get(self.target)
            if target is None:
                raise core.MorphError(f"There is no object named '{self.target}'")
        else:
            target = context_target(context, source)
        anchors = tuple(self.anchors)
        if all(a < 0 for a in anchors) and props is not None:
            anchors = get_anchors(props)
        if source is not None and job_runner.job_for(source) is not None:
            raise core.MorphError(f"'{source.name}' is already being morphed; wait or cancel")
        return job_runner.gather(
            source, target, frames=self._value(props, "frames"),
            frame_start=self._value(props, "frame_start"), anchors=anchors,
            interpolation=self._value(props, "interpolation"), rigid=self._value(props, "rigid"),
            space=self._value(props, "space"), resolution=self._value(props, "resolution"))

    # --- synchronous (scripts, background) -------------------------------
    def execute(self, context):
        try:
            inputs = self._inputs(context)
            result = job_runner.solve_blocking(inputs)
            obj = job_runner.source_object(inputs)
        except core.MorphError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        except core.Cancelled:
            self.report({'WARNING'}, "Strain Morph cancelled; nothing was baked")
            return {'CANCELLED'}
        except Exception as e:  # a solver bug: one report, details on stderr
            traceback.print_exc()
            self.report({'ERROR'}, f"The solver failed unexpectedly: {type(e).__name__}: {e}")
            return {'CANCELLED'}
        bake.write_bake(obj, inputs, result)
        for w in result.warnings:
            self.report({'WARNING'}, str(w))
        self.report({'INFO'}, "Baked " + obj.strain_morph.bake_info)
        return {'FINISHED'}



class STRAINMORPH_OT_cancel(bpy.types.Operator):
    """Stop the running morph of the source object; nothing is baked"""

    bl_idname = "strain_morph.cancel"
    bl_label = "Cancel Morph"
    bl_options = {'INTERNAL'}

    @classmethod
    def poll(cls, context):
        if job_runner.job_for(context_source(context)) is None:
            return _poll_fail(cls, "No morph is running for the source")
        return True

    def execute(self, context):
        job_runner.job_for(context_source(context)).cancel()
        return {'FINISHED'}


# ---------------------------------------------------------------------------
# Reference points

def _source_or_fail(cls, context):
    source = context_source(context)
    if source is None or source.type != 'MESH':
        return _poll_fail(cls, "Make the source mesh the active object")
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
    """Click A, B and C on the source mesh in the viewport (snaps to the nearest vertex of the
    clicked face; Esc or right click keeps the previous points)"""

    bl_idname = "strain_morph.pick_anchors"
    bl_label = "Pick Reference Points"
    bl_options = {'UNDO'}

    first: IntProperty(
        name="First", default=0, min=0, max=2, options={'SKIP_SAVE'},
        description="Which point the first click sets (0 = A, 1 = B, 2 = C); later clicks set "
                    "the following ones")
    single: bpy.props.BoolProperty(
        name="Single", default=False, options={'SKIP_SAVE'},
        description="Set only the first point, then stop")

    @classmethod
    def poll(cls, context):
        if context.area is None or context.area.type != 'VIEW_3D':
            return _poll_fail(cls, "Use this in a 3D Viewport")
        return _source_or_fail(cls, context)

    def _header(self, context):
        name = "ABC"[self._index]
        context.area.header_text_set(
            f"Strain Morph: click reference point {name} on '{self._obj.name}'   "
            "(Esc / right click: keep previous points, middle mouse / wheel: navigate)")

    def begin(self, context):
        """Remember the current points and copy the mesh as the user sees it (modifiers)."""
        self._obj = context_source(context)
        self._previous = get_anchors(self._obj.strain_morph)
        self._index = self.first
        self._arrays, self._matrix, exact = pick_arrays(context, self._obj)
        if not exact:
            self.report({'WARNING'}, "Modifiers change the vertex count; picking on the mesh "
                                     "without modifiers")
        self._header(context)

    def invoke(self, context, event):
        self.begin(context)
        context.window_manager.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def _finish(self, context):
        context.area.header_text_set(None)
        _tag_redraw(context)

    def modal(self, context, event):
        if event.type in NAVIGATION_EVENTS:
            return {'PASS_THROUGH'}
        if event.type in {'ESC', 'RIGHTMOUSE'} and event.value == 'PRESS':
            set_anchors(self._obj.strain_morph, self._previous)
            self._finish(context)
            return {'CANCELLED'}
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
            _tag_redraw(context)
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
    bl_label = "From Selection"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        obj = context.edit_object
        if obj is None or obj.type != 'MESH':
            return _poll_fail(cls, "In Edit Mode, click three vertices in the order A, B, C")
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
        _tag_redraw(context)
        return {'FINISHED'}


class STRAINMORPH_OT_anchors_auto(_JobModal, bpy.types.Operator):
    """Set A, B, C to the engine's automatic choice (A near the centre, B and C far along the
    two main axes of the shape) so you can see and adjust them"""

    bl_idname = "strain_morph.anchors_auto"
    bl_label = "Auto"
    bl_options = {'UNDO'}
    job_kind = job_runner.ANCHORS

    @classmethod
    def poll(cls, context):
        source = context_source(context)
        if source is not None and job_runner.job_for(source) is not None:
            return _poll_fail(cls, f"'{source.name}' is already being morphed")
        return _source_or_fail(cls, context)

    def _inputs(self, context):
        source = context_source(context)
        if source.mode == 'EDIT':
            source.update_from_editmode()
        return job_runner.gather_for_anchors(source, resolution=source.strain_morph.resolution)

    def execute(self, context):
        try:
            inputs = self._inputs(context)
            anchors = job_runner.solve_anchors_blocking(inputs)
        except core.MorphError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        set_anchors(context_source(context).strain_morph, anchors)
        _tag_redraw(context)
        return {'FINISHED'}


class STRAINMORPH_OT_anchors_clear(bpy.types.Operator):
    """Unset A, B, C so the bake chooses them automatically"""

    bl_idname = "strain_morph.anchors_clear"
    bl_label = "Clear"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return _source_or_fail(cls, context)

    def execute(self, context):
        set_anchors(context_source(context).strain_morph, (-1, -1, -1))
        _tag_redraw(context)
        return {'FINISHED'}


classes = (
    STRAINMORPH_OT_bake,
    STRAINMORPH_OT_cancel,
    STRAINMORPH_OT_pick_anchors,
    STRAINMORPH_OT_anchors_from_selection,
    STRAINMORPH_OT_anchors_auto,
    STRAINMORPH_OT_anchors_clear,
)
