"""Placeholder: the surface pipeline (issue 3) replaces this module."""

from .errors import MorphError


def morph_surface(source, target, faces, times, *, anchors=None, interpolation="linear",
                  rigid="slerp", resolution=None, progress=None, cancel=None):
    raise MorphError("morph_surface is not implemented yet")
