"""Operators around a bake: Morph & Bake, Cancel, Bake Now, Remove Bake, Make Single User.

Morph & Bake runs its solve in a worker thread polled by a modal timer in the UI
and synchronously in background mode (scripts). Esc cancels a running solve only
while the mouse is over the main region of the area that started it (the 3D View
of the panel) and no other modal operator runs (see ``modal.esc_cancels``); the
Cancel buttons of the panel and of the status bar work from anywhere.
"""

import traceback

import bpy
from bpy.props import BoolProperty, EnumProperty, IntProperty, IntVectorProperty, StringProperty

from .. import core
from . import bake, job as job_runner, modal
from .properties import (INTERPOLATION_ITEMS, MESHER_ITEMS, RIGID_ITEMS, SPACE_ITEMS, VOLUME_ITEMS,
                         effective_frame_start, get_anchors)
from .selection import context_problem, context_source, context_target, poll_fail, tag_redraw


def _object(name, what="object"):
    obj = bpy.data.objects.get(name)
    if obj is None:
        raise core.MorphError(f"There is no {what} named '{name}'")
    return obj


# ---------------------------------------------------------------------------
# Status bar

def status_line(job):
    """One line for the status bar naming the job's object."""
    iface = bpy.app.translations.pgettext_iface
    waiting = job_runner.waiting_for(job)
    name = job.inputs.source_name
    if waiting:
        return iface("Strain Morph '{}': solved; bakes when it leaves {} (or Bake Now in the "
                     "panel)").format(name, iface(waiting))
    return iface("Strain Morph '{}': {}").format(name, job.status_line())


def draw_status(header, context):
    """Status bar while solves run: one line and a Cancel button per job."""
    layout = header.layout
    for job in list(job_runner.running_jobs()):
        row = layout.row(align=True)
        row.label(text=status_line(job), icon='SHAPEKEY_DATA', translate=False)
        op = row.operator("strain_morph.cancel", text="Cancel", icon='CANCEL')
        op.source = job.inputs.source_name
        layout.separator()


# ---------------------------------------------------------------------------
# Morph & Bake

class _JobModal:
    """Modal-timer plumbing shared by operators that run a :class:`job_runner.Job`."""

    _job = None
    _area = None
    job_kind = job_runner.BAKE

    def invoke(self, context, event):
        """In the UI: start the job and poll it with a modal timer; in background: execute()."""
        if bpy.app.background or context.window is None:
            return self.execute(context)
        try:
            self.begin(context, self._inputs(context))
        except core.MorphError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        context.window_manager.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def begin(self, context, inputs):
        """Start the job, its timer and its status text, all recorded in ``modal``."""
        self._job = job_runner.start(inputs, self.job_kind)
        entry = modal.begin(self, context.window)
        area = getattr(context, "area", None)
        self._area = area.as_pointer() if area is not None else None
        entry.timer = context.window_manager.event_timer_add(0.05, window=context.window)
        for w in inputs.warnings:
            self.report({'WARNING'}, w)
        self._status(context)

    def _status(self, context):
        workspace = getattr(context, "workspace", None)
        entry = modal.entry_of(self)
        if workspace is not None and entry is not None:
            workspace.status_text_set(draw_status)
            entry.status = True

    def _end(self, context):
        modal.end(self)
        tag_redraw(context)

    def modal(self, context, event):
        job = self._job
        if event.type == 'ESC' and event.value == 'PRESS' and job.poll() == job_runner.RUNNING:
            if not modal.esc_cancels(context, event, self._area):
                return {'PASS_THROUGH'}
            job.cancel()
            self._status(context)
            return {'RUNNING_MODAL'}
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        if job_runner.job_for_uid(job.inputs.source_uid) is not job:
            # stopped from outside (file closed, add-on disabled)
            job.cancel()
            self._end(context)
            return {'CANCELLED'}
        state = job.poll()
        if state == job_runner.RUNNING or (job_runner.waiting_for(job) and not job.cancelling):
            self._status(context)
            tag_redraw(context)
            return {'PASS_THROUGH'}
        if job.cancelling:
            job.discard()          # cancelled while waiting for Object Mode
        self._end(context)
        result, _keys = job_runner.finish(job, self.report)
        return result

    def cancel(self, context):
        if self._job is not None:
            self._job.cancel()
            job_runner.forget(self._job)
        self._end(context)


class BakeOptions:
    """The options every bake operator shares (a mixin: its properties are the operators')."""

    source: StringProperty(
        name="Source", options={'SKIP_SAVE'}, default="",
        description="Name of the mesh object that morphs; empty uses the panel's source "
                    "(the active object)")
    name: StringProperty(
        name="Name", options={'SKIP_SAVE'}, default="Morph",
        description="Name of the bake; a bake with the same name is replaced, others are kept")
    frame_start: IntProperty(
        name="Start Frame", options={'SKIP_SAVE'}, default=1,
        description="Timeline frame where the morph starts; unset uses the panel's (at first "
                    "the scene's start frame)")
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
    volume: EnumProperty(
        name="Volume", options={'SKIP_SAVE'}, items=VOLUME_ITEMS, default="LINEAR",
        description="How the volume of each part of the shape changes over time")
    space: EnumProperty(
        name="Space", options={'SKIP_SAVE'}, items=SPACE_ITEMS, default="LOCAL",
        description="Which coordinates are morphed")
    mesher: EnumProperty(
        name="Volume Mesh", options={'SKIP_SAVE'}, items=MESHER_ITEMS, default="LATTICE",
        description="How the volume the solver deforms is cut into tetrahedra")
    resolution: IntProperty(
        name="Resolution", options={'SKIP_SAVE'}, default=20, min=2, max=1000,
        description="Solver mesh edges along the object's bounding-box diagonal")
    use_evaluated: BoolProperty(
        name="Evaluated Target", options={'SKIP_SAVE'}, default=True,
        description="Morph into the target as seen (modifiers, pose, shape keys); off uses "
                    "its mesh without them")

    def _value(self, props, name):
        if self.properties.is_property_set(name) or props is None:
            return getattr(self, name)
        return getattr(props, name)

    def _source_and_start(self, context):
        """(source object, its settings or None, anchors, start frame) as the options say."""
        source = _object(self.source) if self.source else context_source(context)
        props = getattr(source, "strain_morph", None) if source is not None else None
        anchors = tuple(self.anchors)
        if all(a < 0 for a in anchors) and props is not None:
            anchors = get_anchors(props)
        if source is not None and job_runner.job_for(source) is not None:
            raise core.MorphError(f"'{source.name}' is already being morphed; wait or cancel")
        if self.properties.is_property_set("frame_start") or props is None:
            frame_start = self.frame_start
        else:
            frame_start = effective_frame_start(props, context.scene)
        return source, props, anchors, frame_start

    def _options(self, props):
        """The solve options as keywords of ``gather``."""
        return dict(name=self._value(props, "name"),
                    interpolation=self._value(props, "interpolation"),
                    rigid=self._value(props, "rigid"), volume=self._value(props, "volume"),
                    space=self._value(props, "space"), mesher=self._value(props, "mesher"),
                    resolution=self._value(props, "resolution"),
                    use_evaluated=self._value(props, "use_evaluated"))

    # --- synchronous (scripts, background) -------------------------------
    def execute(self, context):
        try:
            inputs = self._inputs(context)
            result = job_runner.solve_blocking(inputs)
            obj = job_runner.source_object(inputs)
            bake.write_bake(obj, inputs, result)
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
        job_runner.report_done(obj, inputs, result, self.report)
        return {'FINISHED'}


class STRAINMORPH_OT_bake(BakeOptions, _JobModal, bpy.types.Operator):
    """Morph the source into the target and bake the frames to shape keys on the timeline"""

    bl_idname = "strain_morph.bake"
    bl_label = "Strain Morph: Morph & Bake"
    bl_options = {'UNDO'}

    target: StringProperty(
        name="Target", options={'SKIP_SAVE'}, default="",
        description="Name of the mesh object to morph into; empty uses the panel's target "
                    "(the other selected mesh)")
    target_key: StringProperty(
        name="Target Shape Key", options={'SKIP_SAVE'}, default="",
        description="Name of a shape key of the source to morph into instead of a target object")
    frames: IntProperty(
        name="Frames", options={'SKIP_SAVE'}, default=30, min=2,
        description="Number of baked frames, counting the source and the target")
    preview: BoolProperty(
        name="Preview", options={'SKIP_SAVE'}, default=False,
        description="Bake a quick coarse morph of a few frames as '<name> Preview'; the full "
                    "bake of the name replaces it")

    @classmethod
    def description(cls, context, properties):
        if properties.preview:
            return ("Bake a quick coarse morph of a few frames to check the reference points "
                    "and the path; the full bake replaces it")
        return cls.__doc__

    @classmethod
    def poll(cls, context):
        # A script may name the objects explicitly, so in background mode only the
        # context-independent checks apply; execute() validates everything.
        problem = context_problem(context, check_pair=not bpy.app.background)
        if problem is not None and bpy.app.background and context_source(context) is None:
            problem = None
        return True if problem is None else poll_fail(cls, problem)

    def _inputs(self, context):
        source, props, anchors, frame_start = self._source_and_start(context)
        target_key = self.target_key
        if self.target:
            target = _object(self.target)
        elif target_key:
            target = None
        else:
            target_key = props.target_key if props is not None else ""
            target = context_target(context, source)
        return job_runner.gather(
            source, target, target_key=target_key or None, frame_start=frame_start,
            frames=self._value(props, "frames"), anchors=anchors, preview=self.preview,
            **self._options(props))


def _job_to_act_on(context, source_name):
    if source_name:
        return job_runner.job_for(bpy.data.objects.get(source_name))
    job = job_runner.job_for(context_source(context))
    if job is None:
        jobs = list(job_runner.running_jobs())
        job = jobs[0] if len(jobs) == 1 else None
    return job


class STRAINMORPH_OT_cancel(bpy.types.Operator):
    """Stop a running morph; nothing is baked"""

    bl_idname = "strain_morph.cancel"
    bl_label = "Strain Morph: Cancel"
    bl_options = {'INTERNAL'}

    source: StringProperty(
        name="Source", options={'SKIP_SAVE'}, default="",
        description="Name of the object whose morph to stop; empty stops the source's")

    @classmethod
    def poll(cls, context):
        if not any(True for _ in job_runner.running_jobs()):
            return poll_fail(cls, "No morph is running")
        return True

    def execute(self, context):
        job = _job_to_act_on(context, self.source)
        if job is None:
            self.report({'ERROR'}, "No morph is running for this object")
            return {'CANCELLED'}
        job.cancel()
        tag_redraw(context)
        return {'FINISHED'}


class STRAINMORPH_OT_bake_waiting(bpy.types.Operator):
    """Switch the source to Object Mode so its solved morph is baked now"""

    bl_idname = "strain_morph.bake_waiting"
    bl_label = "Strain Morph: Bake Now"
    bl_options = {'INTERNAL'}

    source: StringProperty(
        name="Source", options={'SKIP_SAVE'}, default="",
        description="Name of the object whose solved morph to bake; empty uses the source")

    def execute(self, context):
        job = _job_to_act_on(context, self.source)
        if job is None or not job_runner.waiting_for(job):
            self.report({'ERROR'}, "No solved morph is waiting for Object Mode")
            return {'CANCELLED'}
        obj = job_runner.find_source(job.inputs)
        with context.temp_override(active_object=obj, object=obj):
            bpy.ops.object.mode_set(mode='OBJECT')
        # the running modal bakes at its next tick
        tag_redraw(context)
        return {'FINISHED'}


class STRAINMORPH_OT_remove_bake(bpy.types.Operator):
    """Remove one named bake: its shape keys, drivers, slider property and animation"""

    bl_idname = "strain_morph.remove_bake"
    bl_label = "Strain Morph: Remove Bake"
    bl_options = {'REGISTER', 'UNDO'}

    name: StringProperty(
        name="Name", default="Morph", options={'SKIP_SAVE'},
        description="Name of the bake to remove")
    source: StringProperty(
        name="Source", default="", options={'SKIP_SAVE'},
        description="Name of the object to remove the bake from; empty uses the source")

    def execute(self, context):
        try:
            obj = _object(self.source) if self.source else context_source(context)
            if obj is None or obj.type != 'MESH':
                raise core.MorphError("Make the mesh with the bake the active object")
            bake.remove_bake(obj, self.name)   # refuses another mode or an unknown name
        except core.MorphError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        self.report({'INFO'}, f"Removed the bake '{self.name}' from '{obj.name}'")
        tag_redraw(context)
        return {'FINISHED'}


class STRAINMORPH_OT_make_single_user(bpy.types.Operator):
    """Give the object its own copy of its mesh, so a bake changes only this object"""

    bl_idname = "strain_morph.make_single_user"
    bl_label = "Strain Morph: Make Single User"
    bl_options = {'REGISTER', 'UNDO'}

    object: StringProperty(
        name="Object", default="", options={'SKIP_SAVE'},
        description="Name of the object that gets its own mesh")

    def execute(self, context):
        obj = bpy.data.objects.get(self.object)
        if obj is None or obj.type != 'MESH':
            self.report({'ERROR'}, f"There is no mesh object named '{self.object}'")
            return {'CANCELLED'}
        if obj.mode != 'OBJECT':
            self.report({'ERROR'}, f"'{obj.name}' is in {job_runner.mode_name(obj.mode)}; "
                                   "switch to Object Mode first")
            return {'CANCELLED'}
        if obj.data.users < 2:
            self.report({'INFO'}, f"'{obj.name}' already has a mesh of its own")
            return {'CANCELLED'}
        old = obj.data
        obj.data = old.copy()
        self.report({'INFO'}, f"'{obj.name}' now has its own mesh '{obj.data.name}' "
                              f"(was '{old.name}')")
        tag_redraw(context)
        return {'FINISHED'}


classes = (
    STRAINMORPH_OT_bake,
    STRAINMORPH_OT_cancel,
    STRAINMORPH_OT_bake_waiting,
    STRAINMORPH_OT_remove_bake,
    STRAINMORPH_OT_make_single_user,
)
