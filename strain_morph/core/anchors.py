"""Automatic choice of the reference points A, B, C (paper 5.1)."""

import numpy as np

from .rigid_frame import COLLINEAR_SINE
from .strain import signed_volumes


def choose_anchors(points, tets):
    """A near the volume centroid, B and C far along the first two principal axes.

    points : (n, 3) float; tets : (m, 4) int (orientation does not matter).
    Returns (a, b, c) vertex indices, deterministic for the same input.
    A is the vertex nearest the volume-weighted centroid; B the vertex with the
    largest |offset| along the first principal axis of the volume; C the one
    nearest A among those within 5% of the largest |offset| along the second. If C is (nearly) on the line AB, C is the vertex
    farthest from that line instead.
    """
    points = np.asarray(points, float)
    tets = np.asarray(tets, np.int64)
    used = np.unique(tets)
    vol = np.abs(signed_volumes(points, tets))
    cent = points[tets].mean(axis=1)
    w = vol / vol.sum() if vol.sum() > 0 else np.full(len(tets), 1.0 / len(tets))
    mean = w @ cent
    d = cent - mean
    cov = (d * w[:, None]).T @ d
    # per-tet second moment about its centroid would add a term; the centroid cloud is enough
    _, vecs = np.linalg.eigh(cov)
    e1, e2 = vecs[:, 2], vecs[:, 1]
    P = points[used]
    a = int(used[np.argmin(np.linalg.norm(P - mean, axis=1))])
    b = int(used[np.argmax(np.abs((P - mean) @ e1))])
    along2 = np.abs((P - mean) @ e2)
    # of the vertices about as far along the second axis as the farthest (a tie on
    # a flat side), the one nearest A: a C far along the body from A would turn
    # about the line AB as the body twists, and the frame degenerates when it crosses
    near = np.flatnonzero(along2 >= 0.95 * along2.max())
    c = int(used[near[np.argmin(np.linalg.norm(P[near] - points[a], axis=1))]])
    ab = points[b] - points[a]
    ac = points[c] - points[a]
    sine = np.linalg.norm(np.cross(ab, ac)) / max(np.linalg.norm(ab) * np.linalg.norm(ac), 1e-300)
    if c in (a, b) or sine < 10 * COLLINEAR_SINE:
        u = ab / np.linalg.norm(ab)
        off = P - points[a]
        dist = np.linalg.norm(off - np.outer(off @ u, u), axis=1)
        c = int(used[np.argmax(dist)])
    return a, b, c
