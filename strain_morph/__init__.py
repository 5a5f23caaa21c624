"""Strain Morph: morph one mesh into another by strain-field interpolation.

Importing this package never needs Blender: ``strain_morph.core`` is plain
numpy/scipy. Blender calls :func:`register`/:func:`unregister`, which import
the bpy layer lazily.
"""

__version__ = "0.1.0"


def register():
    from . import blender

    blender.register()


def unregister():
    from . import blender

    blender.unregister()
