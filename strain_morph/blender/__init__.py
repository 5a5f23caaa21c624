"""The Blender layer: properties, operators, panel, viewport markers, job runner, baking.

Only imported by :func:`strain_morph.register` (and :mod:`strain_morph.api`), so
``import strain_morph`` never needs bpy.
"""

import bpy
from bpy.app.handlers import persistent

from . import anchor_ops, draw, job, modal, operators, panel, prefs, prework, properties, sequence

#: Modules whose ``classes`` are registered in this order (and unregistered in reverse).
UI_MODULES = (properties, prefs, operators, anchor_ops, panel, sequence)


@persistent
def _stop_jobs_on_load(*_args):
    """A file is being closed: stop every solve and undo what its modal set up; nothing is baked."""
    modal.clear_all()
    job.stop_all()
    prework.shutdown()


def register():
    for module in UI_MODULES:
        for cls in module.classes:
            bpy.utils.register_class(cls)
    properties.attach()
    panel.register_menus()
    bpy.app.handlers.load_pre.append(_stop_jobs_on_load)
    prework.register()
    draw.register()


def unregister():
    # Blender frees the modal handlers without calling their cancel(): undo their
    # timers, status text, header text and cursor here, then stop the workers.
    modal.clear_all()
    job.stop_all()
    prework.shutdown()
    prework.unregister()
    draw.unregister()
    if _stop_jobs_on_load in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_stop_jobs_on_load)
    panel.unregister_menus()
    properties.detach()
    for module in reversed(UI_MODULES):
        for cls in reversed(module.classes):
            bpy.utils.unregister_class(cls)
