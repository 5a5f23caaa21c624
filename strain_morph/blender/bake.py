"""Write solved frames onto the source object as named bakes: shape keys driven by one slider.

Main thread only. A bake named ``"Morph"`` (any name) of ``k`` solved frames makes:

- shape keys ``"Morph 0001"`` ... ``"Morph 00k"``, relative to the Basis; key
  ``i + 1`` holds solved frame ``i``, so ``"Morph 0001"`` is the source itself
  (kept so that every frame, the first included, is exactly the solved one, in
  World space too). Blender appends ``.001`` when a user's key already has the name;
- a custom float property ``obj["Morph"]`` on the object, the slider: 0 is the
  source, 1 the target (range 0-1, library-overridable);
- on each key a driver with a simple expression of that slider ``t``: a hat
  function that is 1 at ``t = i / (k - 1)`` and 0 at the neighbouring frames
  (the first and last keys hold at 1 beyond the ends), so any slider value shows
  the linear blend of the two neighbouring frames. Simple expressions are
  evaluated by Blender itself: no Python auto-run, and they keep working with
  the add-on disabled or uninstalled;
- two LINEAR keyframes on the slider in the object's action, 0 at
  ``frame_start`` and 1 at ``frame_start + k - 1``: playback shows frame ``i``
  at ``frame_start + i``. Retiming, easing, holding or reversing the morph is an
  edit of that one F-curve.

A preview (``inputs.preview``) is a bake named ``"<name> Preview"`` of a few coarse
frames whose slider is keyed over the frames the full bake would take; its record
says it is a preview, and writing the full bake ``"<name>"`` removes it. While a
preview exists, the full bake of its name rests at the source (its slider's F-curve
muted, the slider at 0), so the two do not add up; removing the preview releases it.

Several bakes with different names coexist; a record per bake
(``obj.strain_morph.bakes``) names its keys. Re-baking a name replaces exactly that
bake; :func:`remove_bake` removes its keys, drivers, slider and F-curve. The Basis
and the user's own keys and their animation are never touched.

Writing is all or nothing: the new keys, drivers and keyframes are written first
(under temporary key names); only when all of that succeeded is the previous bake
of that name removed and the new keys renamed. On any error the partly written
bake is taken out again and the previous one is back as it was.

A bake made by an earlier version (keys ``SM_0001`` ... keyframed one by one,
recorded in ``strain_morph["baked_keys"]``) is listed under the name ``"Morph"``;
re-baking or removing ``"Morph"`` removes its keys and their F-curves.

Works with Blender 4.2's ``Action.fcurves`` and with the layered actions of
4.4+/5.0, chosen by capability, not version.
"""

import bpy
import numpy as np

from .. import core
from . import actions, drivers
from .actions import anim_data_is_empty, fcurve_collection, find_fcurve
from .reading import mode_name
from .records import (DEFAULT_NAME, LEGACY_RECORD, bakes, basis_hash, check_name, data_path,
                      key_name, key_names, legacy_keys, record, slider_path, store_settings,
                      summary)

__all__ = ["write_bake", "remove_bake", "bakes", "basis_hash", "key_names", "check_name",
           "record", "data_path", "slider_path", "fcurve_collection", "DEFAULT_NAME"]

#: Key names used while a bake is being written, before its keys get their names.
_TEMPORARY = "Strain Morph (writing) {:04d}"


# ---------------------------------------------------------------------------
# Removing

def _remove_keys(obj, names):
    """Remove shape keys ``names`` of ``obj`` with their drivers and Key-action F-curves."""
    key = obj.data.shape_keys
    if key is None or not names:
        return
    paths = {data_path(n) for n in names}
    ad = key.animation_data
    if ad is not None:
        for fc in [fc for fc in ad.drivers if fc.data_path in paths]:
            ad.drivers.remove(fc)
        fcurves = fcurve_collection(key)
        if fcurves is not None:
            for fc in [fc for fc in fcurves if fc.data_path in paths]:
                fcurves.remove(fc)
    active = obj.active_shape_key
    active = active.name if active is not None and active.name not in names else None
    for n in names:
        obj.shape_key_remove(key.key_blocks[n])
    if active is not None:
        obj.active_shape_key_index = key.key_blocks.find(active)
    if ad is not None and anim_data_is_empty(ad):
        key.animation_data_clear()


#: Name ending of the Key action an earlier version made for its keyframes.
LEGACY_ACTION_SUFFIX = "_StrainMorph"


def _drop_legacy(obj):
    """Remove an earlier version's bake: its keys, their F-curves, its record, and the Key
    action it made when that is left empty."""
    if obj.strain_morph.get(LEGACY_RECORD) is None:
        return
    _remove_keys(obj, legacy_keys(obj))
    del obj.strain_morph[LEGACY_RECORD]
    key = obj.data.shape_keys
    ad = key.animation_data if key is not None else None
    action = ad.action if ad is not None else None
    if (action is not None and action.name.endswith(LEGACY_ACTION_SUFFIX)
            and actions.action_is_empty(action)):
        ad.action = None
        if action.users == 0:
            bpy.data.actions.remove(action)
        if anim_data_is_empty(ad):
            key.animation_data_clear()


def remove_bake(obj, name=DEFAULT_NAME):
    """Remove bake ``name`` from ``obj``: its keys, their drivers, its slider and its F-curve.

    Nothing else changes: other bakes, the Basis, the user's keys and animation
    stay. :class:`core.MorphError` when ``obj`` has no bake of that name.
    """
    if obj is None or obj.type != 'MESH':
        raise core.MorphError("Choose a mesh object to remove a bake from")
    if obj.mode != 'OBJECT':
        raise core.MorphError(f"'{obj.name}' is in {mode_name(obj.mode)}; switch to Object Mode "
                              "to remove a bake")
    if name not in bakes(obj):
        have = ", ".join(f"'{n}'" for n in bakes(obj)) or "none"
        raise core.MorphError(f"'{obj.name}' has no bake named '{name}' (its bakes: {have})")
    props = obj.strain_morph
    rec = record(obj, name)
    held = drivers.full_name(rec)
    _remove_keys(obj, key_names(obj, name))
    if name == DEFAULT_NAME:
        _drop_legacy(obj)
    if rec is not None:
        pass_on = drivers.remove_slider(obj, name, rec.owns_action)
        props.bakes.remove(props.bakes.find(name))
        if pass_on and len(props.bakes):
            props.bakes[0].owns_action = True
    if held is not None:
        drivers.hold(obj, held, False)
    obj.data.update()


# ---------------------------------------------------------------------------
# Writing

class _Undo:
    """What a partly written bake made, and how to take it out again."""

    def __init__(self, obj):
        self.obj = obj
        self.active_index = obj.active_shape_key_index
        self.made_basis = False
        self.made_key_anim = False
        self.keys = []
        self.made_property = None
        self.made_obj_anim = False
        self.made_action = None
        self.made_fcurve = False
        self.saved_keyframes = None
        self.fcurve_path = None

    def rollback(self):
        obj = self.obj
        key = obj.data.shape_keys
        if key is not None and self.keys:
            ad = key.animation_data
            for kb in reversed(self.keys):
                if ad is not None:
                    path = data_path(kb.name)
                    for fc in [fc for fc in ad.drivers if fc.data_path == path]:
                        ad.drivers.remove(fc)
                obj.shape_key_remove(kb)
        if self.made_key_anim and key is not None and key.animation_data is not None:
            key.animation_data_clear()
        if self.made_basis:
            obj.shape_key_clear()
        fc = find_fcurve(obj, self.fcurve_path) if self.fcurve_path else None
        if fc is not None:
            if self.made_fcurve:
                fcurve_collection(obj).remove(fc)
            elif self.saved_keyframes is not None:
                actions.restore_keyframes(fc, self.saved_keyframes)
        if self.made_action is not None:
            obj.animation_data.action = None
            bpy.data.actions.remove(self.made_action)
        if self.made_obj_anim and obj.animation_data is not None:
            obj.animation_data_clear()
        if self.made_property is not None and self.made_property in obj.keys():
            del obj[self.made_property]
        if obj.data.shape_keys is not None:
            obj.active_shape_key_index = min(self.active_index,
                                             len(obj.data.shape_keys.key_blocks) - 1)
        obj.data.update()


def _frame(result, i, to_local):
    """Solved frame ``i`` as (n, 3) float32 in the object's coordinates (one frame at a time)."""
    f = result.frames[i]
    if to_local is None:
        return np.asarray(f, np.float32)
    f = np.asarray(f, np.float64) @ to_local[:3, :3].T + to_local[:3, 3]
    return f.astype(np.float32)


def _check(obj, inputs, result, name):
    """Everything that could refuse the bake, before anything is written."""
    if obj is None or obj.type != 'MESH':
        raise core.MorphError("The source of a bake must be a mesh object")
    if obj.mode != 'OBJECT':
        raise core.MorphError(f"'{obj.name}' is in {mode_name(obj.mode)}; switch to Object Mode "
                              "to bake")
    count = len(result.frames)
    if count < 2:
        raise core.MorphError(f"A bake needs at least 2 frames (the source and the target), "
                              f"not {count}")
    n = len(obj.data.vertices)
    for i in range(count):
        shape = np.shape(result.frames[i])
        if shape != (n, 3):
            raise core.MorphError(f"The solved frames have shape {shape} but '{obj.name}' has "
                                  f"{n} vertices; nothing baked")
        if not np.isfinite(result.frames[i]).all():
            raise core.MorphError(f"Solved frame {i + 1} has coordinates that are not finite; "
                                  "nothing baked")
    key = obj.data.shape_keys
    if key is not None and not key.use_relative:
        raise core.MorphError(f"The shape keys of '{obj.name}' are set to Absolute; switch them "
                              "to Relative to bake")
    expected = inputs.basis_hash
    if expected is not None and basis_hash(obj) != expected:
        raise core.MorphError(f"The Basis of '{obj.name}' changed while the morph was solved; "
                              "nothing baked. Bake again to morph the new shape")
    check_name(obj, name)
    return count


def write_bake(obj, inputs, result):
    """Write ``result`` as bake ``inputs.name`` on ``obj``, replacing that bake only.

    inputs : :class:`job.MorphInputs` the solve was made from (``name``,
    ``frame_start``, ``to_local``, ``basis_hash``, ``settings``); result :
    ``MorphResult`` with ``frames`` (k, n, 3) in the morph space. Frames are
    converted one at a time (no float64 copy of all frames). Raises
    :class:`core.MorphError` when the Basis changed since ``inputs`` were read
    (content hash), the frames do not fit or the name is unusable; on that or any
    other error nothing changes. Returns the created ShapeKeys in frame order.
    """
    name = inputs.name
    count = _check(obj, inputs, result, name)
    frame_start = int(inputs.frame_start)
    span = int(getattr(inputs, "timeline_frames", None) or count)
    previous = key_names(obj, name)
    undo = _Undo(obj)
    try:
        created = _write_new(obj, inputs, result, name, count, frame_start, undo, span)
    except BaseException:
        undo.rollback()
        raise
    # Commit: everything new is in place; drop the previous bake and name the new keys.
    _remove_keys(obj, previous)
    if name == DEFAULT_NAME:
        _drop_legacy(obj)
    for i, kb in enumerate(created):
        kb.name = key_name(name, i)       # Blender renames the drivers' paths with it
    props = obj.strain_morph
    rec = props.bakes.get(name)
    owned = rec.owns_action if rec is not None else False
    if rec is None:
        rec = props.bakes.add()
        rec.name = name
    rec.keys.clear()
    for kb in created:
        rec.keys.add().name = kb.name
    rec.frame_start, rec.frames = frame_start, count
    s = inputs.settings
    rec.target = "" if inputs.target_key else (s.get("target") or "")
    rec.target_key = inputs.target_key or ""
    rec.owns_action = owned or undo.made_action is not None
    rec.preview = bool(getattr(inputs, "preview", False))
    used = getattr(result, "anchors", None)
    used = tuple(int(a) for a in used) if used is not None and len(used) == 3 else None
    rec.info = summary(inputs, created, used)
    store_settings(obj, inputs, created, used)
    held = drivers.full_name(rec)
    if held is not None:
        drivers.hold(obj, held, True)
    else:
        drivers.hold(obj, name, False)
        _remove_preview(obj, name)
    obj.data.update()
    return created


def _remove_preview(obj, name):
    """The full bake ``name`` replaces its preview: remove bake ``"<name> Preview"``, if any."""
    from .inputs import preview_name

    rec = record(obj, preview_name(name))
    if rec is not None and rec.preview:
        remove_bake(obj, rec.name)


def _write_new(obj, inputs, result, name, count, frame_start, undo, span):
    """Add the new bake's keys, drivers, slider and keyframes; record each step in ``undo``."""
    if obj.data.shape_keys is None:
        obj.shape_key_add(name="Basis", from_mix=False)
        undo.made_basis = True
    key = obj.data.shape_keys
    basis = key.reference_key
    to_local = inputs.to_local
    for i in range(count):
        kb = obj.shape_key_add(name=_TEMPORARY.format(i + 1), from_mix=False)
        undo.keys.append(kb)
        kb.data.foreach_set("co", _frame(result, i, to_local).ravel())
        kb.relative_key = basis
        kb.slider_min, kb.slider_max = 0.0, 1.0
        kb.value = 0.0

    undo.fcurve_path = slider_path(name)
    slider = getattr(inputs, "slider", None)
    top = 1.0 if slider is None else float(slider[-1])
    if slider is None:
        description = f"Strain Morph '{name}': 0 is the source, 1 the target; drives its shape keys"
    else:
        description = (f"Strain Morph '{name}': 0 is the source, 1, 2, ... the keys it passes "
                       "through; drives its shape keys")
    if name not in obj.keys():
        obj[name] = 0.0
        undo.made_property = name
        obj.property_overridable_library_set(slider_path(name), True)
    obj.id_properties_ui(name).update(min=0.0, max=top, soft_min=0.0, soft_max=top, default=0.0,
                                      description=description)

    if key.animation_data is None:
        key.animation_data_create()
        undo.made_key_anim = True
    for i, kb in enumerate(undo.keys):
        drivers.add_driver(kb, obj, name, i, count,
                           None if slider is None else drivers.hat_expression(i, slider))

    if obj.animation_data is None:
        obj.animation_data_create()
        undo.made_obj_anim = True
    ad = obj.animation_data
    if ad.action is None:
        ad.action = bpy.data.actions.new(f"{obj.name}Action")
        undo.made_action = ad.action
    fc = find_fcurve(obj, undo.fcurve_path)
    if fc is None:
        fc = actions.new_fcurve(obj, undo.fcurve_path)
        undo.made_fcurve = True
    else:
        undo.saved_keyframes = actions.keyframes_state(fc)
    if slider is None:
        actions.set_linear_keys(fc, frame_start, span)
    else:
        actions.set_keys(fc, inputs.slider_keys)
    return list(undo.keys)
