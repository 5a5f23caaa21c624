"""Settings stored on each source object (``Object.strain_morph``) and the scene.

The panel edits these; the bake operator falls back to them for every option a
script does not pass; a bake writes the settings it used back here, so a file
remembers how its morph was made and a re-bake reproduces it. The running job's
progress is not stored here (it lives in Python, see ``job``), so watching a
solve never marks the file modified.

The two object pickers (``Object.strain_morph_target``, ``Scene.strain_morph_source``)
list meshes only. They are properties of Object and Scene themselves, not of a
PropertyGroup: a PropertyGroup class with a Python callback (get=, update=, poll=)
or method makes the bpy module of Blender 4.2 crash when the interpreter exits,
while a pointer with a module-level poll function attached directly to a type
does not.
"""

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty,
                       IntProperty, PointerProperty, StringProperty)

from ..core.tetrahedralize import DEFAULT_RESOLUTION, MAX_RESOLUTION, MIN_RESOLUTION

INTERPOLATION_ITEMS = [
    ("LINEAR", "Linear", "Blend the strain linearly in time; simple and robust"),
    ("LENGTH", "Length-Preserving",
     "Change lengths linearly in time, which keeps limbs from shrinking mid-way"),
]
RIGID_ITEMS = [
    ("SLERP", "Slerp",
     "Turn the shape by the shortest rotation (quaternion slerp) and move reference point A "
     "in a straight line"),
    ("PAPER", "Axis and Twist",
     "Blend the rotation's axis, angle and twist linearly in time"),
]
VOLUME_ITEMS = [
    ("LINEAR", "Linear",
     "Change each part's volume at a steady rate from the source to the target, so that "
     "nothing swells part way"),
    ("STRAIN", "From Strain",
     "Take the volume the blended strain gives, as in the paper; bending or curling parts "
     "swell part way"),
]
MESHER_ITEMS = [
    ("LATTICE", "Lattice",
     "Cubes of a lattice, a copy of a cube for each separate piece of the shape inside it: the "
     "same volume mesh every time, made in a moment"),
    ("FTETWILD", "fTetWild",
     "A tetrahedral mesh whose boundary follows the surface: seconds longer on the first bake, "
     "and a slightly different mesh each time it is made"),
]
TANGENT_ITEMS = [
    ("SMOOTH", "Smooth",
     "Keep the speed through each key (the slope of the curve through it and its neighbours); "
     "a key that comes early may be passed a little and come back to"),
    ("MONOTONE", "No Overshoot",
     "Never go past a key between keys; slows down harder into a key that comes early"),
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


# ---------------------------------------------------------------------------
# Bake records: one per named bake on an object (written and read by records.py and bake.py)

class StrainMorphBakedKey(bpy.types.PropertyGroup):
    """Name of one shape key made by a bake (so a re-bake replaces exactly these)."""

    name: StringProperty(name="Name", description="Name of a shape key made by this bake")


class StrainMorphBake(bpy.types.PropertyGroup):
    """One named bake on an object: its shape keys, its slider and how it was made."""

    name: StringProperty(
        name="Name", description="Name of the bake, also the name of its slider property")
    keys: CollectionProperty(
        type=StrainMorphBakedKey, name="Shape Keys",
        description="Shape keys of this bake in frame order, the first being the source")
    frame_start: IntProperty(
        name="Start Frame", description="Timeline frame where the slider of this bake is 0")
    frames: IntProperty(
        name="Frames", description="Number of baked frames, counting the source and the target")
    target: StringProperty(
        name="Target", description="Name of the object this bake morphs into, if any")
    target_key: StringProperty(
        name="Target Key", description="Name of the shape key this bake morphs into, if any")
    info: StringProperty(
        name="Summary", description="Summary of the settings this bake used")
    owns_action: BoolProperty(
        name="Owns Action",
        description="Whether the object's action was made for the bakes and goes with the last")
    preview: BoolProperty(
        name="Preview",
        description="Whether this bake is a quick preview, replaced by the full bake of its name")


class StrainMorphSequenceKey(bpy.types.PropertyGroup):
    """One key of a morph through several shapes: a target object or shape key, and its frame."""

    target: StringProperty(
        name="Target", default="",
        description="Name of the mesh object this key takes its shape from (empty: use the "
                    "shape key)")
    target_key: StringProperty(
        name="Shape Key", default="",
        description="A shape key of the source this key takes its shape from instead of an object")
    frame: IntProperty(
        name="Frame", default=20,
        description="Timeline frame where the morph passes through this key exactly")

# ---------------------------------------------------------------------------


class StrainMorphSettings(bpy.types.PropertyGroup):
    """Morph settings of one source object."""

    target_key: StringProperty(
        name="Target Shape Key", default="",
        description="A shape key of the source to morph into instead of a target object; "
                    "the key itself is left as it is")
    name: StringProperty(
        name="Name", default="Morph",
        description="Name of the bake: its keys and its slider property on the source are "
                    "named after it, and bakes with other names are kept")
    use_evaluated: BoolProperty(
        name="Evaluated Target", default=True,
        description="Morph into the target as the viewport shows it (modifiers, armature "
                    "pose, shape keys); off uses its mesh without them")
    anchor_a: IntProperty(name="A", default=-1, min=-1, description=ANCHOR_HELP["A"])
    anchor_b: IntProperty(name="B", default=-1, min=-1, description=ANCHOR_HELP["B"])
    anchor_c: IntProperty(name="C", default=-1, min=-1, description=ANCHOR_HELP["C"])
    frame_start: IntProperty(
        name="Start Frame", default=1,
        description="Timeline frame where the morph starts at the source; until set, the "
                    "scene's start frame")
    frames: IntProperty(
        name="Frames", default=30, min=2, soft_max=500,
        description="Number of baked frames, counting the source and the target")
    interpolation: EnumProperty(
        name="Interpolation", items=INTERPOLATION_ITEMS, default="LINEAR",
        description="How the strain between the source and the target is blended over time")
    rigid: EnumProperty(
        name="Rigid Motion", items=RIGID_ITEMS, default="SLERP",
        description="How the overall rotation and translation are blended over time")
    volume: EnumProperty(
        name="Volume", items=VOLUME_ITEMS, default="LINEAR",
        description="How the volume of each part of the shape changes over time")
    space: EnumProperty(
        name="Space", items=SPACE_ITEMS, default="LOCAL",
        description="Which coordinates are morphed: each mesh's own, or with object transforms")
    mesher: EnumProperty(
        name="Volume Mesh", items=MESHER_ITEMS, default="LATTICE",
        description="How the volume the solver deforms is cut into tetrahedra")
    resolution: IntProperty(
        name="Resolution", default=int(DEFAULT_RESOLUTION), min=int(MIN_RESOLUTION),
        max=int(MAX_RESOLUTION), soft_max=100,
        description="Solver mesh edges along the object's bounding-box diagonal; higher "
                    "follows thin parts better but solves slower")
    bakes: CollectionProperty(
        type=StrainMorphBake, name="Bakes",
        description="The named bakes on this object, each with its own shape keys and slider")
    bake_info: StringProperty(
        name="Last Bake", default="",
        description="Summary of the settings the last bake used")
    use_sequence: BoolProperty(
        name="Through Several Keys", default=False,
        description="Morph & Bake makes one morph through the keys listed here, each at its "
                    "frame, with a velocity that does not stop at the keys")
    sequence_keys: CollectionProperty(
        type=StrainMorphSequenceKey, name="Keys",
        description="The shapes the morph passes through after the source, in order, each at "
                    "its frame")
    tangents: EnumProperty(
        name="Through Keys", items=TANGENT_ITEMS, default="SMOOTH",
        description="How the motion passes through each key of a morph through several keys")
    overshoot: FloatProperty(
        name="Overshoot", default=1.0, min=1.0, soft_max=2.0,
        description="Carry the motion on past the last key: 1.2 adds a fifth of the last "
                    "key's stretch of frames, moving as it was moving there")


def get_anchors(props):
    """(a, b, c) ints of a :class:`StrainMorphSettings`, -1 where unset."""
    return (props.anchor_a, props.anchor_b, props.anchor_c)


def set_anchors(props, values):
    """Set A, B, C of a :class:`StrainMorphSettings` from three ints (-1 = unset)."""
    props.anchor_a, props.anchor_b, props.anchor_c = (int(v) for v in values)


def is_mesh_object(_owner, obj):
    """Poll of the object pickers: meshes only."""
    return obj.type == 'MESH'


classes = (StrainMorphBakedKey, StrainMorphBake, StrainMorphSequenceKey, StrainMorphSettings)


def effective_frame_start(props, scene):
    """The start frame of a bake: the object's setting once set, else the scene's start."""
    return props.frame_start if props.is_property_set("frame_start") else scene.frame_start


def attach():
    """Add the pointer properties to Object and Scene (after the classes are registered)."""
    bpy.types.Object.strain_morph = PointerProperty(
        type=StrainMorphSettings, name="Strain Morph",
        description="Strain Morph settings of this object")
    bpy.types.Object.strain_morph_target = PointerProperty(
        type=bpy.types.Object, name="Target", poll=is_mesh_object,
        description="The mesh to morph into; leave empty to use the other selected mesh")
    bpy.types.Scene.strain_morph_source = PointerProperty(
        type=bpy.types.Object, name="Source", poll=is_mesh_object,
        description="The mesh that morphs (and receives the shape keys); leave empty to use "
                    "the active object")


def detach():
    """Remove what :func:`attach` added (before the classes are unregistered)."""
    del bpy.types.Scene.strain_morph_source
    del bpy.types.Object.strain_morph_target
    del bpy.types.Object.strain_morph
