"""The numerical engine: numpy and scipy only, never bpy.

Public names::

    morph_tets(rest, tets, target, times, ...)     -> MorphResult
    morph_surface(source, target, faces, times, ...) -> SurfaceMorphResult
    morph_tets_sequence(rest, tets, keys, key_times, times, ...) -> MorphResult
    morph_sequence(keys, faces, key_times, times, ...)          -> SurfaceMorphResult
    prepare_surface(source, faces, ...)            -> (tet_points, tets), cached for morph_surface
    green_strain(rest, tets, points)               -> (m, 6)
    choose_anchors(rest, tets, target=None)        -> (a, b, c)
    MESHERS                                        -> ("lattice", "ftetwild"), the volume meshers
    DEFAULT_MESHER                                 -> "lattice", the morphs' mesher
    MorphError, Cancelled
"""

from .anchors import choose_anchors
from .errors import Cancelled, MorphError
from .strain import green_strain
from .pipeline import MorphResult, morph_tets
from .surface import SurfaceMorphResult, morph_surface
from .prepare import prepare_surface
from .sequence import morph_sequence, morph_tets_sequence
from .tetrahedralize import DEFAULT_MESHER, MESHERS

__all__ = [
    "Cancelled",
    "DEFAULT_MESHER",
    "MESHERS",
    "choose_anchors",
    "MorphError",
    "MorphResult",
    "green_strain",
    "morph_sequence",
    "morph_surface",
    "morph_tets",
    "morph_tets_sequence",
    "prepare_surface",
    "SurfaceMorphResult",
]
