"""Interpolated strain fields, paper eq. (4) and eq. (20)-(22).

Strains are in the axes of the source's canonical placement (5.1). The source
strain is zero, so both rules are functions of the target strain and t only.

A strain e is the Cauchy-Green tensor C = I + 2 E of some deformation only where C is
positive definite (``strain.not_metric``). Eq. (4) keeps that between the source and the target
(C(t) = (1 - t) I + t C1 is a convex combination). Eq. (20)-(22) with the shear interpolated
linearly does not: the lengths grow slower than the squared lengths of eq. (4) while the
shear grows as fast, and a tetrahedron stretched a few times and sheared gets a strain part
way that no deformation has (det C(t) < 0, no volume for the solver's volume term to aim at:
it would crush the tetrahedron, so the solver refuses such a target). The ``length`` rule
here writes the shear as what it is, the lengths of two deformed canonical axes times the
cosine of the angle between them (``g_ab = l_a l_b cos theta_ab``), and changes the lengths
linearly (eq. 17) and the cosines linearly: C(t) = L(t) ((1 - t) I + t Gamma1) L(t), positive
definite for every t in [0, 1]. Where the lengths do not change this is the paper's linear
shear exactly.

The solver's target (``interpolate_target``) adds every tet's volume ratio, interpolated
linearly: J(t) = (1 - t) + t J1, J1 = sqrt(det(I + 2 eps1)) the target's (for any deformation
of a tet, det F). Neither strain rule changes volumes at a constant rate (eq. 4 gives
J(t) = sqrt(det((1 - t) I + t C1)), concave in t: a bent or curled part swells part way). So
the target strain keeps the rule's shape and takes this volume (``with_volume``): the
volumetric-isochoric split C = J^(2/3) Cbar (Flory's), with the isochoric part Cbar(t) of the
rule and J(t) linear, C*(t) = (J(t)^2 / det C(t))^(1/3) C(t). The strain and the volume term of
the solver then aim at the same deformation, and the volume the tets enclose follows
(1 - t) V(0) + t V(1) as closely as the strains' compatibility allows. Edge lengths change by
that common factor too: squared lengths are no longer exactly linear in t under eq. (4).
"""

import numpy as np

from .errors import MorphError
from .strain import VOIGT, not_metric, volume_ratio

METHODS = ("linear", "length")
#: What the solver's volume term aims at: every tet's volume ratio interpolated linearly
#: (``interpolate_target``), or the one the interpolated strain implies (the paper's shapes).
VOLUMES = ("linear", "strain")

#: The canonical axes a, b of each shear component g_ab (strain order of eq. 1).
SHEAR_AXES = VOIGT[3:]


def interpolate_strain(target_strain, t, method="linear"):
    """The strain field at time t.

    target_strain : (m, 6) float, eps^1 in the order of eq. (1).
    t : float; values outside [0, 1] extrapolate.
    method : "linear" (eq. 4: ``eps^t = t eps^1``) or "length" (eq. 20-22 for
    the three tension components, so lengths along the canonical axes change
    linearly in t; the cosines of the angles between those axes change linearly, see the
    module docstring).
    Returns (m, 6) float. Raises :class:`MorphError` where eq. (20)-(22) is
    undefined (``1 + 2 eps <= 0``), where extrapolation would shrink an axis
    length to zero or below, and where it leaves a strain that is no deformation's
    (``strain.not_metric``).
    """
    e1 = np.asarray(target_strain, dtype=float)
    t = float(t)
    if method not in METHODS:
        raise MorphError(f"interpolation must be one of {METHODS}, not {method!r}")
    if method == "linear":
        out = t * e1
    else:
        out = _length_rule(e1, t)
    if not 0.0 <= t <= 1.0:  # within [0, 1] both rules keep a metric by construction
        bad = not_metric(out)
        if np.any(bad):
            raise MorphError(
                f"at t = {t:g} the extrapolated strain of tetrahedron {int(np.argmax(bad))} "
                "is no deformation's (a stretch reaches zero); extrapolate less")
    return out


def check_volume(volume):
    """MorphError unless ``volume`` is one of :data:`VOLUMES`."""
    if volume not in VOLUMES:
        raise MorphError(f"volume must be one of {VOLUMES}, not {volume!r}")


def interpolate_target(target_strain, t, method="linear", volume=None):
    """The solver's target at time t: (m, 7), the interpolated strain (:func:`interpolate_strain`)
    and every tet's volume ratio (1 - t) + t J1 (module docstring).

    target_strain : (m, 6) eps^1; volume : (m,) J1, the target's volume ratios (None: computed,
    ``strain.volume_ratio``); t, method : as :func:`interpolate_strain`. Raises
    :class:`MorphError` as that does, and where extrapolation takes a volume ratio to zero.
    """
    out = np.empty((len(target_strain), 7))
    J1 = volume_ratio(target_strain) if volume is None else np.asarray(volume, float)
    out[:, 6] = (1.0 - float(t)) + float(t) * J1
    bad = ~(out[:, 6] > 0.0)
    if np.any(bad):
        raise MorphError(f"at t = {float(t):g} the extrapolated volume of tetrahedron "
                         f"{int(np.argmax(bad))} reaches zero; extrapolate less")
    out[:, :6] = with_volume(interpolate_strain(target_strain, t, method), out[:, 6])
    return out


def with_volume(strain, J):
    """The strains (m, 6) with the volume ratios J (m,) > 0 and their own shape: C = I + 2 eps
    scaled to (J^2 / det C)^(1/3) C (the isochoric part kept, ``sqrt(det C)`` made J). The
    strains must be metrics' (det C > 0)."""
    e = np.asarray(strain, float)
    s = (np.asarray(J, float) / volume_ratio(e)) ** (2.0 / 3.0)
    out = e * s[:, None]                     # s C = I + 2 (s eps + (s - 1) I / 2)
    out[:, :3] += 0.5 * (s - 1.0)[:, None]
    return out


def _length_rule(e1, t):
    stretch_sq = 1.0 + 2.0 * e1[:, :3]
    if np.any(stretch_sq <= 0.0):
        bad = int(np.argwhere(stretch_sq <= 0.0)[0, 0])
        raise MorphError(
            f"length-preserving interpolation is undefined for tetrahedron {bad} "
            "(1 + 2 eps <= 0: it is flattened in the target); use linear interpolation")
    stretch = np.sqrt(stretch_sq)
    length = t * stretch + (1.0 - t)  # eq. (17): dS^t / dS^0
    if np.any(length <= 0.0):
        bad = int(np.argwhere(length <= 0.0)[0, 0])
        raise MorphError(
            f"at t = {t:g} the length-preserving rule shrinks tetrahedron {bad} to zero length; "
            "extrapolate less or use linear interpolation")
    a, b = SHEAR_AXES[:, 0], SHEAR_AXES[:, 1]
    cosine = e1[:, 3:] / (stretch[:, a] * stretch[:, b])  # of the angle between axes a and b
    out = np.empty_like(e1)
    out[:, :3] = 0.5 * (length**2 - 1.0)  # eq. (20)-(22)
    out[:, 3:] = length[:, a] * length[:, b] * (t * cosine)
    return out
