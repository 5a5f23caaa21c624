"""Markers labelled A, B, C on the source mesh, drawn while the panel's tab is open.

Only in the interactive UI: background mode has no viewport, so nothing is
registered there.
"""

import bpy

from .selection import context_source
from .properties import get_anchors
from .panel import CATEGORY

COLOR = (1.0, 0.55, 0.1, 1.0)
POINT_SIZE = 12.0    # pixels at a UI scale of 1
FONT_SIZE = 18.0
_handle = None


def marker_points(obj, depsgraph=None):
    """[(label, world position)] of the set reference points of ``obj``.

    Positions follow the mesh as the user sees it (modifiers, shape keys) when
    ``depsgraph`` is given and the evaluated mesh keeps the vertex count.
    """
    mesh, matrix = obj.data, obj.matrix_world
    if depsgraph is not None:
        obj_eval = obj.evaluated_get(depsgraph)
        if len(obj_eval.data.vertices) == len(obj.data.vertices):
            mesh, matrix = obj_eval.data, obj_eval.matrix_world
    n = len(mesh.vertices)
    return [(label, matrix @ mesh.vertices[i].co)
            for label, i in zip("ABC", get_anchors(obj.strain_morph)) if 0 <= i < n]


def marker_sizes(preferences):
    """(point size, font size, label offset) in pixels, scaled by the Resolution Scale."""
    scale = float(getattr(preferences.system, "ui_scale", 1.0) or 1.0)
    return POINT_SIZE * scale, FONT_SIZE * scale, 0.75 * POINT_SIZE * scale


def panel_open(area):
    """True when ``area``'s sidebar is shown with the Strain Morph tab active."""
    space = area.spaces.active
    if not getattr(space, "show_region_ui", False):
        return False
    for region in area.regions:
        if region.type == 'UI':
            # None / 'UNSUPPORTED' / '': the region has not drawn its tabs yet
            category = getattr(region, "active_panel_category", None)
            return category in (CATEGORY, None, "", "UNSUPPORTED")
    return False


def _draw():
    import blf
    import gpu
    from bpy_extras.view3d_utils import location_3d_to_region_2d
    from gpu_extras.batch import batch_for_shader

    context = bpy.context
    if context.area is None or not panel_open(context.area):
        return
    source = context_source(context)
    if source is None or source.type != 'MESH' or not hasattr(source, "strain_morph"):
        return
    # the view layer's depsgraph is already evaluated while drawing; asking for an
    # evaluated one (evaluated_depsgraph_get) could trigger an update mid-draw
    points = marker_points(source, context.view_layer.depsgraph)
    if not points:
        return
    region, rv3d = context.region, context.region_data
    screen = []
    for label, p in points:
        xy = location_3d_to_region_2d(region, rv3d, p)
        if xy is not None:
            screen.append((label, (float(xy.x), float(xy.y))))
    if not screen:
        return
    try:
        shader = gpu.shader.from_builtin('POINT_UNIFORM_COLOR')
    except (ValueError, SystemError):
        shader = gpu.shader.from_builtin('UNIFORM_COLOR')
    batch = batch_for_shader(shader, 'POINTS', {"pos": [xy for _, xy in screen]})
    point_size, font_size, offset = marker_sizes(context.preferences)
    gpu.state.point_size_set(point_size)
    gpu.state.blend_set('ALPHA')
    shader.bind()
    shader.uniform_float("color", COLOR)
    batch.draw(shader)
    gpu.state.point_size_set(1.0)
    gpu.state.blend_set('NONE')
    font = 0
    blf.size(font, font_size)
    blf.color(font, *COLOR)
    for label, (x, y) in screen:
        blf.position(font, x + offset, y + offset, 0)
        blf.draw(font, label)


def register():
    global _handle
    if bpy.app.background or _handle is not None:
        return
    _handle = bpy.types.SpaceView3D.draw_handler_add(_draw, (), 'WINDOW', 'POST_PIXEL')


def unregister():
    global _handle
    if _handle is not None:
        bpy.types.SpaceView3D.draw_handler_remove(_handle, 'WINDOW')
        _handle = None
