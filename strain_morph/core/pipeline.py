"""Placeholder while the solver is written (issue 2)."""

from dataclasses import dataclass, field

import numpy as np


@dataclass
class MorphResult:
    """Frames of a morph.

    times : (k,) float64, as given; frames : (k, n, 3) float64 world positions;
    stats : list of k dicts with at least "iterations", "energy", "min_volume_ratio".
    """

    times: np.ndarray
    frames: np.ndarray
    stats: list = field(default_factory=list)
    warnings: list = field(default_factory=list)


def morph_tets(rest, tets, target, times, *, anchors=None, interpolation="linear",
               rigid="slerp", progress=None, cancel=None):
    raise NotImplementedError
