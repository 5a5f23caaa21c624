"""C1 splines in time through K keys at strictly increasing, not necessarily even, times.

Values (strains, stretches, positions) use a cubic Hermite spline whose tangent at an interior
key is the slope of the parabola through that key and its two neighbours (Bessel's tangent,
exact for quadratics on uneven spacing), and whose end tangents are the chords of the end
segments. Beyond the ends the spline continues along its end tangent, so extrapolation is
the chord of the end segment carried on: with two keys the spline is the straight line
through them, the linear interpolation in time of eq. (4), for every t. The spline is
linear in the key values: ``value(t) = sum_k w_k(t) value_k``; :meth:`KeySpline.weights`
gives the w_k, and :meth:`KeySpline.combine` sums ``w_k value_k`` over the nonzero weights
only, in key order, so two keys give ``(1 - u) v_0 + u v_1`` bit for bit.

Rotations use the same tangents on angular velocities (body axes), see
:class:`RotationSpline`.
"""

import numpy as np
from scipy.spatial.transform import Rotation


def _h10(u):
    return u * (1.0 - u) ** 2


def _h11(u):
    return u * u * (u - 1.0)


class KeySpline:
    """Weights of the C1 cubic Hermite spline through keys at ``key_times`` (K,), K >= 2."""

    def __init__(self, key_times):
        t = np.asarray(key_times, float)
        self.times = t
        K = len(t)
        self.h = np.diff(t)
        eye = np.eye(K)
        #: chord[k] @ values is the slope of segment k
        self.chord = (eye[1:] - eye[:-1]) / self.h[:, None]
        #: tangent[k] @ values is the spline's derivative at key k
        self.tangent = np.empty((K, K))
        self.tangent[0] = self.chord[0]
        self.tangent[-1] = self.chord[-1]
        for k in range(1, K - 1):
            a, b = self.h[k - 1], self.h[k]
            self.tangent[k] = (b * self.chord[k - 1] + a * self.chord[k]) / (a + b)

    def segment(self, t):
        """(k, u): the segment holding t (the end segments beyond the keys) and u in it."""
        k = int(np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.h) - 1))
        return k, (t - self.times[k]) / self.h[k]

    def weights(self, t):
        """w (K,) with ``value(t) = sum_k w_k value_k``."""
        t = float(t)
        k, u = self.segment(t)
        w = np.zeros(len(self.times))
        if 0.0 <= u <= 1.0:  # beyond the ends the end tangent is the chord: no correction
            h = self.h[k]
            w += h * (_h10(u) * (self.tangent[k] - self.chord[k])
                      + _h11(u) * (self.tangent[k + 1] - self.chord[k]))
        w[k] += 1.0 - u
        w[k + 1] += u
        return w

    def combine(self, weights, values):
        """``sum_k weights_k values_k`` over the nonzero weights, in key order."""
        out = None
        for k in np.flatnonzero(weights):
            term = weights[k] * values[k]
            out = term if out is None else out + term
        if out is None:
            return np.zeros_like(np.asarray(values[0], float))
        return out

    def __call__(self, t, values):
        """The spline of ``values`` (K, ...) at time t."""
        return self.combine(self.weights(t), values)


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
    :class:`KeySpline` tangents of the segments' mean angular velocities (chords at the ends).
    Beyond the ends the end segment's rotation continues at its mean rate: with two keys
    ``R(t) = R_0 exp(u log(R_0^T R_1))``, the slerp.
    """

    def __init__(self, key_times, rotations):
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
        W = np.empty((K, 3))
        W[0], W[-1] = rate[0], rate[-1]
        for k in range(1, K - 1):
            W[k] = (h[k] * rate[k - 1] + h[k - 1] * rate[k]) / (h[k - 1] + h[k])
        self.rate = rate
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
