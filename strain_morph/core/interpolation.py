"""Interpolated strain fields, paper eq. (4) and eq. (20)-(22).

Strains are in the axes of the source's canonical placement (5.1). The source
strain is zero, so both rules are functions of the target strain and t only.
"""

import numpy as np

from .errors import MorphError

METHODS = ("linear", "length")


def interpolate_strain(target_strain, t, method="linear"):
    """The strain field at time t.

    target_strain : (m, 6) float, eps^1 in the order of eq. (1).
    t : float; values outside [0, 1] extrapolate.
    method : "linear" (eq. 4: ``eps^t = t eps^1``) or "length" (eq. 20-22 for
    the three tension components, so lengths along the canonical axes change
    linearly in t; shear stays linear).
    Returns (m, 6) float. Raises :class:`MorphError` where eq. (20)-(22) is
    undefined (``1 + 2 eps <= 0``) or where extrapolation would shrink an axis
    length to zero or below.
    """
    e1 = np.asarray(target_strain, dtype=float)
    t = float(t)
    if method == "linear":
        return t * e1
    if method != "length":
        raise MorphError(f"interpolation must be one of {METHODS}, not {method!r}")
    out = t * e1
    stretch_sq = 1.0 + 2.0 * e1[:, :3]
    if np.any(stretch_sq <= 0.0):
        bad = int(np.argwhere(stretch_sq <= 0.0)[0, 0])
        raise MorphError(
            f"length-preserving interpolation is undefined for tetrahedron {bad} "
            "(1 + 2 eps <= 0: it is flattened in the target); use linear interpolation")
    length = t * np.sqrt(stretch_sq) + (1.0 - t)  # eq. (17): dS^t / dS^0
    if np.any(length <= 0.0):
        bad = int(np.argwhere(length <= 0.0)[0, 0])
        raise MorphError(
            f"at t = {t:g} the length-preserving rule shrinks tetrahedron {bad} to zero length; "
            "extrapolate less or use linear interpolation")
    out[:, :3] = 0.5 * (length**2 - 1.0)  # eq. (20)-(22)
    return out
