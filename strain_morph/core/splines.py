"""C1 splines in time through K keys at strictly increasing, not necessarily even, times.

Every quantity (a strain component, a stretch, a coordinate, a component of an angular
velocity) follows a cubic Hermite spline through its key values. The tangent at an interior
key is the slope of the parabola through that key and its two neighbours (Bessel's tangent,
exact for quadratics on uneven spacing), and zero where the quantity turns back at the key
(like Blender's Auto Clamped F-curve handles: no overshoot at an extreme). With
``monotone=True`` the tangents are also limited as Fritsch and Carlson do (at most three
times either neighbouring chord slope), so the spline never leaves the range of its two keys
on any segment: no overshoot where the keys are unevenly spaced, at the price of slowing
down harder into a key that comes early. The end tangents are the chords of the end
segments, and beyond the ends the spline continues along them, so extrapolation is the chord
of the end segment carried on. With two keys the spline is the straight line through
them for every t, ``(1 - u) v_0 + u v_1`` bit for bit: the linear interpolation of eq. (4).

Rotations use the same tangents on angular velocities (body axes), see
:class:`RotationSpline`.
"""

import numpy as np
from scipy.spatial.transform import Rotation


def _h10(u):
    return u * (1.0 - u) ** 2


def _h11(u):
    return u * u * (u - 1.0)


def key_tangents(h, slopes, monotone=False):
    """Tangents (K, ...) at the keys from the chord slopes (K-1, ...) of segments of lengths h
    (K-1,): the chords at the ends, clamped (and with ``monotone`` limited) Bessel tangents
    inside (see the module)."""
    K = len(slopes) + 1
    m = np.empty((K,) + slopes.shape[1:])
    m[0], m[-1] = slopes[0], slopes[-1]
    for k in range(1, K - 1):
        a, b = h[k - 1], h[k]
        left, right = slopes[k - 1], slopes[k]
        bessel = (b * left + a * right) / (a + b)
        limit = 3.0 * np.minimum(np.abs(left), np.abs(right)) if monotone else np.inf
        m[k] = np.where(left * right > 0, np.sign(bessel) * np.minimum(np.abs(bessel), limit),
                        0.0)
    return m


class KeySpline:
    """The time axis of the keys: ``key_times`` (K,), K >= 2, strictly increasing; monotone :
    the tangent rule (see the module)."""

    def __init__(self, key_times, monotone=False):
        self.times = np.asarray(key_times, float)
        self.h = np.diff(self.times)
        self.monotone = bool(monotone)

    def segment(self, t):
        """(k, u): the segment holding t (the end segments beyond the keys) and u in it."""
        k = int(np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.h) - 1))
        return k, (t - self.times[k]) / self.h[k]

    def curve(self, values):
        """The spline through ``values`` (K, ...) (arrays broadcast to one shape):
        a :class:`KeyCurve`."""
        return KeyCurve(self, values)

    def __call__(self, t, values):
        """The spline of ``values`` at time t (builds the curve; keep a curve to reuse it)."""
        return self.curve(values)(t)


class KeyCurve:
    """One quantity's spline over a :class:`KeySpline`; call it with a time."""

    def __init__(self, spline, values):
        self.spline = spline
        arrays = np.broadcast_arrays(*[np.asarray(v, float) for v in values])
        self.values = np.stack(arrays)
        h = spline.h.reshape((-1,) + (1,) * (self.values.ndim - 1))
        self.chords = (self.values[1:] - self.values[:-1]) / h
        tangents = key_tangents(spline.h, self.chords, spline.monotone)
        self.start = tangents[:-1] - self.chords  # Hermite corrections of each segment
        self.end = tangents[1:] - self.chords      # (exactly zero with two keys)

    def ease_at_keys(self, rows):
        """Zero tangents at the interior keys for ``rows`` ((r,) bool or indices along the
        values' first axis after the keys'): on every segment those rows are then a convex
        combination of their two key values (the chords at the end keys keep it one), so they
        never leave the convex hull of their keys. The other rows keep their curve."""
        if len(self.values) < 3:
            return
        self.start[1:, rows] = -self.chords[1:, rows]
        self.end[:-1, rows] = -self.chords[:-1, rows]

    def __call__(self, t):
        k, u = self.spline.segment(float(t))
        out = (1.0 - u) * self.values[k] + u * self.values[k + 1]
        # beyond the ends the end tangent is the chord, and with two keys every tangent is:
        # no correction
        if 0.0 <= u <= 1.0 and len(self.values) > 2:
            out = out + self.spline.h[k] * (_h10(u) * self.start[k] + _h11(u) * self.end[k])
        return out


def right_jacobian_inverse(phi):
    """J_r(phi)^-1 (3, 3) of the rotation vector phi: body angular velocity w of
    ``exp(phi(t))`` is ``J_r(phi) phi'``, so ``phi' = J_r^-1 w`` (for |phi| < 2 pi)."""
    phi = np.asarray(phi, float)
    theta = float(np.linalg.norm(phi))
    K = np.array([[0.0, -phi[2], phi[1]], [phi[2], 0.0, -phi[0]], [-phi[1], phi[0], 0.0]])
    if theta < 1e-8:
        return np.eye(3) + 0.5 * K + K @ K / 12.0
    half = 0.5 * theta
    c = 1.0 / theta**2 - np.cos(half) / (2.0 * theta * np.sin(half))
    return np.eye(3) + 0.5 * K + c * (K @ K)


class RotationSpline:
    """C1 rotation spline through key rotations (K, 3, 3) at ``key_times`` (K,).

    Between consecutive keys the relative rotation is the one nearest the previous key's
    motion: the shortest turn, unless the turn the previous segment's angular velocity
    predicts is nearer the long way round (a turn through or past 180 degrees between two
    keys continues in the direction it was going). The rotations accumulate from key to key,
    so the total turn is never folded back to the shortest path from the first key.
    On segment k, ``R(t) = R_k exp(v(u))`` with v a cubic Hermite curve from 0 to the segment's
    rotation vector whose end derivatives give the key angular velocities: the
    :func:`key_tangents` of the segments' mean angular velocities (chords at the ends).
    Beyond the ends the end segment's rotation continues at its mean rate: with two keys
    ``R(t) = R_0 exp(u log(R_0^T R_1))``, the slerp.
    """

    def __init__(self, key_times, rotations, monotone=False):
        self.times = np.asarray(key_times, float)
        self.matrices = np.asarray(rotations, float)
        self.R = [Rotation.from_matrix(M) for M in self.matrices]
        K = len(self.times)
        h = np.diff(self.times)
        self.h = h
        omega = []
        for k in range(K - 1):
            w = (self.R[k].inv() * self.R[k + 1]).as_rotvec()
            theta = np.linalg.norm(w)
            if k > 0 and theta > 1e-12:
                predicted = omega[-1] * (h[k] / h[k - 1])
                other = w - (2.0 * np.pi / theta) * w  # the same rotation the long way round
                if np.linalg.norm(other - predicted) < np.linalg.norm(w - predicted):
                    w = other
            omega.append(w)
        self.omega = np.array(omega)
        rate = self.omega / h[:, None]
        W = key_tangents(h, rate, monotone)
        self.start = W[:-1] - rate  # Hermite corrections, zero at the ends
        end = np.array([right_jacobian_inverse(self.omega[k]) @ W[k + 1] for k in range(K - 1)])
        end[-1] = rate[-1]  # J_r^-1(w) w = w: the chord, exactly
        self.end = end - rate

    def __call__(self, t):
        """Rotation matrix (3, 3) at time t (the key's own matrix at a key time)."""
        t = float(t)
        hit = np.flatnonzero(self.times == t)
        if len(hit):
            return self.matrices[hit[0]].copy()
        k = int(np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.h) - 1))
        u = (t - self.times[k]) / self.h[k]
        v = u * self.omega[k]
        if 0.0 <= u <= 1.0:
            v = v + self.h[k] * (_h10(u) * self.start[k] + _h11(u) * self.end[k])
        return (self.R[k] * Rotation.from_rotvec(v)).as_matrix()
