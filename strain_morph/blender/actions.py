"""F-curves and actions of both of Blender's action systems: the legacy ``Action.fcurves``
of 4.2 and 4.3 and the layered actions (slots and channelbags) of 4.4+ and 5.0, chosen by
capability, not version; and the keyframes a bake writes and restores."""

import bpy
import numpy as np

_LINEAR = None


def _linear():
    global _LINEAR
    if _LINEAR is None:
        _LINEAR = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items["LINEAR"].value
    return _LINEAR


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


def find_fcurve(id_data, path):
    fcurves = fcurve_collection(id_data)
    return None if fcurves is None else fcurves.find(path)


def new_fcurve(id_data, path):
    """The F-curve of ``path`` in ``id_data``'s (assigned) action, made if missing."""
    action = id_data.animation_data.action
    if hasattr(action, "fcurve_ensure_for_datablock"):  # layered actions: 4.4+, 5.0
        return action.fcurve_ensure_for_datablock(id_data, path)
    fc = action.fcurves.find(path)
    return fc if fc is not None else action.fcurves.new(path)


def action_is_empty(action):
    if hasattr(action, "fcurves"):
        return len(action.fcurves) == 0
    for layer in action.layers:
        for strip in layer.strips:
            for bag in getattr(strip, "channelbags", ()):
                if len(bag.fcurves):
                    return False
    return True


def anim_data_is_empty(ad):
    return ad.action is None and len(ad.drivers) == 0 and len(ad.nla_tracks) == 0


#: Keyframe fields saved and restored when a re-bake fails after resetting the slider.
_KEYFRAME_FIELDS = (("co", 2), ("handle_left", 2), ("handle_right", 2), ("interpolation", 1),
                    ("easing", 1), ("handle_left_type", 1), ("handle_right_type", 1),
                    ("type", 1), ("back", 1), ("amplitude", 1), ("period", 1))


def keyframes_state(fc):
    n = len(fc.keyframe_points)
    state = {}
    for field_name, width in _KEYFRAME_FIELDS:
        prop = bpy.types.Keyframe.bl_rna.properties[field_name]
        dtype = np.float32 if prop.type == 'FLOAT' else np.int32
        buf = np.empty(n * width, dtype)
        fc.keyframe_points.foreach_get(field_name, buf)
        state[field_name] = buf
    return n, state, fc.extrapolation


def restore_keyframes(fc, saved):
    n, state, extrapolation = saved
    fc.keyframe_points.clear()
    fc.keyframe_points.add(n)
    for field_name, _ in _KEYFRAME_FIELDS:
        fc.keyframe_points.foreach_set(field_name, state[field_name])
    fc.extrapolation = extrapolation
    fc.update()


def set_linear_keys(fc, frame_start, count):
    """Two LINEAR keyframes: 0 at ``frame_start``, 1 at the last frame; constant beyond."""
    fc.keyframe_points.clear()
    fc.keyframe_points.add(2)
    fc.keyframe_points.foreach_set(
        "co", [float(frame_start), 0.0, float(frame_start + count - 1), 1.0])
    fc.keyframe_points.foreach_set("interpolation", [_linear()] * 2)
    fc.extrapolation = 'CONSTANT'
    fc.update()


def set_keys(fc, points):
    """LINEAR keyframes at ``points`` ((frame, value) pairs); constant beyond."""
    fc.keyframe_points.clear()
    fc.keyframe_points.add(len(points))
    fc.keyframe_points.foreach_set("co", [float(x) for p in points for x in p])
    fc.keyframe_points.foreach_set("interpolation", [_linear()] * len(points))
    fc.extrapolation = 'CONSTANT'
    fc.update()
