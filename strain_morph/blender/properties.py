"""Settings stored on each source object (``Object.strain_morph``) and the scene.

The panel edits these; the bake operator falls back to them for every option a
script does not pass; a bake writes the settings it used back here, so a file
remembers how its morph was made and a re-bake reproduces it.
"""

import bpy
from bpy.props import (CollectionProperty, EnumProperty, FloatProperty, IntProperty,
                       PointerProperty, StringProperty)

INTERPOLATION_ITEMS = [
    ("LINEAR", "Linear",
     "Blend the strain linearly in time (paper eq. 4); simple and robust"),
    ("LENGTH", "Length-Preserving",
     "Blend stretches so lengths change linearly in time (paper eq. 20-22); keeps limbs from "
     "shrinking mid-way"),
]
RIGID_ITEMS = [
    ("SLERP", "Slerp",
     "Turn the shape by the shortest rotation (quaternion slerp) and move reference point A "
     "in a straight line"),
    ("PAPER", "Paper",
     "Interpolate the paper's axis, angle and twist linearly (eq. 9-12)"),
]
SPACE_ITEMS = [
    ("LOCAL", "Local",
     "Use each mesh's own coordinates, like Join as Shapes: a copy moved aside for editing "
     "morphs in place"),
    ("WORLD", "World",
     "Include the object transforms: the morph ends exactly where the target object is"),
]

ANCHOR_HELP = {
    "A": ("Reference vertex A, the origin of the morph's rigid frame (-1 = automatic); "
          "pick a vertex near the centre of the shape, such as on the torso"),
    "B": ("Reference vertex B, which sets the frame's first axis from A (-1 = automatic); "
          "pick a vertex far from A along the shape's longest natural axis, such as the head or the tail"),
    "C": ("Reference vertex C, which sets the frame's second axis (-1 = automatic); "
          "pick a vertex far from A along the shape's second natural axis, well away from "
          "the line through A and B"),
}


class StrainMorphBakedKey(bpy.types.PropertyGroup):
    """Name of one shape key made by the last bake (so a re-bake replaces exactly these)."""

    name: StringProperty(name="Name", description="Name of a shape key made by the last bake")


class StrainMorphSettings(bpy.types.PropertyGroup):
    """Morph settings of one source object."""

    target: PointerProperty(
        type=bpy.types.Object, name="Target",
        description="The mesh to morph into; leave empty to use the other selected mesh")
    anchor_a: IntProperty(name="A", default=-1, min=-1, description=ANCHOR_HELP["A"])
    anchor_b: IntProperty(name="B", default=-1, min=-1, description=ANCHOR_HELP["B"])
    anchor_c: IntProperty(name="C", default=-1, min=-1, description=ANCHOR_HELP["C"])
    frame_start: IntProperty(
        name="Start Frame", default=1,
        description="Timeline frame of the first baked shape key, which is the source itself")
    frames: IntProperty(
        name="Frames", default=30, min=2, soft_max=500,
        description="Number of baked frames, counting the source and the target")
    interpolation: EnumProperty(
        name="Interpolation", items=INTERPOLATION_ITEMS, default="LINEAR",
        description="How the strain between the source and the target is blended over time")
    rigid: EnumProperty(
        name="Rigid Motion", items=RIGID_ITEMS, default="SLERP",
        description="How the overall rotation and translation are blended over time")
    space: EnumProperty(
        name="Space", items=SPACE_ITEMS, default="LOCAL",
        description="Which coordinates are morphed: each mesh's own, or with object transforms")
    resolution: IntProperty(
        name="Resolution", default=20, min=2, max=1000, soft_max=100,
        description="Solver mesh edges along the object's bounding-box diagonal; higher "
                    "follows thin parts better but solves slower")
    baked_keys: CollectionProperty(
        type=StrainMorphBakedKey, name="Baked Keys",
        description="Shape keys made by the last bake, replaced by the next bake")
    bake_info: StringProperty(
        name="Last Bake", default="",
        description="Summary of the settings the last bake used")
    # Written by the running job's modal timer and reset when it ends. No class here has
    # Python callbacks (get=, update=, poll=) or methods: with any of them registered, even
    # once, the bpy module of Blender 4.2 crashes when the interpreter exits.
    job_progress: FloatProperty(
        name="Progress", subtype='FACTOR', min=0.0, max=1.0, default=0.0,
        description="Progress of the running solve for this object, 0 when none runs")
    job_status: StringProperty(
        name="Status", default="",
        description="What the running solve for this object is doing, empty when none runs")


def get_anchors(props):
    """(a, b, c) ints of a :class:`StrainMorphSettings`, -1 where unset."""
    return (props.anchor_a, props.anchor_b, props.anchor_c)


def set_anchors(props, values):
    """Set A, B, C of a :class:`StrainMorphSettings` from three ints (-1 = unset)."""
    props.anchor_a, props.anchor_b, props.anchor_c = (int(v) for v in values)


class StrainMorphSceneSettings(bpy.types.PropertyGroup):
    """Scene-wide choice of the source object."""

    source: PointerProperty(
        type=bpy.types.Object, name="Source",
        description="The mesh that morphs (and receives the shape keys); leave empty to use "
                    "the active object")


classes = (StrainMorphBakedKey, StrainMorphSettings, StrainMorphSceneSettings)


def attach():
    """Add the pointer properties to Object and Scene (after the classes are registered)."""
    bpy.types.Object.strain_morph = PointerProperty(
        type=StrainMorphSettings, name="Strain Morph",
        description="Strain Morph settings of this object")
    bpy.types.Scene.strain_morph = PointerProperty(
        type=StrainMorphSceneSettings, name="Strain Morph",
        description="Strain Morph choice of source object")


def detach():
    """Remove what :func:`attach` added (before the classes are unregistered)."""
    del bpy.types.Scene.strain_morph
    del bpy.types.Object.strain_morph
