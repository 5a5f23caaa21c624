"""The canonical frame of a shape from a weighted region of it, by least squares (5.1 generalised).

Three reference points fix a frame exactly, and with it every error of those three points:
when they are close together, or C passes near the line AB, a small change of the shape
turns the whole frame. A region of many vertices with weights w_i fixes it in the least
squares sense instead. The region's reference is its source placement in canonical axes,
``r_i = M_0 (x_i - c_0)`` (c_0 the weighted centroid, M_0 given, e.g. the frame of A, B, C);
the frame of any shape y of the same mesh is the rigid motion that carries its region best
onto that reference::

    c = sum_i w_i y_i / sum_i w_i
    M = argmin over rotations of sum_i w_i |M (y_i - c) - r_i|^2 = polar(sum_i w_i r_i (y_i - c)^T)

(Kabsch: the rotation factor of the weighted cross-covariance). The source gets back M_0.
The frame is a :class:`~.rigid_frame.Frame` like that of A, B, C: it is the frame of the
virtual points A = c, B = c + M^T e_x, C = c + M^T e_y, so the paper's interpolation of the
rigid motion (eq. 9-12) and the slerp work on it unchanged.
"""

from dataclasses import dataclass

import numpy as np

from .rigid_frame import canonical_frame
from .strain import polar_rotation

__all__ = ["Region", "reference_region", "region_frame"]


@dataclass(frozen=True)
class Region:
    """A weighted part of a mesh and its canonical reference.

    vertices : (r,) int; weights : (r,) float > 0; reference : (r, 3) float, the region
    of the source placed canonically (weighted centroid at the origin).
    """

    vertices: np.ndarray
    weights: np.ndarray
    reference: np.ndarray


def reference_region(rest, vertices, weights, axes):
    """The :class:`Region` of ``vertices`` (r,) with ``weights`` (r,) in the source ``rest``
    (n, 3), its reference turned by ``axes`` (3, 3), the source's canonical rotation M_0."""
    vertices = np.asarray(vertices, np.int64)
    w = np.asarray(weights, float)
    X = np.asarray(rest, float)[vertices]
    c = w @ X / w.sum()
    return Region(vertices=vertices, weights=w, reference=(X - c) @ np.asarray(axes, float).T)


def region_frame(points, region):
    """The canonical frame of the shape ``points`` (n, 3) by its ``region``: a
    :class:`~.rigid_frame.Frame` with ``canonical = (x - c) @ M.T`` (module docstring)."""
    Y = np.asarray(points, float)[region.vertices]
    w = region.weights
    c = w @ Y / w.sum()
    M = polar_rotation((region.reference * w[:, None]).T @ (Y - c))
    return canonical_frame(c, c + M[0], c + M[1])


def principal_axes(points, weights):
    """(3, 3) rotation whose rows are the principal axes of ``points`` (r, 3) with ``weights``
    (r,), largest spread first; each axis points where the weighted third moment along it is
    positive (the first two; the third completes a right-handed frame)."""
    X = np.asarray(points, float)
    w = np.asarray(weights, float)
    d = X - w @ X / w.sum()
    _, vecs = np.linalg.eigh((d * w[:, None]).T @ d)
    e = vecs[:, ::-1].T.copy()
    for k in range(2):
        if w @ (d @ e[k]) ** 3 < 0:
            e[k] = -e[k]
    e[2] = np.cross(e[0], e[1])
    return e
