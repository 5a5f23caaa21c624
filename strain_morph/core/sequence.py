"""One morph through several keys: C1 in time, exact at every key, extrapolating past the ends.

``morph_tets_sequence`` (tet meshes) and ``morph_sequence`` (surfaces, through one tet mesh of
the source fitted to every key) generalize ``morph_tets`` and ``morph_surface`` from two shapes
to K >= 2 keys at strictly increasing ``key_times``:

- each key's Green strain is taken in the source's canonical frame (5.1), and per tetrahedron
  the strain follows a C1 cubic Hermite spline in time through the keys (``splines``: Bessel
  tangents on uneven key times, zero where a quantity turns back, chords at the ends): for ``interpolation="linear"`` the six
  strain components, for ``"length"`` the stretches along the canonical axes (eq. 17, so the
  tension components follow eq. 20-22 between any two keys) and the shears; with
  ``tangents="monotone"`` no quantity leaves the range of its two keys between them (no bend
  past a key), at the price of slowing down harder into a key that comes early;
- the rigid part of each piece is a C1 rotation spline on the frames of 5.1 (each key's
  rotation taken nearest the previous key's, so turns past 180 degrees stay on their branch)
  and A follows the same Hermite spline as the strains (``rigid="slerp"``); ``rigid="paper"``
  splines the parameters of eq. (9)-(12) instead;
- times beyond the last key (or before the first) follow the end tangents: exaggeration.

The solve is ``morph_tets``'s own (``pipeline.morph_keys``): the march runs on a grid of the
normalized time ``s = (t - t_0) / (t_{K-1} - t_0)`` set by the path alone (steps of 1/24 at
first and at least, through the key times, where the frame is the key exactly), so a frame
never depends on which other times were asked for. With two keys the splines are the straight lines of eq. (4) and the slerp, so the result
is ``morph_tets``'s (``morph_surface``'s) for ``key_times = (0, 1)``.
"""

from math import comb

import numpy as np

from . import surface as S
from .checks import check_anchors, check_points
from .errors import MorphError
from .interpolation import METHODS, SHEAR_AXES, check_volume, with_volume
from .map_back import SurfaceMapper
from .pipeline import _check_input as _check_tets_input, _orient, morph_keys
from .rigid_frame import axis_angle_matrix, x_rotation
from .splines import KeySpline, RotationSpline
from .strain import leading_minors, not_metric, signed_volumes, volume_ratio
from .tetrahedralize import DEFAULT_MESHER
from .weld import Weld


def check_keys(keys, key_times):
    """Keys as a list of K (n, 3) arrays and key times (K,); MorphError unless K >= 2, every key
    finite with the same vertex count, and the key times finite and strictly increasing."""
    try:
        K = len(keys)
    except TypeError as exc:
        raise MorphError("keys must be a sequence of (n, 3) vertex arrays, one per key") from exc
    if K < 2:
        raise MorphError(f"a sequence needs at least two keys (the source and one more), got {K}")
    keys = [check_points(X, f"key {k}") for k, X in enumerate(keys)]
    for k, X in enumerate(keys[1:], 1):
        if len(X) != len(keys[0]):
            raise MorphError(f"key {k} has {len(X)} vertices but the source has {len(keys[0])}; "
                             "every key must be the same mesh")
    try:
        kt = np.asarray(key_times, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise MorphError("key_times must be a sequence of numbers") from exc
    if len(kt) != K:
        raise MorphError(f"{len(kt)} key times for {K} keys; give one time per key")
    if not np.all(np.isfinite(kt)):
        raise MorphError("key times must be finite numbers")
    if np.any(np.diff(kt) <= 0):
        i = int(np.argmax(np.diff(kt) <= 0))
        raise MorphError(f"key times must be strictly increasing (key {i + 1} at {kt[i + 1]:g} "
                         f"does not come after key {i} at {kt[i]:g})")
    return keys, kt


def _normalized(key_times, times):
    """The solver's time s = (t - t_0) / span of the key times and of the requested times."""
    t0, span = key_times[0], key_times[-1] - key_times[0]
    return (key_times - t0) / span, (times - t0) / span, (lambda s: t0 + s * span)


#: Halvings of a segment before a curve not yet proven to stay a metric's is eased.
HALVINGS = 4
#: Bernstein coefficients of a polynomial of degree <= 9 on [0, 1] from its values at j / 9:
#: every leading minor of a cubic strain curve's C(u) is one.
_NODES = np.linspace(0.0, 1.0, 10)
_TO_BERNSTEIN = np.linalg.inv(np.array([[comb(9, i) * u**i * (1.0 - u) ** (9 - i) for i in range(10)]
                                        for u in _NODES]))


def _stays_positive(values_at, t0, t1, rows, halvings=HALVINGS):
    """(r,) bool: proven that every column of ``values_at(t)[rows]`` ((m, c) polynomials of
    degree <= 9 in t) stays positive on [t0, t1]: its Bernstein coefficients there, or on the
    halves of the interval (at most ``halvings`` deep), are all positive."""
    values = np.stack([values_at(t0 + u * (t1 - t0))[rows] for u in _NODES])  # (10, r, c)
    proven = np.all(np.einsum("ij,jrc->irc", _TO_BERNSTEIN, values) > 0.0, axis=(0, 2))
    if halvings and not np.all(proven):
        rest, mid = rows[~proven], 0.5 * (t0 + t1)
        proven[~proven] = (_stays_positive(values_at, t0, mid, rest, halvings - 1)
                           & _stays_positive(values_at, mid, t1, rest, halvings - 1))
    return proven


def _strain_model(spline, interpolation, times_s, to_time, volume="linear"):
    """``strain_model`` for :func:`pipeline.morph_keys`: the key strains on ``spline``.

    With ``volume="linear"`` each tet's volume ratio, the target of the solver's volume term,
    follows the same spline and the strain takes it (``interpolation.interpolate_target``:
    linear between two keys; with "strain" the solver takes the strain's own).
    A smooth curve through key metrics can overshoot out of them (near a key where a stretch is
    close to zero). Every tet keeps its smooth curves where they are proven to stay a metric
    and a positive volume ratio between the first and the last key (the leading minors of C,
    polynomials of degree 9 on each segment, and the volume ratio, a cubic, have positive
    Bernstein coefficients: :func:`_stays_positive`); the others follow
    the curve with zero tangents at the interior keys (:meth:`splines.KeyCurve.ease_at_keys`), a
    convex combination of two key metrics on every segment. So every curve is a metric's by
    construction, and which tets ease depends on the keys alone, never on the requested times.
    Beyond the keys the curves are their end chords carried on (C linear in t, whose metrics
    form an interval): requested times there whose strains are no deformation's are refused.
    """

    def undefined(s, tet, why):
        hints = ["request times closer to the keys"]
        if interpolation == "linear":
            hints.append("use length-preserving interpolation (its stretches vanish later)")
        return MorphError(f"at t = {to_time(s):.4g} the interpolated strain of tetrahedron {tet} "
                          f"is undefined ({why}); {', or '.join(hints)}")

    def model(strains):
        if interpolation == "linear":
            curves = [spline.curve(strains)]

            def strains_at(s):
                e = curves[0](s)
                return e, not_metric(e)

            def minors_at(s):
                return leading_minors(curves[0](s))
        else:
            sq = [1.0 + 2.0 * e[:, :3] for e in strains]
            for k, q in enumerate(sq):
                if np.any(q <= 0.0):
                    bad = int(np.argwhere(q <= 0.0)[0, 0])
                    raise MorphError(
                        f"length-preserving interpolation is undefined for tetrahedron {bad} "
                        f"(1 + 2 eps <= 0: it is flattened in key {k}); use linear interpolation")
            stretches = [np.ones_like(sq[0])] + [np.sqrt(q) for q in sq[1:]]
            a, b = SHEAR_AXES[:, 0], SHEAR_AXES[:, 1]
            # the lengths of the deformed canonical axes and the cosines of their angles
            # (interpolation.py)
            curves = [spline.curve(stretches),
                      spline.curve([e[:, 3:] / (q[:, a] * q[:, b]) for e, q in zip(strains, stretches)])]

            def strains_at(s):
                length = curves[0](s)
                out = np.empty((len(length), 6))
                out[:, :3] = 0.5 * (length**2 - 1.0)  # eq. (20)-(22)
                out[:, 3:] = length[:, a] * length[:, b] * curves[1](s)
                return out, np.any(length <= 0.0, axis=1) | not_metric(out)

            def minors_at(s):  # the lengths and the leading minors of the cosines' matrix
                c = curves[1](s)  # (yz, zx, xy)
                det = 1.0 + 2.0 * c[:, 0] * c[:, 1] * c[:, 2] - np.sum(c * c, axis=1)
                return np.column_stack([curves[0](s), 1.0 - c[:, 2] ** 2, det])

        # every tet's volume ratio on the same spline (interpolation.interpolate_target)
        ratio = spline.curve([volume_ratio(e) for e in strains])
        if volume == "linear":
            curves.append(ratio)

        def positive_at(s):
            if volume != "linear":
                return minors_at(s)
            return np.column_stack([minors_at(s), ratio(s)])

        rows = np.arange(len(strains[0]))
        proven = np.ones(len(rows), bool)
        for t0, t1 in zip(spline.times[:-1], spline.times[1:]):
            proven &= _stays_positive(positive_at, t0, t1, rows)
        if not np.all(proven):
            for curve in curves:
                curve.ease_at_keys(~proven)

        def strain_at(s):
            e, bad = strains_at(s)
            if np.any(bad):
                raise undefined(s, int(np.argmax(bad)), "a stretch reaches zero")
            if volume != "linear":
                return e
            J = ratio(s)
            if np.any(J <= 0.0):
                raise undefined(s, int(np.argmax(J <= 0.0)), "its volume reaches zero")
            return np.column_stack([with_volume(e, J), J])

        # fail before solving: the march passes every time from 0 to the requested ones; beyond
        # the keys a strain is a metric's on an interval, so the farthest requested times decide
        for s in np.unique(times_s):
            strain_at(s)
        return strain_at

    return model


def _motion_model(spline, rigid):
    """``motion_model`` for :func:`pipeline.morph_keys`."""

    def slerp(frames):
        rotation = RotationSpline(spline.times, [f.M.T for f in frames], spline.monotone)
        T = spline.curve([f.T for f in frames])
        return lambda s: (rotation(s), -T(s))

    def paper(frames):  # eq. (9)-(12) with each parameter on the spline
        beta = spline.curve([f.beta for f in frames])
        axis = spline.curve([f.R for f in frames])
        alpha = spline.curve([f.alpha for f in frames])
        T = spline.curve([f.T for f in frames])

        def motion(s):
            beta_t = -beta(s)
            R_t = axis(s)
            norm = np.linalg.norm(R_t)
            if norm < 1e-12:  # opposite axes: the angle there is immaterial, keep an axis
                k, u = spline.segment(s)
                R_t, norm = frames[k + (u >= 0.5)].R, 1.0
            alpha_t = -alpha(s)
            Q = axis_angle_matrix(R_t / norm, float(alpha_t)) @ x_rotation(float(beta_t))
            return Q, -T(s)

        return motion

    return slerp if rigid == "slerp" else paper


#: How the tangents at interior keys are chosen (see ``splines``).
TANGENTS = ("smooth", "monotone")


def _check_options(interpolation, rigid, tangents="smooth", volume="linear"):
    check_volume(volume)
    if tangents not in TANGENTS:
        raise MorphError(f"tangents must be one of {TANGENTS}, not {tangents!r}")
    if interpolation not in METHODS:
        raise MorphError(f"interpolation must be one of {METHODS}, not {interpolation!r}")
    if rigid not in ("slerp", "paper"):
        raise MorphError(f"rigid must be 'slerp' or 'paper', not {rigid!r}")


def morph_tets_sequence(rest, tets, keys, key_times, times, *, anchors=None,
                        interpolation="linear", rigid="slerp", tangents="smooth",
                        volume="linear", progress=None,
                        cancel=None, solver_options=None, on_frame=None, frame_weights=None):
    """Morph a tet mesh through K keys by strain-field interpolation, C1 in time.

    rest : (n, 3) the source (it must equal ``keys[0]``; given for symmetry with
    ``morph_tets``, pass None to take ``keys[0]``); tets : (m, 4) int;
    keys : (K, n, 3) or K (n, 3) arrays, K >= 2, the first the source;
    key_times : (K,) strictly increasing; times : (k,) sorted, also outside the key times
    (extrapolation along the end tangents);
    anchors, interpolation, rigid, volume, progress, cancel, solver_options, on_frame,
    frame_weights :
    as ``morph_tets`` (automatic frames: the vertices identical in every key, else all);
    tangents : "smooth" (default: the parabola's slope at a key, zero where a quantity turns
    back there) or "monotone" (also limited so that nothing overshoots its keys between them;
    slows down harder into an early key), see ``splines``.
    Returns :class:`MorphResult`; the frames at the key times are the keys exactly. With two
    keys at times (0, 1) it is ``morph_tets(keys[0], tets, keys[1], times)``.
    Raises :class:`MorphError` for bad input and where the interpolated strain is undefined at
    a requested time (the message names it), :class:`Cancelled` when cancelled.
    """
    keys, key_times = check_keys(keys, key_times)
    if rest is not None:
        rest = check_points(rest, "rest")
        if rest.shape != keys[0].shape or not np.array_equal(rest, keys[0]):
            raise MorphError("rest must be the first key (the source)")
    rest = keys[0]
    _check_options(interpolation, rigid, tangents, volume)
    rest, tets, _, times = _check_tets_input(rest, tets, keys[1], times)
    if anchors is not None:
        anchors = check_anchors(anchors, len(rest))
    tets = _orient(rest, keys[1], tets)
    for k, X in enumerate(keys[2:], 2):
        inverted = signed_volumes(X, tets) <= 0
        if np.any(inverted):
            raise MorphError(
                f"{int(inverted.sum())} tetrahedra are inverted or flat in key {k} "
                f"(first: {int(np.argmax(inverted))}); a strain morph cannot pass through them")
    key_s, times_s, to_time = _normalized(key_times, times)
    spline = KeySpline(key_s, monotone=tangents == "monotone")
    names = ["source"] + [f"key {k}" for k in range(1, len(keys))]
    if len(keys) == 2:
        names[1] = "target"
    r = morph_keys(rest, tets, keys, key_s, times_s, anchors=anchors,
                   strain_model=_strain_model(spline, interpolation, times_s, to_time, volume),
                   blend_model=spline.curve, motion_model=_motion_model(spline, rigid),
                   progress=progress,
                   cancel=cancel, solver_options=solver_options, names=names, on_frame=on_frame,
                   frame_weights=frame_weights)
    for s, stat in zip(times, r.stats):
        stat["time"] = float(s)
    r.times = times.copy()
    return r


def morph_sequence(keys, faces, key_times, times, *, anchors=None, interpolation="linear",
                   rigid="slerp", tangents="smooth", volume="linear", resolution=None,
                   progress=None, cancel=None,
                   in_process=False, cache_dir=None, solver_options=None,
                   mesher=DEFAULT_MESHER, rotation_fits=None):
    """Morph a triangle surface through K keys (the same surface in K shapes), C1 in time.

    keys : (K, n, 3) or K (n, 3) arrays, K >= 2, the first the source; faces : (f, 3) int;
    key_times : (K,) strictly increasing; times : (k,) sorted, also outside the key times.
    The stages of ``surface.run_stages`` (``morph_surface`` is their two-key case): one tet
    mesh of the source, fitted to every key with the fit of ``morph_surface`` (each fit cached
    under ``morph_surface``'s own key for that pair), is morphed by
    :func:`morph_tets_sequence`; the surface rides on it with the gradient-domain layer, each
    key's residual interpolated on the same spline (``map_back.SurfaceMapper``;
    ``tangents`` as :func:`morph_tets_sequence`). Tets inverted in the fit of any key are left
    out of the solve. The other arguments are ``morph_surface``'s (automatic anchors towards
    the last key). Returns :class:`surface.SurfaceMorphResult` whose ``tet_mesh`` is
    (tet_points, tets, fitted last key) and whose ``fit`` is the list of the keys' fit
    figures; frames at the key times are the keys exactly; with two keys at (0, 1) it is
    ``morph_surface``'s result.
    """
    keys, key_times = check_keys(keys, key_times)
    source = keys[0]
    for k, X in enumerate(keys[1:], 1):  # faces, areas and times, as for a pair
        _, _, faces_k, times_k = S._check_input(source, X, faces, times)
    faces, times = faces_k, times_k
    _check_options(interpolation, rigid, tangents, volume)
    if anchors is not None:
        anchors = check_anchors(anchors, len(source), "surface vertex")
    weld = Weld(keys, faces)  # copies of a vertex (a seam) morph as one
    keys, faces, anchors = weld.keys, weld.faces, weld.welded(anchors)

    def solve(tets, key_tets, tet_anchors, frame_weights, progress, on_frame):
        return morph_tets_sequence(None, tets, key_tets, key_times, times, anchors=tet_anchors,
                                   interpolation=interpolation, rigid=rigid, tangents=tangents,
                                   volume=volume,
                                   progress=progress, cancel=cancel,
                                   solver_options=solver_options, on_frame=on_frame,
                                   frame_weights=frame_weights)

    def map_back(tet_mesh, embedding, scale):
        key_s, times_s, _ = _normalized(key_times, times)
        return SurfaceMapper(keys, faces, tet_mesh, embedding, times_s, scale,
                             KeySpline(key_s, monotone=tangents == "monotone"), still=anchors is None,
                             linear_volume=volume == "linear", rotation_fits=rotation_fits)

    result = S.run_stages(keys, faces, solve, map_back, anchors=anchors, resolution=resolution,
                          progress=progress, cancel=cancel, in_process=in_process,
                          cache_dir=cache_dir, mesher=mesher)
    key_s, times_s, _ = _normalized(key_times, times)  # the keys' frames as the mapper has them
    return weld.unweld_result(result, [(times_s == t, k) for k, t in enumerate(key_s)],
                              anchors is None)
