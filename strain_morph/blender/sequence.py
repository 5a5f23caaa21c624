"""A bake through several keys: one morph from the source through targets at their frames.

Each key is a mesh object (as seen) or a shape key of the source, at a timeline frame. The
solve is ``core.morph_sequence`` (velocity continuous at every key); the bake has one shape
key per timeline frame from the source's frame to the last key's (and past it with an
overshoot), and its slider runs from 0 (the source) to K - 1 (the last key), the integers
being the keys, keyed LINEAR at the keys' frames: the evaluated mesh at a key's frame is that
key's shape, and at every frame the solved frame. An overshoot of 1.2 carries the motion on
for a fifth of the last key's stretch of frames, the slider going to K - 1 + 0.2.

The Keys sub-panel edits ``Object.strain_morph.sequence_keys``; with "Through Several Keys"
on, the panel's Morph & Bake runs :class:`STRAINMORPH_OT_bake_sequence`.
"""

import dataclasses

import bpy
import numpy as np
from bpy.props import CollectionProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from .. import core
from .inputs import gather
from .operators import BakeOptions, _JobModal, _object
from .properties import TANGENT_ITEMS, effective_frame_start
from .selection import context_problem, context_source, poll_fail


def slider_values(key_frames, frames):
    """The slider value (0 at the first key, k at key k) at each timeline frame of ``frames``:
    linear between consecutive keys, carried on at the last segment's rate beyond it."""
    key_frames = np.asarray(key_frames, float)
    frames = np.asarray(frames, float)
    K = len(key_frames)
    out = np.interp(frames, key_frames, np.arange(K, dtype=float))
    past = frames > key_frames[-1]
    out[past] = (K - 1) + (frames[past] - key_frames[-1]) / (key_frames[-1] - key_frames[-2])
    return out


def gather_sequence(source, targets, key_frames, *, name="Morph", frame_start=1, anchors=None,
                    interpolation="LINEAR", rigid="SLERP", volume="LINEAR", space="LOCAL",
                    resolution=None, use_evaluated=True, overshoot=1.0, tangents="SMOOTH",
                    mesher="LATTICE"):
    """Validate a morph of ``source`` through ``targets`` and copy its inputs out of Blender.

    targets : the keys after the source, in order: each a mesh object (read as seen unless
    ``use_evaluated`` is False) or the name (str) of a shape key of ``source``; key_frames : one
    timeline frame per target, strictly increasing and after ``frame_start`` (the source's
    frame); overshoot : >= 1, how far past the last key the morph goes, in units of the last
    key's stretch of frames (1: it ends at the last key); tangents : "SMOOTH" | "MONOTONE"
    (``core.morph_sequence``'s ``tangents``). The other arguments are
    ``inputs.gather``'s; every target is checked against the source as a pair is. Returns
    :class:`inputs.MorphInputs` with ``keys``, ``key_times``, ``slider`` and ``slider_keys``.
    Raises :class:`core.MorphError`; reads only.
    """
    targets = list(targets)
    if not targets:
        raise core.MorphError("Add at least one key to morph through")
    try:
        key_frames = [int(f) for f in key_frames]
    except (TypeError, ValueError) as exc:
        raise core.MorphError("Give one whole frame number per key") from exc
    if len(key_frames) != len(targets):
        raise core.MorphError(f"{len(key_frames)} key frames for {len(targets)} keys; give one "
                              "frame per key")
    frame_start = int(frame_start)
    times = [frame_start] + key_frames
    for k in range(1, len(times)):
        if times[k] <= times[k - 1]:
            before = "the start frame" if k == 1 else f"key {k - 1}"
            raise core.MorphError(f"Key {k} is at frame {times[k]}, not after {before} "
                                  f"({times[k - 1]}); the keys' frames must increase")
    tangents = str(tangents).upper()
    if tangents not in ("SMOOTH", "MONOTONE"):
        raise core.MorphError(f"Through Keys must be SMOOTH or MONOTONE, not {tangents!r}")
    try:
        overshoot = float(overshoot)
    except (TypeError, ValueError) as exc:
        raise core.MorphError("The overshoot must be a number of at least 1") from exc
    if not (np.isfinite(overshoot) and overshoot >= 1.0):
        raise core.MorphError(f"The overshoot must be at least 1 (1: end at the last key), "
                              f"not {overshoot:g}")
    parts, labels = [], []
    for k, item in enumerate(targets, 1):
        if isinstance(item, str):
            obj, key = None, item
        else:
            obj, key = item, None
        if obj is None and not key:
            raise core.MorphError(f"Key {k} has neither a target object nor a shape key")
        try:
            part = gather(source, obj, target_key=key, name=name, frame_start=frame_start,
                          frames=2, anchors=anchors, interpolation=interpolation, rigid=rigid,
                          volume=volume, space=space, resolution=resolution,
                          use_evaluated=use_evaluated, mesher=mesher)
        except core.MorphError as e:
            raise core.MorphError(f"Key {k}: {e}") from e
        parts.append(part)
        labels.append(f"key '{key}'" if key else f"'{obj.name}'")
    first = parts[0]
    last_frame = times[-1] + int(round((overshoot - 1.0) * (times[-1] - times[-2])))
    frames = np.arange(frame_start, last_frame + 1)
    slider = slider_values(times, frames)
    slider_keys = [(float(f), float(k)) for k, f in enumerate(times)]
    if last_frame > times[-1]:
        slider_keys.append((float(last_frame), float(slider[-1])))
    settings = dict(first.settings, frames=len(frames), sequence=labels, tangents=tangents,
                    target=parts[-1].settings.get("target"), target_key="")
    warnings = list(dict.fromkeys(w for p in parts for w in p.warnings))
    return dataclasses.replace(
        first, target=parts[-1].target, target_name=parts[-1].target_name,
        keys=[first.source] + [p.target for p in parts],
        key_times=np.array(times, float), times=frames.astype(float), slider=slider,
        slider_keys=slider_keys, settings=settings, warnings=warnings, target_key=None,
        tangents=tangents.lower())


class StrainMorphKeyArgument(bpy.types.PropertyGroup):
    """One key given to the operator by a script: ``{"name": ..., "frame": ...}``."""

    name: StringProperty(
        name="Name", default="",
        description="A shape key of the source, or else a mesh object, this key takes its "
                    "shape from")
    frame: IntProperty(
        name="Frame", default=20,
        description="Timeline frame where the morph passes through this key exactly")


def _key_target(source, name):
    """The target a script named: the source's shape key ``name``, else the object ``name``."""
    key = source.data.shape_keys if source is not None and source.type == 'MESH' else None
    if key is not None and name in key.key_blocks:
        return name
    obj = bpy.data.objects.get(name)
    if obj is None:
        raise core.MorphError(f"There is no shape key of the source nor an object named '{name}'")
    return obj


class STRAINMORPH_OT_bake_sequence(BakeOptions, _JobModal, bpy.types.Operator):
    """Morph the source through several keys, each at its frame, and bake it as one bake"""

    bl_idname = "strain_morph.bake_sequence"
    bl_label = "Strain Morph: Morph & Bake Through Keys"
    bl_options = {'UNDO'}

    targets: CollectionProperty(
        type=StrainMorphKeyArgument, name="Keys", options={'SKIP_SAVE'},
        description="The keys after the source, each a shape key of the source or a mesh "
                    "object, by name, with its frame; empty uses the panel's list")
    overshoot: FloatProperty(
        name="Overshoot", options={'SKIP_SAVE'}, default=1.0, min=1.0,
        description="How far past the last key the morph goes, in units of the last key's "
                    "stretch of frames (1: it ends at the last key)")
    tangents: EnumProperty(
        name="Through Keys", options={'SKIP_SAVE'}, items=TANGENT_ITEMS, default="SMOOTH",
        description="How the motion passes through each key")

    @classmethod
    def poll(cls, context):
        # as the pair's bake: a script may name the source explicitly
        problem = context_problem(context, check_pair=False)
        if problem is not None and bpy.app.background and context_source(context) is None:
            problem = None
        return True if problem is None else poll_fail(cls, problem)

    def _inputs(self, context):
        source, props, anchors, frame_start = self._source_and_start(context)
        targets, frames = [], []
        if len(self.targets):
            for item in self.targets:
                targets.append(_key_target(source, item.name))
                frames.append(item.frame)
        elif props is not None:
            for item in props.sequence_keys:
                targets.append(item.target_key if item.target_key and not item.target else
                               (_object(item.target, "target object") if item.target else None))
                frames.append(item.frame)
        return gather_sequence(source, targets, frames, frame_start=frame_start, anchors=anchors,
                               overshoot=self._value(props, "overshoot"),
                               tangents=self._value(props, "tangents"), **self._options(props))


class STRAINMORPH_OT_sequence_add(bpy.types.Operator):
    """Add a key to the list the morph passes through"""

    bl_idname = "strain_morph.sequence_add"
    bl_label = "Add Key"
    bl_options = {'UNDO', 'INTERNAL'}

    def execute(self, context):
        source = context_source(context)
        if source is None or source.type != 'MESH':
            self.report({'ERROR'}, "Make a mesh the active object")
            return {'CANCELLED'}
        props = source.strain_morph
        keys = props.sequence_keys
        start = effective_frame_start(props, context.scene)
        last = keys[-1].frame if len(keys) else start
        item = keys.add()
        item.frame = last + max(props.frames - 1, 1)
        return {'FINISHED'}


class STRAINMORPH_OT_sequence_remove(bpy.types.Operator):
    """Remove this key from the list the morph passes through"""

    bl_idname = "strain_morph.sequence_remove"
    bl_label = "Remove Key"
    bl_options = {'UNDO', 'INTERNAL'}

    index: IntProperty(name="Index", default=0, min=0,
                       description="Position of the key in the list, 0 for the first")

    def execute(self, context):
        source = context_source(context)
        keys = source.strain_morph.sequence_keys if source is not None and \
            source.type == 'MESH' else None
        if keys is None or self.index >= len(keys):
            self.report({'ERROR'}, "There is no such key in the list")
            return {'CANCELLED'}
        keys.remove(self.index)
        return {'FINISHED'}


class STRAINMORPH_PT_sequence(bpy.types.Panel):
    """The keys a morph passes through after the source, each at its frame"""

    bl_idname = "STRAINMORPH_PT_sequence"
    bl_label = "Through Several Keys"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "Strain Morph"
    bl_parent_id = "STRAINMORPH_PT_main"
    bl_options = {'DEFAULT_CLOSED'}

    @classmethod
    def poll(cls, context):
        source = context_source(context)
        return source is not None and source.type == 'MESH'

    def draw_header(self, context):
        self.layout.prop(context_source(context).strain_morph, "use_sequence", text="")

    def draw(self, context):
        layout = self.layout
        source = context_source(context)
        props = source.strain_morph
        layout.active = props.use_sequence
        shape_keys = source.data.shape_keys
        col = layout.column(align=True)
        col.label(text=bpy.app.translations.pgettext_iface("Source at frame {}").format(
            effective_frame_start(props, context.scene)), translate=False)
        for i, item in enumerate(props.sequence_keys):
            row = col.row(align=True)
            if not item.target_key:
                row.prop_search(item, "target", bpy.data, "objects", text="")
            if shape_keys is not None and not item.target:
                row.prop_search(item, "target_key", shape_keys, "key_blocks", text="",
                                icon='SHAPEKEY_DATA')
            row.prop(item, "frame", text="")
            row.operator("strain_morph.sequence_remove", text="", icon='X').index = i
        layout.operator("strain_morph.sequence_add", icon='ADD')
        layout.prop(props, "tangents")
        layout.prop(props, "overshoot")


classes = (StrainMorphKeyArgument, STRAINMORPH_OT_bake_sequence, STRAINMORPH_OT_sequence_add,
           STRAINMORPH_OT_sequence_remove, STRAINMORPH_PT_sequence)
