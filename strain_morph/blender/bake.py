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

import hashlib

import bpy
import numpy as np

from .. import core
from .properties import set_anchors
from .reading import mode_name

DEFAULT_NAME = "Morph"
#: Longest bake name: key names (at most 63 bytes) add " 0001".
MAX_NAME = 58
#: Name of the slider variable in the drivers' expressions.
VARIABLE = "t"
#: Key names used while a bake is being written, before its keys get their names.
_TEMPORARY = "Strain Morph (writing) {:04d}"
#: Where an earlier version recorded its (single, unnamed) bake.
LEGACY_RECORD = "baked_keys"

_LINEAR = None


def basis_hash(obj):
    """Content hash of ``obj``'s Basis: its reference shape key, or its vertices without keys.

    Hex sha256 of the vertex count and the coordinates as float32 bytes; a bake
    compares it with the hash taken when its inputs were read, so a Basis edited
    during the solve is never overwritten by stale keys.
    """
    mesh = obj.data
    key = mesh.shape_keys
    n = len(mesh.vertices)
    co = np.empty(n * 3, np.float32)
    if key is not None and key.reference_key is not None and len(key.reference_key.data) == n:
        key.reference_key.data.foreach_get("co", co)
    else:
        mesh.vertices.foreach_get("co", co)
    h = hashlib.sha256()
    h.update(np.int64(n).tobytes())
    h.update(co.tobytes())
    return h.hexdigest()


def _linear():
    global _LINEAR
    if _LINEAR is None:
        _LINEAR = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items["LINEAR"].value
    return _LINEAR


# ---------------------------------------------------------------------------
# Names and paths

def key_name(name, i):
    """Name of key ``i`` (0-based frame index) of bake ``name``: ``"Morph 0001"`` for i = 0."""
    return f"{name} {i + 1:04d}"


def data_path(name):
    """The F-curve data path of shape key ``name``'s value on its Key datablock."""
    return 'key_blocks["{}"].value'.format(bpy.utils.escape_identifier(name))


def slider_path(name):
    """The data path of bake ``name``'s slider on the object: ``'["Morph"]'``."""
    return '["{}"]'.format(bpy.utils.escape_identifier(name))


def driver_expression(i, count):
    """Simple expression of the slider ``t`` giving the weight of key ``i`` of ``count``.

    A hat of width ``1 / (count - 1)`` around ``t = i / (count - 1)``; the first
    and last keys stay at 1 beyond the ends. Only min, max, abs and arithmetic:
    Blender's simple-expression evaluator runs it without Python.
    """
    m = count - 1
    t = VARIABLE
    if i == 0:
        return f"min(1, max(0, 1 - {t}*{m}))"
    if i == m:
        return f"min(1, max(0, {t}*{m} - {m - 1}))"
    return f"max(0, 1 - abs({t}*{m} - {i}))"


def hat_expression(i, values):
    """Simple expression of the slider ``t`` giving the weight of key ``i`` when the baked
    frames sit at the slider values ``values`` (increasing; a morph through several keys,
    whose frames are evenly spaced between consecutive keys but not over the whole slider).
    A hat that is 1 at ``values[i]`` and 0 at its neighbours; the ends hold at 1 beyond."""
    m = len(values) - 1
    t = VARIABLE
    v = [repr(float(x)) for x in values]
    if i == 0:
        return f"min(1, max(0, ({v[1]} - {t})/({v[1]} - {v[0]})))"
    if i == m:
        return f"min(1, max(0, ({t} - {v[m - 1]})/({v[m]} - {v[m - 1]})))"
    return (f"max(0, min(({t} - {v[i - 1]})/({v[i]} - {v[i - 1]}), "
            f"({v[i + 1]} - {t})/({v[i + 1]} - {v[i]})))")


def check_name(obj, name):
    """``name`` as a bake name for ``obj``, or :class:`core.MorphError` saying why not."""
    if not isinstance(name, str):
        raise core.MorphError(f"The bake name must be text, not {type(name).__name__}")
    if not name.strip():
        raise core.MorphError("Give the bake a name (it names its slider and its shape keys)")
    if name != name.strip():
        raise core.MorphError(f"The bake name {name!r} starts or ends with a space; remove it")
    if len(name.encode("utf-8")) > MAX_NAME:
        raise core.MorphError(f"The bake name {name!r} is too long: at most {MAX_NAME} "
                              "characters (its shape keys add a frame number)")
    rna = obj.bl_rna.properties.get(name)
    if rna is not None and rna.is_runtime:     # an add-on's property (stored as custom data)
        raise core.MorphError(f"'{name}' is a property an add-on keeps on objects; choose "
                              "another bake name")
    if name in obj.keys() and record(obj, name) is None:
        raise core.MorphError(f"'{obj.name}' already has a custom property '{name}' that is not "
                              "a Strain Morph bake; choose another bake name")
    return name


# ---------------------------------------------------------------------------
# Animation data of both action systems

def _channelbag(action, anim_data, ensure=False):
    """The F-curve collection of ``anim_data``'s slot in a layered action (4.4+), or None."""
    from bpy_extras import anim_utils

    slot = getattr(anim_data, "action_slot", None)
    if slot is None:
        return None
    if ensure:
        bag = anim_utils.action_ensure_channelbag_for_slot(action, slot)
    else:
        bag = anim_utils.action_get_channelbag_for_slot(action, slot)
    return None if bag is None else bag.fcurves


def fcurve_collection(id_data, ensure=False):
    """The F-curves of ``id_data``'s action (for its slot in a layered action), or None."""
    ad = id_data.animation_data
    if ad is None or ad.action is None:
        return None
    action = ad.action
    if hasattr(action, "fcurves"):  # legacy actions: Blender 4.2, 4.3
        return action.fcurves
    return _channelbag(action, ad, ensure=ensure)


def _find_fcurve(id_data, path):
    fcurves = fcurve_collection(id_data)
    return None if fcurves is None else fcurves.find(path)


def _new_fcurve(id_data, path):
    """The F-curve of ``path`` in ``id_data``'s (assigned) action, made if missing."""
    action = id_data.animation_data.action
    if hasattr(action, "fcurve_ensure_for_datablock"):  # layered actions: 4.4+, 5.0
        return action.fcurve_ensure_for_datablock(id_data, path)
    fc = action.fcurves.find(path)
    return fc if fc is not None else action.fcurves.new(path)


def _action_is_empty(action):
    if hasattr(action, "fcurves"):
        return len(action.fcurves) == 0
    for layer in action.layers:
        for strip in layer.strips:
            for bag in getattr(strip, "channelbags", ()):
                if len(bag.fcurves):
                    return False
    return True


def _anim_data_is_empty(ad):
    return ad.action is None and len(ad.drivers) == 0 and len(ad.nla_tracks) == 0


#: Keyframe fields saved and restored when a re-bake fails after resetting the slider.
_KEYFRAME_FIELDS = (("co", 2), ("handle_left", 2), ("handle_right", 2), ("interpolation", 1),
                    ("easing", 1), ("handle_left_type", 1), ("handle_right_type", 1),
                    ("type", 1), ("back", 1), ("amplitude", 1), ("period", 1))


def _keyframes_state(fc):
    n = len(fc.keyframe_points)
    state = {}
    for field_name, width in _KEYFRAME_FIELDS:
        prop = bpy.types.Keyframe.bl_rna.properties[field_name]
        dtype = np.float32 if prop.type == 'FLOAT' else np.int32
        buf = np.empty(n * width, dtype)
        fc.keyframe_points.foreach_get(field_name, buf)
        state[field_name] = buf
    return n, state, fc.extrapolation


def _restore_keyframes(fc, saved):
    n, state, extrapolation = saved
    fc.keyframe_points.clear()
    fc.keyframe_points.add(n)
    for field_name, _ in _KEYFRAME_FIELDS:
        fc.keyframe_points.foreach_set(field_name, state[field_name])
    fc.extrapolation = extrapolation
    fc.update()


def _set_linear_keys(fc, frame_start, count):
    """Two LINEAR keyframes: 0 at ``frame_start``, 1 at the last frame; constant beyond."""
    fc.keyframe_points.clear()
    fc.keyframe_points.add(2)
    fc.keyframe_points.foreach_set(
        "co", [float(frame_start), 0.0, float(frame_start + count - 1), 1.0])
    fc.keyframe_points.foreach_set("interpolation", [_linear()] * 2)
    fc.extrapolation = 'CONSTANT'
    fc.update()


def _set_keys(fc, points):
    """LINEAR keyframes at ``points`` ((frame, value) pairs); constant beyond."""
    fc.keyframe_points.clear()
    fc.keyframe_points.add(len(points))
    fc.keyframe_points.foreach_set("co", [float(x) for p in points for x in p])
    fc.keyframe_points.foreach_set("interpolation", [_linear()] * len(points))
    fc.extrapolation = 'CONSTANT'
    fc.update()


def _add_driver(kb, obj, name, i, count, expression=None):
    """Drive ``kb.value`` by bake ``name``'s slider on ``obj`` (key ``i`` of ``count``, or the
    given ``expression``)."""
    fc = kb.driver_add("value")
    driver = fc.driver
    driver.type = 'SCRIPTED'
    while driver.variables:
        driver.variables.remove(driver.variables[0])
    var = driver.variables.new()
    var.name = VARIABLE
    var.type = 'SINGLE_PROP'
    target = var.targets[0]
    target.id_type = 'OBJECT'
    target.id = obj
    target.data_path = slider_path(name)
    driver.expression = expression or driver_expression(i, count)
    return fc


# ---------------------------------------------------------------------------
# Reading bakes

def record(obj, name):
    """The record (``StrainMorphBake``) of bake ``name`` on ``obj``, or None."""
    props = getattr(obj, "strain_morph", None)
    return None if props is None else props.bakes.get(name)


def _legacy_keys(obj):
    """Existing shape keys recorded by an earlier version's bake on ``obj``, in frame order."""
    key = obj.data.shape_keys if obj.type == 'MESH' else None
    raw = obj.strain_morph.get(LEGACY_RECORD)
    if key is None or not raw:
        return []
    names = [item.get("name") for item in raw]
    return [n for n in names if isinstance(n, str) and n in key.key_blocks]


def bakes(obj):
    """Names of the bakes on ``obj``, in the order they were first made."""
    names = [r.name for r in obj.strain_morph.bakes]
    if DEFAULT_NAME not in names and _legacy_keys(obj):
        names.insert(0, DEFAULT_NAME)
    return names


def _driven_keys(obj, name):
    """Names of the shape keys whose value is driven by bake ``name``'s slider on ``obj``."""
    key = obj.data.shape_keys
    if key is None or key.animation_data is None:
        return []
    by_path = {data_path(kb.name): kb.name for kb in key.key_blocks}
    path = slider_path(name)
    out = []
    for fc in key.animation_data.drivers:
        kb_name = by_path.get(fc.data_path)
        if kb_name is None:
            continue
        for var in fc.driver.variables:
            t = var.targets[0]
            if var.type == 'SINGLE_PROP' and t.id == obj and t.data_path == path:
                out.append(kb_name)
                break
    return out


def key_names(obj, name=DEFAULT_NAME):
    """Names of the shape keys of bake ``name`` on ``obj`` that exist, in frame order.

    The recorded keys, then any other key driven by the bake's slider (a key
    renamed by the user); an earlier version's keys for ``"Morph"``.
    """
    key = obj.data.shape_keys if obj.type == 'MESH' else None
    if key is None:
        return []
    rec = record(obj, name)
    names = [k.name for k in rec.keys if k.name in key.key_blocks] if rec is not None else []
    if rec is not None:
        names += [n for n in _driven_keys(obj, name) if n not in names]
    if name == DEFAULT_NAME:
        names += [n for n in _legacy_keys(obj) if n not in names]
    return names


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
    if ad is not None and _anim_data_is_empty(ad):
        key.animation_data_clear()


def _remove_slider(obj, name, owns_action):
    """Remove bake ``name``'s slider F-curve and property; the action too if it is left empty
    and the bakes made it. Returns whether another bake must now own the action."""
    fcurves = fcurve_collection(obj)
    if fcurves is not None:
        fc = fcurves.find(slider_path(name))
        if fc is not None:
            fcurves.remove(fc)
    if name in obj.keys():
        del obj[name]
    ad = obj.animation_data
    if not owns_action or ad is None or ad.action is None:
        return False
    action = ad.action
    if not _action_is_empty(action):
        return True
    ad.action = None
    if action.users == 0:
        bpy.data.actions.remove(action)
    if _anim_data_is_empty(ad):
        obj.animation_data_clear()
    return False


#: Name ending of the Key action an earlier version made for its keyframes.
LEGACY_ACTION_SUFFIX = "_StrainMorph"


def _drop_legacy(obj):
    """Remove an earlier version's bake: its keys, their F-curves, its record, and the Key
    action it made when that is left empty."""
    if obj.strain_morph.get(LEGACY_RECORD) is None:
        return
    _remove_keys(obj, _legacy_keys(obj))
    del obj.strain_morph[LEGACY_RECORD]
    key = obj.data.shape_keys
    ad = key.animation_data if key is not None else None
    action = ad.action if ad is not None else None
    if (action is not None and action.name.endswith(LEGACY_ACTION_SUFFIX)
            and _action_is_empty(action)):
        ad.action = None
        if action.users == 0:
            bpy.data.actions.remove(action)
        if _anim_data_is_empty(ad):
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
    held = _full_name(rec)
    _remove_keys(obj, key_names(obj, name))
    if name == DEFAULT_NAME:
        _drop_legacy(obj)
    if rec is not None:
        pass_on = _remove_slider(obj, name, rec.owns_action)
        props.bakes.remove(props.bakes.find(name))
        if pass_on and len(props.bakes):
            props.bakes[0].owns_action = True
    if held is not None:
        _hold(obj, held, False)
    obj.data.update()


def _full_name(rec):
    """The name of the full bake a preview record stands in for, or None for a full bake."""
    from .inputs import PREVIEW_SUFFIX

    if rec is None or not rec.preview or not rec.name.endswith(PREVIEW_SUFFIX):
        return None
    return rec.name[:-len(PREVIEW_SUFFIX)]


def _hold(obj, name, hold):
    """While its preview exists, bake ``name`` rests at the source: its slider's F-curve is
    muted and the slider 0 (the two would add up otherwise); released, it plays again."""
    rec = record(obj, name)
    if rec is None or rec.preview:
        return
    fc = _find_fcurve(obj, slider_path(name))
    if fc is not None:
        fc.mute = hold
    if hold and name in obj.keys():
        obj[name] = 0.0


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
        fc = _find_fcurve(obj, self.fcurve_path) if self.fcurve_path else None
        if fc is not None:
            if self.made_fcurve:
                fcurve_collection(obj).remove(fc)
            elif self.saved_keyframes is not None:
                _restore_keyframes(fc, self.saved_keyframes)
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
    held = _full_name(rec)
    if held is not None:
        _hold(obj, held, True)
    else:
        _hold(obj, name, False)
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
        _add_driver(kb, obj, name, i, count,
                    None if slider is None else hat_expression(i, slider))

    if obj.animation_data is None:
        obj.animation_data_create()
        undo.made_obj_anim = True
    ad = obj.animation_data
    if ad.action is None:
        ad.action = bpy.data.actions.new(f"{obj.name}Action")
        undo.made_action = ad.action
    fc = _find_fcurve(obj, undo.fcurve_path)
    if fc is None:
        fc = _new_fcurve(obj, undo.fcurve_path)
        undo.made_fcurve = True
    else:
        undo.saved_keyframes = _keyframes_state(fc)
    if slider is None:
        _set_linear_keys(fc, frame_start, span)
    else:
        _set_keys(fc, inputs.slider_keys)
    return list(undo.keys)


def store_settings(obj, inputs, created, used_anchors=None):
    """Write the settings the bake used into ``obj.strain_morph`` (shown by the panel).

    ``used_anchors`` is the solver's choice when the bake chose A, B, C
    automatically: it is stored so the panel shows it and a re-bake reproduces it.
    """
    s = inputs.settings
    props = obj.strain_morph
    # the Target field is the user's: left as it is (empty means "the other selected mesh"),
    # so the next bake follows the selection; the bake's own record names its target
    sequence = bool(s.get("sequence"))  # a morph through keys keeps the pair's target key, frames
    props.name = s.get("name", inputs.name)
    if not sequence:
        props.target_key = inputs.target_key or ""
    if "use_evaluated" in s:
        props.use_evaluated = s["use_evaluated"]
    if inputs.anchors is None and used_anchors is not None:
        set_anchors(props, used_anchors)
    else:
        set_anchors(props, s["anchors"])
    if not sequence:
        props.frames = s["frames"]
    props.frame_start = s["frame_start"]
    props.interpolation = s["interpolation"]
    props.rigid = s["rigid"]
    props.space = s["space"]
    if s["resolution"]:
        props.resolution = s["resolution"]
    props.bake_info = summary(inputs, created, used_anchors)


def summary(inputs, created, used_anchors=None):
    """One line describing a bake."""
    s = inputs.settings
    if s["anchors"][0] >= 0:
        anchors = "/".join(str(a) for a in s["anchors"])
    elif used_anchors is not None:
        anchors = "auto " + "/".join(str(int(a)) for a in used_anchors)
    else:
        anchors = "auto"
    last = inputs.frame_start + (getattr(inputs, "timeline_frames", None) or len(created)) - 1
    into = f"key '{inputs.target_key}'" if inputs.target_key else f"'{s.get('target')}'"
    if s.get("sequence"):
        into = ", ".join(s["sequence"])
    return (f"'{inputs.name}': {len(created)} keys on frames {inputs.frame_start}-{last} into "
            f"{into} ({s['interpolation'].lower()}, {s['rigid'].lower()}, "
            f"{s['space'].lower()}, anchors {anchors})")
