"""Which objects a morph uses in the current context, and why it cannot run there."""

from . import job as job_runner


def context_source(context):
    """The source: the scene's explicit Source field, else the active object."""
    source = getattr(context.scene, "strain_morph_source", None)
    if source is not None:
        return source
    return context.active_object


def context_target(context, source):
    """The target object: the source's Target field, else the one other selected mesh.

    None when the source morphs into one of its own shape keys (``target_key``).
    """
    if source is None:
        return None
    props = getattr(source, "strain_morph", None)
    if props is not None and props.target_key:
        return None
    target = getattr(source, "strain_morph_target", None)
    if target is not None:
        return target
    others = [o for o in (context.selected_objects or ())
              if o != source and o.type == 'MESH']
    return others[0] if len(others) == 1 else None


def context_problem(context, *, check_pair=True):
    """Why the bake button cannot run in this context, or None."""
    source = context_source(context)
    if source is None:
        return "Make the source mesh the active object"
    if source.type != 'MESH':
        return f"Source '{source.name}' is not a mesh"
    if source.mode != 'OBJECT':
        return f"'{source.name}' is in {job_runner.mode_name(source.mode)}; switch to Object " \
               "Mode to bake"
    if job_runner.job_for(source) is not None:
        return f"'{source.name}' is already being morphed"
    if not check_pair:
        return None
    props = source.strain_morph
    target = context_target(context, source)
    if target is None and not props.target_key:
        others = [o for o in (context.selected_objects or ())
                  if o != source and o.type == 'MESH']
        if len(others) > 1:
            return "Select only the source and one target mesh, or set the Target field"
    return job_runner.pair_problem_cached(source, target, props.target_key or None)


def poll_fail(cls, message):
    """False, with ``message`` shown as the reason in the UI (tooltip of a grey button)."""
    if hasattr(cls, "poll_message_set"):
        cls.poll_message_set(message)
    return False


def tag_redraw(context=None, types=('VIEW_3D', 'PROPERTIES', 'STATUSBAR')):
    """Redraw the areas that show Strain Morph state, in every window."""
    import bpy

    wm = getattr(context or bpy.context, "window_manager", None)
    if wm is None:
        return
    for window in wm.windows:
        for area in window.screen.areas:
            if area.type in types:
                area.tag_redraw()
