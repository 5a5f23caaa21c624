"""The 3D View sidebar panel (tab "Strain Morph"), its sub-panels and the menu entries."""

import bpy

from . import job as job_runner, prework, reading
from .bake import bakes
from .inputs import preview_name
from .operators import status_line
from .properties import effective_frame_start
from .selection import context_problem, context_source, context_target

CATEGORY = "Strain Morph"


def iface(text):
    """``text`` translated for the interface (composed strings are translated before formatting)."""
    return bpy.app.translations.pgettext_iface(text)


def draw_jobs(layout):
    """Every running morph, whatever object is active: progress, Cancel, and Bake Now."""
    for job in job_runner.running_jobs():
        box = layout.box()
        name = job.inputs.source_name
        waiting = job_runner.waiting_for(job)
        if waiting:
            box.label(text=iface("'{}' is solved; it bakes when it leaves {}").format(
                name, iface(waiting)), icon='TIME', translate=False)
            row = box.row(align=True)
            op = row.operator("strain_morph.bake_waiting", text="Bake Now", icon='CHECKMARK')
            op.source = name
        else:
            row = box.row(align=True)
            if hasattr(row, "progress"):
                row.progress(factor=job.fraction, type='BAR', text=status_line(job))
            else:
                row.label(text=status_line(job), translate=False)
        op = row.operator("strain_morph.cancel", text="Cancel", icon='CANCEL')
        op.source = name


def _single_user_object(source, target):
    """The object a Make Single User button should give its own mesh, or None."""
    if source is None or source.type != 'MESH':
        return None
    if target is not None and target.type == 'MESH' and target != source \
            and target.data == source.data:
        return target
    return source if reading.mesh_users(source) else None


class STRAINMORPH_PT_main(bpy.types.Panel):
    """Source, target, name, frames, the Morph & Bake button and the object's bakes"""

    bl_idname = "STRAINMORPH_PT_main"
    bl_label = "Strain Morph"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = CATEGORY

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        draw_jobs(layout)
        source = context_source(context)

        col = layout.column()
        col.prop(context.scene, "strain_morph_source", text="Source")
        if context.scene.strain_morph_source is None:
            col.label(text=iface("Active: {}").format(source.name if source is not None
                                                      else iface("none")), translate=False)
        if source is None or source.type != 'MESH':
            layout.label(text=context_problem(context) or "Make a mesh the active object",
                         icon='ERROR')
            return
        props = source.strain_morph
        key = source.data.shape_keys
        if key is not None:
            col.prop_search(props, "target_key", key, "key_blocks", text="Target Key")
        if not props.target_key:
            col.prop(source, "strain_morph_target", text="Target")
        target = context_target(context, source)
        if not props.target_key and source.strain_morph_target is None:
            col.label(text=iface("Selected: {}").format(target.name if target is not None
                                                        else iface("none")), translate=False)

        col = layout.column()
        col.prop(props, "name")
        col.prop(props, "frames")
        start = effective_frame_start(props, context.scene)
        if props.is_property_set("frame_start"):
            col.prop(props, "frame_start")
        else:
            row = col.row(align=True)
            row.label(text=iface("Start Frame: {} (the scene's)").format(start),
                      translate=False)
            op = row.operator("wm.context_set_int", text="", icon='GREASEPENCIL')
            op.data_path = _props_path(context, source) + ".frame_start"
            op.value = start
        col.label(text=iface("End Frame: {}").format(start + props.frames - 1), translate=False)

        job = job_runner.job_for(source)
        through_keys = props.use_sequence and len(props.sequence_keys) > 0
        problem = None if job is not None else context_problem(context,
                                                               check_pair=not through_keys)
        if job is None:
            prework.notice(source, target, props, problem)
        if problem:
            layout.label(text=problem, icon='ERROR', translate=False)
            single = _single_user_object(source, target)
            if single is not None and "single-user" in problem:
                op = layout.operator("strain_morph.make_single_user",
                                     text=iface("Make '{}' Single User").format(single.name),
                                     icon='UNLINKED', translate=False)
                op.object = single.name
        for warning in reading.scale_warnings(source, target, props.space):
            layout.label(text=warning, icon='ERROR', translate=False)
        note = reading.modifier_note(source)
        if note:
            layout.label(text=note, icon='MODIFIER', translate=False)

        if job is None:
            row = layout.row(align=True)
            row.scale_y = 1.4
            if through_keys:
                row.operator("strain_morph.bake_sequence", text="Morph & Bake",
                             icon='SHAPEKEY_DATA')
            else:
                row.operator("strain_morph.bake", text="Morph & Bake", icon='SHAPEKEY_DATA')
                row.operator("strain_morph.bake", text="Preview", icon='HIDE_OFF').preview = True

        names = bakes(source)
        if names:
            box = layout.box()
            box.label(text="Bakes")
            for name in names:
                row = box.row(align=True)
                rec = props.bakes.get(name)
                if rec is not None and rec.preview:
                    row.label(text=iface("{} (preview)").format(name), icon='HIDE_OFF',
                              translate=False)
                elif getattr(props.bakes.get(preview_name(name)), "preview", False):
                    row.label(text=iface("{} (held while its preview exists)").format(name),
                              icon='PAUSE', translate=False)
                else:
                    row.label(text=name, icon='SHAPEKEY_DATA', translate=False)
                op = row.operator("strain_morph.remove_bake", text="", icon='X')
                op.name = name
                op.source = source.name
        if props.bake_info:
            layout.label(text=props.bake_info, icon='INFO', translate=False)


def _props_path(context, source):
    """A context path to ``source.strain_morph``, for ``wm.context_set_*`` buttons."""
    if context.scene.strain_morph_source is not None:
        return "scene.strain_morph_source.strain_morph"
    return "active_object.strain_morph"


class _Sub:
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = CATEGORY
    bl_parent_id = "STRAINMORPH_PT_main"

    @classmethod
    def poll(cls, context):
        source = context_source(context)
        return source is not None and source.type == 'MESH'


class STRAINMORPH_PT_reference_points(_Sub, bpy.types.Panel):
    """Reference points A, B, C that carry the morph's rotation"""

    bl_idname = "STRAINMORPH_PT_reference_points"
    bl_label = "Reference Points"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        props = context_source(context).strain_morph
        col = layout.column()
        for i, name in enumerate("ABC"):
            row = col.row(align=True)
            row.prop(props, f"anchor_{name.lower()}", text=name)
            op = row.operator("strain_morph.pick_anchors", text="", icon='EYEDROPPER')
            op.first, op.single = i, True
        row = col.row(align=True)
        op = row.operator("strain_morph.pick_anchors", text="Pick A, B, C")
        op.first, op.single = 0, False
        row.operator("strain_morph.anchors_from_selection", text="Selection")
        row.operator("strain_morph.anchors_auto", text="Auto")
        row.operator("strain_morph.anchors_clear", text="", icon='X')
        if props.anchor_a < 0 and props.anchor_b < 0 and props.anchor_c < 0:
            col.label(text="Unset (-1): chosen automatically when baking")


class STRAINMORPH_PT_settings(_Sub, bpy.types.Panel):
    """How the morph is computed"""

    bl_idname = "STRAINMORPH_PT_settings"
    bl_label = "Settings"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        props = context_source(context).strain_morph
        col = layout.column()
        col.prop(props, "interpolation")
        col.prop(props, "rigid")
        col.prop(props, "volume")
        col.prop(props, "space")
        col.prop(props, "resolution")
        col.prop(props, "mesher")
        col.prop(props, "use_evaluated")


classes = (STRAINMORPH_PT_main, STRAINMORPH_PT_reference_points, STRAINMORPH_PT_settings)


# ---------------------------------------------------------------------------
# Menus

def draw_shape_key_menu(self, context):
    """Beside Join as Shapes in the Shape Key Specials menu."""
    self.layout.separator()
    self.layout.operator("strain_morph.bake", text="Morph & Bake (Strain Morph)",
                         icon='SHAPEKEY_DATA')


def draw_animation_menu(self, context):
    """In Object > Animation."""
    self.layout.separator()
    self.layout.operator("strain_morph.bake", text="Strain Morph: Morph & Bake",
                         icon='SHAPEKEY_DATA')


MENUS = (("MESH_MT_shape_key_context_menu", draw_shape_key_menu),
         ("VIEW3D_MT_object_animation", draw_animation_menu))


def register_menus():
    for menu, fn in MENUS:
        getattr(bpy.types, menu).append(fn)


def unregister_menus():
    for menu, fn in MENUS:
        getattr(bpy.types, menu).remove(fn)
