"""Write solved frames onto the source object as shape keys keyed on the timeline.

Main thread only. One shape key per solved frame, named ``SM_0001``, ``SM_0002``,
... (Blender appends ``.001`` if a name is taken by a key that is not ours), all
relative to the Basis. Key ``i`` is 1 at frame ``start + i`` and 0 at the
frames of its neighbours, with linear interpolation, so between two frames the
neighbours blend linearly and the evaluated mesh is exactly the solved frame at
every baked frame. The Basis and the user's own keys and their animation are
never touched; a re-bake removes exactly the keys (and F-curves) recorded by the
previous bake. Works with Blender 4.2's ``Action.fcurves`` and with the layered
actions of 4.4+/5.0 (chosen by capability, not version).
"""

import hashlib

import bpy
import numpy as np

from .properties import set_anchors

PREFIX = "SM_"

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


def data_path(name):
    """The F-curve data path of shape key ``name``'s value on its Key datablock."""
    return 'key_blocks["{}"].value'.format(name.replace("\\", "\\\\").replace('"', '\\"'))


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


def fcurve_collection(key, ensure=False):
    """The F-curves animating ``key`` (a Key datablock), or None when it has none."""
    ad = key.animation_data
    if ad is None or ad.action is None:
        return None
    action = ad.action
    if hasattr(action, "fcurves"):  # legacy actions: Blender 4.2, 4.3
        return action.fcurves
    return _channelbag(action, ad, ensure=ensure)


def _new_fcurve(key, path):
    ad = key.animation_data
    action = ad.action
    if hasattr(action, "fcurve_ensure_for_datablock"):  # layered actions: 4.4+, 5.0
        return action.fcurve_ensure_for_datablock(key, path)
    fc = action.fcurves.find(path)
    return fc if fc is not None else action.fcurves.new(path)


def previous_keys(obj):
    """Names of the shape keys the last bake made on ``obj`` that still exist."""
    key = obj.data.shape_keys
    if key is None:
        return []
    return [item.name for item in obj.strain_morph.baked_keys if item.name in key.key_blocks]


def remove_bake(obj):
    """Remove the last bake's shape keys and their F-curves from ``obj``; nothing else."""
    key = obj.data.shape_keys
    names = previous_keys(obj)
    if key is not None and names:
        paths = {data_path(n) for n in names}
        fcurves = fcurve_collection(key)
        if fcurves is not None:
            for fc in [fc for fc in fcurves if fc.data_path in paths]:
                fcurves.remove(fc)
        for name in names:
            obj.shape_key_remove(key.key_blocks[name])
    obj.strain_morph.baked_keys.clear()


def keyframes(i, count, start):
    """(m, 2) float32 (frame, value) keyframes of baked key ``i`` of ``count``."""
    f = float(start + i)
    rows = []
    if i > 0:
        rows.append((f - 1.0, 0.0))
    rows.append((f, 1.0))
    if i < count - 1:
        rows.append((f + 1.0, 0.0))
    return np.array(rows, np.float32)


def write_bake(obj, inputs, result):
    """Replace ``obj``'s previous bake by ``result`` and store the settings used.

    inputs : :class:`job.MorphInputs` the solve was made from; result :
    ``MorphResult`` with frames (k, n, 3) in the morph space. Returns the list
    of created ShapeKey objects, in frame order.
    """
    frames = np.asarray(result.frames, np.float64)
    if inputs.to_local is not None:
        m = inputs.to_local
        frames = frames @ m[:3, :3].T + m[:3, 3]
    frames = frames.astype(np.float32)
    k, n, _ = frames.shape
    if n != len(obj.data.vertices):
        raise ValueError(f"{n} solved vertices for a mesh of {len(obj.data.vertices)}")

    remove_bake(obj)
    if obj.data.shape_keys is None:
        obj.shape_key_add(name="Basis", from_mix=False)
    key = obj.data.shape_keys
    basis = key.reference_key

    created = []
    for i in range(k):
        kb = obj.shape_key_add(name=f"{PREFIX}{i + 1:04d}", from_mix=False)
        kb.data.foreach_set("co", frames[i].ravel())
        kb.relative_key = basis
        kb.slider_min, kb.slider_max = 0.0, 1.0
        kb.value = 0.0
        created.append(kb)
        obj.strain_morph.baked_keys.add().name = kb.name

    ad = key.animation_data or key.animation_data_create()
    if ad.action is None:
        ad.action = bpy.data.actions.new(f"{obj.name}_StrainMorph")
    linear = _linear()
    for i, kb in enumerate(created):
        fc = _new_fcurve(key, data_path(kb.name))
        pts = keyframes(i, k, inputs.frame_start)
        fc.keyframe_points.clear()
        fc.keyframe_points.add(len(pts))
        fc.keyframe_points.foreach_set("co", pts.ravel())
        fc.keyframe_points.foreach_set("interpolation", [linear] * len(pts))
        fc.extrapolation = 'CONSTANT'
        fc.update()

    used = getattr(result, "anchors", None)
    used = tuple(int(a) for a in used) if used is not None and len(used) == 3 else None
    store_settings(obj, inputs, created, used)
    obj.data.update()
    return created


def store_settings(obj, inputs, created, used_anchors=None):
    """Write the settings the bake used into ``obj.strain_morph`` (shown by the panel).

    ``used_anchors`` is the solver's choice when the bake chose A, B, C
    automatically: it is stored so the panel shows it and a re-bake reproduces it.
    """
    s = inputs.settings
    props = obj.strain_morph
    target = bpy.data.objects.get(s["target"])
    if target is not None and target != obj and target.type == 'MESH':
        props.target = target
    if inputs.anchors is None and used_anchors is not None:
        set_anchors(props, used_anchors)
    else:
        set_anchors(props, s["anchors"])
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
    last = inputs.frame_start + len(created) - 1
    return (f"{len(created)} keys on frames {inputs.frame_start}-{last} from '{s['target']}' "
            f"({s['interpolation'].lower()}, {s['rigid'].lower()}, {s['space'].lower()}, "
            f"anchors {anchors})")
