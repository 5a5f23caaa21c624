"""Rotations and their rotation vectors, many at once, as contiguous rows.

The exponential map (axis times angle to rotation) and its inverse on k rotations at a time,
with the matrices as nine rows (9, k) (``strain.as_rows``) and the vectors as three (3, k):
plain numpy passes, which leave Python's lock to other threads between them (scipy's
``Rotation`` holds it throughout a call, and a solve on another thread waits for it).
"""

import numpy as np

__all__ = ["rotation_rows", "rotation_vectors"]


def rotation_rows(omega, rows=False):
    """The rotations exp([omega]x) of rotation vectors omega (k, 3) (axis times angle; with
    ``rows`` as rows (3, k)) as rows (9, k) (``strain.as_rows``), through the unit quaternion
    (cos(a/2), sin(a/2) omega / a), a = |omega|: ``R = (w^2 - |v|^2) I + 2 v v^T + 2 w [v]x``."""
    omega = np.asarray(omega, float)
    v = 0.5 * (omega if rows else np.ascontiguousarray(omega.T))     # (3, k): half angles
    h = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    w = np.cos(h)
    v *= np.divide(np.sin(h), h, out=np.ones_like(h), where=h > 0)   # sin(a/2) omega / a
    R = np.empty((9, v.shape[1]))
    diag = w * w - (v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    for i in range(3):
        for j in range(3):
            np.multiply(v[i], v[j], out=R[3 * i + j])
            R[3 * i + j] *= 2.0
        R[4 * i] += diag
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):   # 2 w [v]x: R_ij -= 2 w v_k, R_ji += it
        wv = 2.0 * w * v[k]
        R[3 * i + j] -= wv
        R[3 * j + i] += wv
    return R


#: For each of Shepperd's four cases (the largest of w, x, y, z of the quaternion): the other
#: three components' index and the matrix entries (as rows, 3 i + j) whose sum (+1) or
#: difference (-1) is 4 times the product of that component with the largest.
_SHEPPERD = {
    0: ((1, 7, 5, -1), (2, 2, 6, -1), (3, 3, 1, -1)),   # w largest: 4wx = R21 - R12, ...
    1: ((0, 7, 5, -1), (2, 1, 3, 1), (3, 2, 6, 1)),     # x largest: 4xw, 4xy = R01 + R10, ...
    2: ((0, 2, 6, -1), (1, 1, 3, 1), (3, 5, 7, 1)),
    3: ((0, 3, 1, -1), (1, 2, 6, 1), (2, 5, 7, 1)),
}


def rotation_vectors(R, rows=False):
    """The rotation vectors omega (k, 3) (axis times angle, the angle in [0, pi]; with ``rows``
    as rows (3, k)) of rotations R (k, 3, 3) (with ``rows`` as rows (9, k)): the inverse of
    :func:`rotation_rows`. Through the unit quaternion by Shepperd's method: its largest
    component from the diagonal, the other three from sums and differences of the off-diagonal
    entries divided by it, so that every rotation, also one by pi, gets full precision; then
    the angle ``2 atan2(|v|, w)`` with w >= 0 (the shortest rotation)."""
    r = np.asarray(R, float)
    r = r if rows else np.ascontiguousarray(r.reshape(-1, 9).T)
    k = r.shape[1]
    # 4 q_c^2 - 1 for c = w, x, y, z
    d = np.stack([r[0] + r[4] + r[8], r[0] - r[4] - r[8], r[4] - r[0] - r[8], r[8] - r[0] - r[4]])
    case = np.argmax(d, axis=0)
    q = np.empty((4, k))
    for c, others in _SHEPPERD.items():
        at = np.flatnonzero(case == c)
        if len(at) == 0:
            continue
        big = 0.5 * np.sqrt(np.maximum(1.0 + d[c, at], 0.0))
        q[c, at] = big
        for other, a, b, sign in others:
            q[other, at] = (r[a, at] + sign * r[b, at]) / (4.0 * big)
    q *= np.where(q[0] < 0, -1.0, 1.0)                                   # w >= 0
    v = q[1:]
    s = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    # angle / |v|; 2 / w where v vanishes (the identity)
    factor = np.divide(2.0 * np.arctan2(s, q[0]), s, out=2.0 / np.maximum(q[0], 1e-300),
                       where=s > 0)
    omega = v * factor
    return omega if rows else np.ascontiguousarray(omega.T)
