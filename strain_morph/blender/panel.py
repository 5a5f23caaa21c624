"""The 3D View sidebar panel, tab "Strain Morph"."""

import bpy

from . import job as job_runner
from .operators import context_problem, context_source, context_target

CATEGORY = "Strain Morph"


class STRAINMORPH_PT_main(bpy.types.Panel):
    """Source, target, reference points, settings and the Morph & Bake button"""

    bl_idname = "STRAINMORPH_PT_main"
    bl_label = "Strain Morph"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = CATEGORY

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        scene_props = context.scene.strain_morph
        source = context_source(context)

        col = layout.column()
        col.prop(scene_props, "source", text="Source")
        if scene_props.source is None:
            col.label(text=f"Active: {source.name}" if source is not None else "Active: none")
        if source is None or source.type != 'MESH':
            layout.label(text=context_problem(context) or "Make a mesh the active object",
                         icon='ERROR')
            return
        props = source.strain_morph
        col.prop(props, "target", text="Target")
        target = context_target(context, source)
        if props.target is None:
            col.label(text=f"Selected: {target.name}" if target is not None
                      else "Selected: none")

        job = job_runner.job_for(source)
        problem = None if job is not None else context_problem(context)
        if problem:
            layout.label(text=problem, icon='ERROR')

        box = layout.box()
        box.label(text="Reference Points")
        for i, name in enumerate("ABC"):
            row = box.row(align=True)
            row.prop(props, f"anchor_{name.lower()}", text=name)
            op = row.operator("strain_morph.pick_anchors", text="", icon='EYEDROPPER')
            op.first, op.single = i, True
        row = box.row(align=True)
        op = row.operator("strain_morph.pick_anchors", text="Pick A, B, C")
        op.first, op.single = 0, False
        row.operator("strain_morph.anchors_from_selection", text="Selection")
        row.operator("strain_morph.anchors_auto", text="Auto")
        row.operator("strain_morph.anchors_clear", text="", icon='X')
        if props.anchor_a < 0 and props.anchor_b < 0 and props.anchor_c < 0:
            box.label(text="Unset (-1): chosen automatically when baking")

        col = layout.column()
        col.prop(props, "frame_start")
        col.prop(props, "frames")
        col.prop(props, "interpolation")
        col.prop(props, "rigid")
        col.prop(props, "space")
        col.prop(props, "resolution")

        if job is not None:
            if hasattr(layout, "progress"):
                layout.progress(factor=job.fraction, type='BAR', text=job.status_line())
            else:
                layout.label(text=job.status_line())
            layout.operator("strain_morph.cancel", text="Cancel", icon='CANCEL')
        else:
            row = layout.row()
            row.scale_y = 1.4
            row.operator("strain_morph.bake", icon='SHAPEKEY_DATA')
        if props.bake_info:
            layout.label(text=props.bake_info, icon='INFO')


classes = (STRAINMORPH_PT_main,)
