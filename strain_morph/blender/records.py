"""The bakes on an object: their names, the paths of their keys and slider, the record
kept per bake (``obj.strain_morph.bakes``), the settings a bake stores for the panel, and
the content hash of the Basis a bake is checked against.

A bake made by an earlier version (keys ``SM_0001`` ... recorded in
``strain_morph["baked_keys"]``) is listed under the name ``"Morph"``.
"""

import hashlib

import bpy
import numpy as np

from .. import core
from .properties import set_anchors

DEFAULT_NAME = "Morph"
#: Longest bake name: key names (at most 63 bytes) add " 0001".
MAX_NAME = 58
#: Where an earlier version recorded its (single, unnamed) bake.
LEGACY_RECORD = "baked_keys"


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


def key_name(name, i):
    """Name of key ``i`` (0-based frame index) of bake ``name``: ``"Morph 0001"`` for i = 0."""
    return f"{name} {i + 1:04d}"


def data_path(name):
    """The F-curve data path of shape key ``name``'s value on its Key datablock."""
    return 'key_blocks["{}"].value'.format(bpy.utils.escape_identifier(name))


def slider_path(name):
    """The data path of bake ``name``'s slider on the object: ``'["Morph"]'``."""
    return '["{}"]'.format(bpy.utils.escape_identifier(name))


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


def record(obj, name):
    """The record (``StrainMorphBake``) of bake ``name`` on ``obj``, or None."""
    props = getattr(obj, "strain_morph", None)
    return None if props is None else props.bakes.get(name)


def legacy_keys(obj):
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
    if DEFAULT_NAME not in names and legacy_keys(obj):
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
        names += [n for n in legacy_keys(obj) if n not in names]
    return names


def store_settings(obj, inputs, created, used_anchors=None):
    """Write the settings the bake used into ``obj.strain_morph`` (shown by the panel).

    ``used_anchors`` are the three points the solver names when the frame was automatic
    (on the part that deforms least, a start for choosing A, B, C by hand): shown in the
    summary line only; A, B, C stay unset, so a re-bake is automatic again.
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
    set_anchors(props, s["anchors"])
    if not sequence:
        props.frames = s["frames"]
    props.frame_start = s["frame_start"]
    props.interpolation = s["interpolation"]
    props.rigid = s["rigid"]
    props.volume = s.get("volume", "LINEAR")
    props.space = s["space"]
    props.mesher = s.get("mesher", "LATTICE")
    if s["resolution"]:
        props.resolution = s["resolution"]
    props.bake_info = summary(inputs, created, used_anchors)


def summary(inputs, created, used_anchors=None):
    """One line describing a bake."""
    s = inputs.settings
    if s["anchors"][0] >= 0:
        anchors = "/".join(str(a) for a in s["anchors"])
    elif used_anchors is not None:
        anchors = "auto (" + "/".join(str(int(a)) for a in used_anchors) + ")"
    else:
        anchors = "auto"
    last = inputs.frame_start + (getattr(inputs, "timeline_frames", None) or len(created)) - 1
    into = f"key '{inputs.target_key}'" if inputs.target_key else f"'{s.get('target')}'"
    if s.get("sequence"):
        into = ", ".join(s["sequence"])
    return (f"'{inputs.name}': {len(created)} keys on frames {inputs.frame_start}-{last} into "
            f"{into} ({s['interpolation'].lower()}, {s['rigid'].lower()}, "
            f"{s.get('volume', 'LINEAR').lower()} volume, {s['space'].lower()}, "
            + ("fTetWild mesh, " if s.get("mesher") == "FTETWILD" else "")
            + f"anchors {anchors})")
