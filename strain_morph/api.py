"""Python API for pipelines: morph one Blender mesh into another (or into one of its shape keys)
and bake it as a named bake driven by one slider.

Needs Blender (``bpy``) and the add-on registered: it is when the extension is
enabled; with the ``bpy`` module from PyPI call ``strain_morph.register()`` once.
``import strain_morph`` alone never needs bpy; importing this module does.

Example (inside Blender, or ``blender -b scene.blend --python-expr ...``)::

    import bpy
    from strain_morph import api          # bl_ext.<repo>.strain_morph in an installed extension

    cat = bpy.data.objects["Cat"]
    keys = api.bake(cat, bpy.data.objects["Cat.posed"], name="Pose", frames=40,
                    interpolation="LENGTH")
    print([k.name for k in keys])          # ['Pose 0001', ..., 'Pose 0040']
    cat["Pose"] = 0.37                     # the slider: 0 is the source, 1 the target
    api.bake(cat, target_key="Smile", name="Smile morph", frames=20)
    # one morph through several keys, each at its frame; the slider runs 0, 1, 2 at the keys
    api.bake(cat, targets=[bpy.data.objects["Cat.half"], "Smile"], key_frames=[12, 40],
             name="Curl", frame_start=1, overshoot=1.2)
    api.bakes(cat)                         # ['Pose', 'Smile morph']
    api.remove_bake(cat, name="Pose")      # its keys, drivers, slider and animation

The calls are synchronous (they run on the calling thread and return when the
keys are written). Errors are :class:`strain_morph.core.MorphError` (a
ValueError) with a message a user can act on; on error nothing in the scene
changes. What the panel reports as warnings (tetrahedra left out of the solve, a
reference point C near the line AB, a non-uniform object scale, ...) a bake issues as
:class:`MorphWarning` (Python's ``warnings``: printed on stderr once each by default,
made an error with ``warnings.simplefilter("error", MorphWarning)``, collected with
``warnings.catch_warnings(record=True)``).
"""

import warnings as _warnings

import bpy

from . import core
from .blender import bake as _bake
from .blender import job as _job

__all__ = ["bake", "remove_bake", "bakes", "baked_keys", "MorphError", "MorphWarning"]

MorphError = core.MorphError


class MorphWarning(UserWarning):
    """A warning of a finished bake: what the panel reports, the keys are written."""


def _registered(obj):
    if obj is None:
        raise core.MorphError("Give a source mesh object")
    if not hasattr(obj, "strain_morph"):
        raise core.MorphError("The Strain Morph add-on is not registered: enable the extension, "
                              "or call strain_morph.register() when using the bpy module")


def _scene_start(obj):
    scene = getattr(bpy.context, "scene", None)
    if scene is None or (obj.users_scene and scene not in obj.users_scene):
        scene = obj.users_scene[0] if obj.users_scene else scene
    return scene.frame_start if scene is not None else 1


def bake(source, target=None, *, target_key=None, name=_bake.DEFAULT_NAME, frame_start=None,
         frames=30, anchors=None, interpolation="LINEAR", rigid="SLERP", volume="LINEAR",
         space="LOCAL", resolution=None, use_evaluated=True, preview=False, progress=None,
         targets=None, key_frames=None, overshoot=1.0, tangents="SMOOTH", mesher="LATTICE"):
    """Morph ``source`` into ``target`` (or into its shape key ``target_key``) and bake it.

    source : the mesh object that morphs; its Basis is the start. target : a mesh
    object with the same vertices and faces (e.g. an edited or posed copy), as
    seen in the viewport (modifiers, armature pose, shape keys) unless
    ``use_evaluated`` is False; or None with ``target_key``, the name of a shape
    key of ``source`` to morph into. name : the bake's name: its slider
    ``source[name]`` and its shape keys ``"<name> 0001"``...; re-baking a name
    replaces that bake only. frame_start : the frame where the slider is 0
    (None: the scene's start frame); the slider is keyed linearly to 1 at
    ``frame_start + frames - 1``. frames : int >= 2, the number of baked frames
    including the source (first) and the target (last). anchors : (a, b, c) vertex
    indices of the reference points A, B, C, or None for the automatic choice.
    interpolation : "LINEAR" | "LENGTH"; rigid : "SLERP" | "PAPER"; volume : "LINEAR" (each
    tetrahedron's volume changes at a constant rate, so nothing swells part way) | "STRAIN"
    (the volume the interpolated strain implies, as in the paper); space :
    "LOCAL" | "WORLD" (case does not matter); resolution : solver mesh edges
    along the bounding-box diagonal, None for the default (20). mesher : "LATTICE" (cubes
    of a lattice, one copy per piece of the shape inside a cube: the same volume mesh
    every time, in a moment) | "FTETWILD" (fTetWild's tet mesh, whose boundary follows the
    surface: seconds longer on the first bake, different each time it is made). progress :
    optional callable(fraction, message); by default progress lines go to stdout.
    preview : bake a quick coarse morph instead (a lower resolution, a few frames,
    a looser solver tolerance) as the bake ``"<name> Preview"``, its slider keyed
    over the frames the full bake would take; the full bake of ``name`` replaces
    it, and the settings stored on ``source`` stay those of the full bake.

    targets, key_frames : instead of ``target``, one morph through several keys: ``targets``
    lists them after the source (each a mesh object or the name of a shape key of
    ``source``) and ``key_frames`` gives each its timeline frame (increasing, after
    ``frame_start``, where the source is). The morph's velocity does not stop at the keys;
    one shape key is baked per timeline frame and the slider ``source[name]`` runs from 0
    (the source) to K - 1 (the last key), the integers being the keys. overshoot : >= 1,
    carries the motion on past the last key by that fraction of the last key's stretch of
    frames (1.2: a fifth more, the slider ending at K - 1 + 0.2). tangents : "SMOOTH" (keeps
    the speed through each key) or "MONOTONE" (never passes a key between keys). ``frames``
    and ``preview`` do not apply.

    Returns the created ``bpy.types.ShapeKey`` list in frame order. The Basis,
    the other bakes and the user's own shape keys are untouched. The settings are
    stored on ``source.strain_morph``. The bake's warnings are issued as
    :class:`MorphWarning` after the keys are written.
    """
    _registered(source)
    if frame_start is None:
        frame_start = _scene_start(source)
    if targets is not None or key_frames is not None:
        if target is not None or target_key or preview:
            raise core.MorphError("Give either targets with key_frames (a morph through several "
                                  "keys) or one target / target_key, not both; no preview of "
                                  "a morph through keys")
        from .blender.sequence import gather_sequence

        inputs = gather_sequence(source, targets or [], key_frames or [], name=name,
                                 frame_start=frame_start, anchors=anchors,
                                 interpolation=interpolation, rigid=rigid, volume=volume,
                                 space=space, resolution=resolution,
                                 use_evaluated=use_evaluated, mesher=mesher,
                                 overshoot=overshoot, tangents=tangents)
    else:
        inputs = _job.gather(source, target, target_key=target_key, name=name,
                             frame_start=frame_start, frames=frames, anchors=anchors,
                             interpolation=interpolation, rigid=rigid, volume=volume,
                             space=space, resolution=resolution, use_evaluated=use_evaluated,
                             preview=preview, mesher=mesher)
    _bake.check_name(source, inputs.name)
    if _job.job_for(source) is not None:
        raise core.MorphError(f"'{source.name}' is already being morphed; wait or cancel")
    if progress is None:
        result = _job.solve_blocking(inputs)
    else:
        _job.wait_for_prework(inputs, progress)
        result = _job.check_result(inputs, inputs.morph(progress=progress))
    keys = _bake.write_bake(source, inputs, result)
    for w in _job.bake_warnings(inputs, result):
        _warnings.warn(w, MorphWarning, stacklevel=2)
    return keys


def remove_bake(source, name=_bake.DEFAULT_NAME):
    """Remove bake ``name`` of ``source``: its shape keys, their drivers, its slider property
    and its animation; nothing else. MorphError when there is no such bake."""
    _registered(source)
    _bake.remove_bake(source, name)


def bakes(source):
    """Names of the bakes on ``source``, in the order they were first made."""
    _registered(source)
    return _bake.bakes(source)


def baked_keys(source, name=_bake.DEFAULT_NAME):
    """The shape keys of bake ``name`` on ``source``, in frame order (empty if none)."""
    _registered(source)
    key = source.data.shape_keys
    return [key.key_blocks[n] for n in _bake.key_names(source, name)]
