"""Rigid body motion factored out with three reference points A, B, C (paper 5.1, 5.4).

The canonical placement of a shape moves A to the origin (translation T), turns
it about the axis R by the angle alpha until B lies on +x, then about the x axis
by beta until C lies in the x-y plane with y > 0::

    canonical(x) = Rx(beta) Rot(R, alpha) (x + T)          # 5.1
    world_t(x)   = Rot(R_t, alpha_t) Rx(beta_t) x + T_t      # eq. (9)-(12), signs folded in

``rigid="paper"`` interpolates T, R, alpha, beta linearly as eq. (9)-(12);
``rigid="slerp"`` interpolates the rotation by quaternion slerp instead.
"""

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from .errors import MorphError

#: |AB x AC| / (|AB| |AC|) below this makes A, B, C "nearly collinear".
COLLINEAR_SINE = 1e-4


@dataclass(frozen=True)
class Frame:
    """A canonical frame of one shape (paper 5.1).

    T : (3,) translation (= -A); R : (3,) unit rotation axis; alpha : angle
    about R in [0, pi]; beta : angle about x in (-pi, pi]; M : (3, 3) the
    rotation ``Rx(beta) Rot(R, alpha)``, so ``canonical = (x + T) @ M.T``.
    """

    T: np.ndarray
    R: np.ndarray
    alpha: float
    beta: float
    M: np.ndarray


def axis_angle_matrix(axis, angle):
    """Right-handed rotation by ``angle`` about unit ``axis`` (Rodrigues); (3, 3)."""
    return Rotation.from_rotvec(np.asarray(axis, float) * float(angle)).as_matrix()


def x_rotation(angle):
    """Rotation by ``angle`` about the x axis; (3, 3)."""
    return axis_angle_matrix([1.0, 0.0, 0.0], angle)


def check_reference_points(a, b, c, *, what="shape", names=("A", "B", "C")):
    """Raise :class:`MorphError` if A, B, C coincide or are (nearly) collinear.

    a, b, c : (3,) float positions.
    """
    a, b, c = (np.asarray(p, float) for p in (a, b, c))
    ab, ac = b - a, c - a
    scale = max(np.linalg.norm(ab), np.linalg.norm(ac), np.linalg.norm(c - b))
    if not np.isfinite(scale):
        raise MorphError(f"reference points of the {what} are not finite")
    for (p, q, d) in ((names[0], names[1], ab), (names[0], names[2], ac), (names[1], names[2], c - b)):
        if np.linalg.norm(d) <= 1e-12 * max(scale, 1e-300) or scale == 0.0:
            raise MorphError(
                f"reference points {p} and {q} coincide in the {what}; pick three distinct vertices")
    sine = np.linalg.norm(np.cross(ab, ac)) / (np.linalg.norm(ab) * np.linalg.norm(ac))
    if sine < COLLINEAR_SINE:
        raise MorphError(
            f"reference points {'/'.join(names)} are (nearly) collinear in the {what}; "
            "pick C away from the line through A and B")


def canonical_frame(a, b, c):
    """The frame of 5.1 from the positions of A, B, C.

    a, b, c : (3,) float. Returns :class:`Frame`. Raises :class:`MorphError`
    when the points coincide or are collinear.
    """
    a, b, c = (np.asarray(p, float) for p in (a, b, c))
    check_reference_points(a, b, c)
    T = -a
    u = (b - a) / np.linalg.norm(b - a)
    ex = np.array([1.0, 0.0, 0.0])
    cross = np.cross(u, ex)
    s, cos = np.linalg.norm(cross), float(np.clip(u @ ex, -1.0, 1.0))
    alpha = float(np.arctan2(s, cos))
    if s > 1e-12:
        R = cross / s
    else:  # B already on the x axis (alpha = 0) or on -x (alpha = pi): any axis normal to x
        R = np.array([0.0, 0.0, 1.0])
    M1 = axis_angle_matrix(R, alpha)
    cc = M1 @ (c - a)
    beta = float(-np.arctan2(cc[2], cc[1]))
    M = x_rotation(beta) @ M1
    return Frame(T=T, R=R, alpha=alpha, beta=beta, M=M)


def to_canonical(points, frame):
    """Place ``points`` (n, 3) canonically with ``frame``; returns (n, 3)."""
    return (np.asarray(points, float) + frame.T) @ frame.M.T


def interpolated_motion(frame0, frame1, t, rigid="slerp"):
    """The rigid motion added back at time t (paper 5.4).

    Returns (Q, d): ``world = canonical @ Q.T + d`` with Q (3, 3) a rotation
    and d (3,). At t = 0 it inverts ``frame0``, at t = 1 ``frame1`` exactly.
    ``rigid="paper"``: eq. (9)-(12) (R_t normalised to a unit axis);
    ``rigid="slerp"``: quaternion slerp of the inverse frame rotations and a
    linear path of A. Both extrapolate for t outside [0, 1].
    """
    t = float(t)
    if rigid == "paper":
        beta_t = -((1 - t) * frame0.beta + t * frame1.beta)  # eq. (9)
        R_t = (1 - t) * frame0.R + t * frame1.R  # eq. (10)
        norm = np.linalg.norm(R_t)
        if norm < 1e-12:  # opposite axes half way: the angle there is immaterial, keep an axis
            R_t, norm = frame0.R if t < 0.5 else frame1.R, 1.0
        alpha_t = -((1 - t) * frame0.alpha + t * frame1.alpha)  # eq. (11)
        T_t = -((1 - t) * frame0.T + t * frame1.T)  # eq. (12)
        Q = axis_angle_matrix(R_t / norm, alpha_t) @ x_rotation(beta_t)
        return Q, T_t
    if rigid == "slerp":
        r0 = Rotation.from_matrix(frame0.M.T)
        r1 = Rotation.from_matrix(frame1.M.T)
        rt = r0 * Rotation.from_rotvec(t * (r0.inv() * r1).as_rotvec())
        if t == 0.0:
            Q = frame0.M.T
        elif t == 1.0:
            Q = frame1.M.T
        else:
            Q = rt.as_matrix()
        return Q, -((1 - t) * frame0.T + t * frame1.T)
    raise MorphError(f"rigid must be 'slerp' or 'paper', not {rigid!r}")
