"""Python API for pipelines: morph one Blender mesh object into another and bake it.

Needs Blender (``bpy``) and the add-on registered: it is when the extension is
enabled; with the ``bpy`` module from PyPI call ``strain_morph.register()`` once.
``import strain_morph`` alone never needs bpy; importing this module does.

Example (inside Blender, or ``blender -b scene.blend --python-expr ...``)::

    import bpy
    from strain_morph import api          # bl_ext.<repo>.strain_morph in an installed extension

    keys = api.bake(bpy.data.objects["Cat"], bpy.data.objects["Cat.posed"],
                    frames=40, start_frame=1, interpolation="LENGTH", space="LOCAL")
    print([k.name for k in keys])          # ['SM_0001', ..., 'SM_0040']

The call is synchronous (it runs on the calling thread and returns when the keys
are written). Errors are :class:`strain_morph.core.MorphError` (a ValueError)
with a message a user can act on; on error nothing in the scene changes.
"""

import bpy  # noqa: F401  (this module is the bpy-facing API)

from . import core
from .blender import bake as _bake
from .blender import job as _job

__all__ = ["bake", "remove_bake", "baked_keys", "MorphError"]

MorphError = core.MorphError


def _registered(obj):
    if not hasattr(obj, "strain_morph"):
        raise core.MorphError("The Strain Morph add-on is not registered: enable the extension, "
                              "or call strain_morph.register() when using the bpy module")


def bake(source_obj, target_obj, frames=30, start_frame=1, anchors=None, interpolation="LINEAR",
         rigid="SLERP", space="LOCAL", resolution=None, progress=None):
    """Morph ``source_obj`` into ``target_obj`` and bake the frames as shape keys.

    source_obj, target_obj : mesh objects with the same vertices and faces
    (e.g. a mesh and an edited copy). frames : int >= 2, the number of baked
    frames including the source (first) and the target (last). start_frame :
    timeline frame of the first key. anchors : (a, b, c) vertex indices of the
    reference points A, B, C, or None for the automatic choice (A near the
    centre, B and C far along the shape's two main axes; paper 5.1).
    interpolation : "LINEAR" | "LENGTH"; rigid : "SLERP" | "PAPER";
    space : "LOCAL" | "WORLD" (case does not matter); resolution : rough vertex
    count of the solver's volume mesh, None for automatic. progress : optional
    callable(fraction, message); by default progress lines go to stdout.

    Returns the created ``bpy.types.ShapeKey`` list in frame order (named
    ``SM_0001``...). A previous bake on ``source_obj`` is replaced; the Basis and
    other shape keys are untouched. The settings are stored on
    ``source_obj.strain_morph``.
    """
    _registered(source_obj)
    inputs = _job.gather(source_obj, target_obj, frames=frames, frame_start=start_frame,
                         anchors=anchors, interpolation=interpolation, rigid=rigid, space=space,
                         resolution=resolution)
    if _job.job_for(source_obj) is not None:
        raise core.MorphError(f"'{source_obj.name}' is already being morphed; wait or cancel")
    if progress is None:
        result = _job.solve_blocking(inputs)
    else:
        result = core.morph_surface(inputs.source, inputs.target, inputs.faces, inputs.times,
                                    progress=progress, **inputs.solve_kwargs())
        result = _job.check_result(inputs, result)
    return _bake.write_bake(source_obj, inputs, result)


def remove_bake(obj):
    """Remove the shape keys and F-curves of ``obj``'s last bake; nothing else."""
    _registered(obj)
    _bake.remove_bake(obj)


def baked_keys(obj):
    """The shape keys of ``obj``'s last bake, in frame order."""
    _registered(obj)
    key = obj.data.shape_keys
    return [key.key_blocks[n] for n in _bake.previous_keys(obj)]
