"""One morph through several keys: core.morph_tets_sequence and core.morph_sequence."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from strain_morph import core
from strain_morph.core import MorphError, morph_tets, morph_tets_sequence
from strain_morph.core.meshes import bend, box_tets, twist
from strain_morph.core.splines import KeySpline, RotationSpline
from strain_morph.core.strain import signed_volumes

from test_surface import RES, bent, diagonal, ellipsoid, enclosed_volume

ROD = box_tets((20, 2, 2), (10.0, 1.0, 1.0))
BAR = box_tets((16, 2, 2), (8.0, 1.0, 1.0))


def section(points, x):
    return np.flatnonzero(np.isclose(points[:, 0], x))


def corner(points, x, y, z):
    return int(np.flatnonzero(np.all(np.isclose(points, [x, y, z]), axis=1))[0])


def bend_angle(X, P, length):
    """Degrees between the end sections of a bar along x (0 unbent, 180 a half circle)."""

    def normal(x, inward):
        idx = section(P, x)
        d = X[idx] - X[idx].mean(axis=0)
        n = np.linalg.svd(d)[2][2]
        along = X[section(P, inward)].mean(axis=0) - X[idx].mean(axis=0)
        return n * np.sign(n @ along)

    u, v = normal(0.0, 0.5), -normal(length, length - 0.5)
    return float(np.degrees(np.arccos(np.clip(u @ v, -1.0, 1.0))))


def volume(X, T, sign):
    return float(np.sum(signed_volumes(X, T) * sign))


# ------------------------------------------------------------------------------- splines


def test_key_spline_is_exact_c1_and_the_chord_for_two_keys():
    kt = np.array([0.0, 0.25, 1.0, 1.5])
    s = KeySpline(kt)
    values = np.array([0.0, 3.0, -1.0, 2.0])
    for k, t in enumerate(kt):
        assert s(t, values) == values[k]
    for t in (0.25, 1.0):  # one-sided slopes agree at the interior keys
        h = 1e-7
        left = (s(t, values) - s(t - h, values)) / h
        right = (s(t + h, values) - s(t, values)) / h
        assert abs(left - right) < 1e-4 * max(abs(left), 1.0)
    # Bessel's tangent: exact for a quadratic on uneven key times
    q = kt**2
    assert abs((s(0.25 + 1e-7, q) - s(0.25 - 1e-7, q)) / 2e-7 - 0.5) < 1e-6
    # beyond the ends: the end tangent (the chord of the end segment)
    assert s(2.0, values) == pytest.approx(2.0 + 0.5 * (2.0 - -1.0) / 0.5)
    two = KeySpline([0.0, 1.0])
    for t in (-0.3, 0.0, 0.37, 1.0, 1.6):
        assert two(t, [np.zeros(2), np.array([1.5, -2.0])]).tolist() == (t * np.array([1.5, -2.0])).tolist()


def test_key_spline_stops_at_a_turn_and_when_monotone_never_overshoots():
    kt = [0.0, 0.25, 1.0]
    s = KeySpline(kt, monotone=True).curve([0.0, 150.0, 180.0])  # fast, then slow
    ts = np.linspace(0.25, 1.0, 301)
    got = np.array([s(t) for t in ts])
    assert np.all(np.diff(got) >= 0) and got.max() <= 180.0
    back = KeySpline(kt).curve([0.0, 150.0, 100.0])  # turning back at the key: it rests there
    h = 1e-6
    for side in (h, -h):  # zero slope beside chords of 600 and 67 per unit of time
        assert abs(back(0.25 + side) - back(0.25)) / h < 1e-2
    assert max(back(t) for t in np.linspace(0, 1, 201)) <= 150.0


def test_rotation_spline_continues_through_180_degrees_between_keys():
    about_z = [Rotation.from_rotvec([0, 0, np.radians(a)]).as_matrix() for a in (0, 100, 290)]
    r = RotationSpline([0.0, 0.5, 1.0], about_z)
    angles = [Rotation.from_matrix(r(t)).as_rotvec()[2] for t in np.linspace(0, 1, 41)]
    turned = np.degrees(np.unwrap(angles))
    assert np.all(np.diff(turned) > 0)  # the long way on, never back through the short way
    assert turned[-1] == pytest.approx(290.0)


# ------------------------------------------------------------------------------- tet meshes


def test_two_keys_are_morph_tets():
    P, T = box_tets((8, 2, 2), (4.0, 1.0, 1.0))
    R = Rotation.from_rotvec([0.3, 1.2, -0.4]).as_matrix()
    times = [-0.3, 0.0, 0.13, 0.5, 0.77, 1.0, 1.4]
    for target, kw in ((bend(P, np.pi / 2) @ R.T + [1, 2, 3], {}),
                       (bend(P, np.pi / 2), dict(interpolation="length")),
                       (twist(P, 2.0) @ R.T, dict(rigid="paper")),
                       (bend(P, np.pi / 2), dict(volume="strain"))):
        a = morph_tets(P, T, target, times, **kw)
        b = morph_tets_sequence(P, T, [P, target], [0.0, 1.0], times, **kw)
        assert np.abs(a.frames - b.frames).max() <= 1e-9 * np.abs(a.frames).max()
        assert b.anchors == a.anchors and b.times.tolist() == list(times)


def test_rod_twisted_0_90_270_stays_on_the_continuous_branch_c1_in_time():
    P, T = ROD
    keys = [P, twist(P, np.pi / 2), twist(P, 1.5 * np.pi)]
    # A, B, C on the twisting end: the frames turn 90 and then 180 more degrees
    anchors = (corner(P, 10, 0.5, 0.5), corner(P, 10, 0, 0), corner(P, 10, 0, 1))
    h = 1e-3
    times = np.sort(np.r_[np.linspace(0.0, 1.0, 41), 0.5 - h, 0.5 + h])
    r = morph_tets_sequence(P, T, keys, [0.0, 0.5, 1.0], times, anchors=anchors)
    tip, base = corner(P, 10, 1, 1), corner(P, 0, 1, 1)
    tip_c, base_c = corner(P, 10, 0.5, 0.5), corner(P, 0, 0.5, 0.5)

    def turn(X):
        axis = X[tip_c] - X[base_c]
        axis /= np.linalg.norm(axis)
        a, b = X[tip] - X[tip_c], X[base] - X[base_c]
        a, b = a - (a @ axis) * axis, b - (b @ axis) * axis
        return np.arctan2(np.cross(b, a) @ axis, a @ b)

    angle = np.degrees(np.unwrap([turn(X) for X in r.frames]))
    assert np.abs(r.frames[-1] - keys[2]).max() <= 1e-6 * diagonal(P)
    assert angle[-1] == pytest.approx(270.0, abs=1e-6)  # not -90: the shortest path from the source
    assert np.all(np.diff(angle) > 0)
    i = int(np.flatnonzero(times == 0.5)[0])
    assert angle[i] == pytest.approx(90.0, abs=1e-6)
    left = (angle[i] - angle[i - 1]) / h
    right = (angle[i + 1] - angle[i]) / h
    assert abs(left - right) < 0.02 * abs(left)
    # stitched pairwise, the twist rate jumps at the key (90 then 180 degrees per half)
    assert left == pytest.approx(270.0, rel=0.05)


def test_velocity_is_continuous_at_an_uneven_interior_key_where_stitching_jumps():
    P, T = BAR
    keys = [P, bend(P, np.radians(150)), bend(P, np.pi)]
    kt, tk, h = [0.0, 0.25, 1.0], 0.25, 1e-3

    def jump(left, right):
        mean = 0.5 * (np.linalg.norm(left, axis=1).mean() + np.linalg.norm(right, axis=1).mean())
        return np.linalg.norm(left - right, axis=1).max() / mean

    r = morph_tets_sequence(P, T, keys, kt, [tk - h, tk, tk + h])
    spline = jump((r.frames[1] - r.frames[0]) / h, (r.frames[2] - r.frames[1]) / h)
    a = morph_tets(keys[0], T, keys[1], [1.0 - h / 0.25, 1.0])
    b = morph_tets(keys[1], T, keys[2], [0.0, h / 0.75])
    stitched = jump((a.frames[1] - a.frames[0]) / h, (b.frames[1] - b.frames[0]) / h)
    assert spline < 0.05
    assert stitched > 0.5


def test_monotone_tangents_do_not_bend_past_a_late_key_where_smooth_ones_do():
    P, T = BAR
    keys = [P, bend(P, np.radians(150)), bend(P, np.pi)]

    def turn(X):  # degrees between the end cells' directions, 0 to 360 (about z)
        u = X[section(P, 0.5)].mean(0) - X[section(P, 0.0)].mean(0)
        v = X[section(P, 8.0)].mean(0) - X[section(P, 7.5)].mean(0)
        return np.degrees(np.arctan2(np.cross(u, v)[2], u @ v)) % 360

    times = np.linspace(0.25, 1.0, 31)
    last = turn(keys[2])
    smooth = [turn(X) for X in morph_tets_sequence(P, T, keys, [0, 0.25, 1], times).frames]
    monotone = [turn(X) for X in morph_tets_sequence(P, T, keys, [0, 0.25, 1], times,
                                                      tangents="monotone").frames]
    assert max(smooth) > last + 10.0  # carried on by its speed at the early key, and back
    assert max(monotone) <= last + 1e-6 and np.all(np.diff(monotone) > -1e-6)


@pytest.mark.parametrize("interpolation", ["linear", "length"])
def test_exact_at_every_key_and_between_them_a_bend(interpolation):
    P, T = BAR
    angles = (0.0, 70.0, 100.0, 160.0)
    keys = [bend(P, np.radians(a)) if a else P for a in angles]
    kt = [0.0, 0.2, 0.7, 1.0]
    times = np.array([0.0, 0.1, 0.2, 0.45, 0.7, 0.85, 1.0])
    r = morph_tets_sequence(P, T, keys, kt, times, interpolation=interpolation)
    d = diagonal(P)
    for t, X in zip(kt, keys):
        assert np.abs(r.frames[list(times).index(t)] - X).max() <= 1e-6 * d
    # a bend's stretches grow with its curvature: its angle follows the spline of the key angles
    expected = [KeySpline(kt)(t, np.array(angles)) for t in times]
    got = [bend_angle(X, P, 8.0) for X in r.frames]
    assert np.abs(np.subtract(got, expected)).max() < 0.5
    assert abs(expected[3] - 85.0) > 5  # not the straight line between the keys
    sign = np.sign(signed_volumes(P, T))
    for X in r.frames:
        assert abs(volume(X, T, sign) / volume(P, T, sign) - 1) < 0.02


def test_a_frame_does_not_depend_on_the_other_times_nor_on_the_key_times_scale():
    P, T = BAR
    keys = [P, bend(P, np.radians(60)), bend(P, np.radians(80))]
    a = morph_tets_sequence(P, T, keys, [0.0, 0.3, 1.0], [0.43])
    many = np.sort(np.r_[np.linspace(0, 1, 9), 0.43])
    b = morph_tets_sequence(P, T, keys, [0.0, 0.3, 1.0], many)
    assert np.abs(a.frames[0] - b.frames[list(many).index(0.43)]).max() <= 1e-4 * diagonal(P)
    # the same sequence on other key times is the same motion, rescaled in time
    c = morph_tets_sequence(P, T, keys, [2.0, 2.6, 4.0], [2.86])
    assert np.abs(c.frames[0] - a.frames[0]).max() <= 1e-6 * diagonal(P)
    assert c.times.tolist() == [2.86]


def test_exaggeration_past_the_last_key_keeps_the_volume():
    P, T = BAR
    keys = [P, bend(P, np.pi / 4), bend(P, np.pi / 2)]
    r = morph_tets_sequence(P, T, keys, [0.0, 0.5, 1.0], [1.0, 1.5])
    assert bend_angle(r.frames[1], P, 8.0) == pytest.approx(135.0, abs=3.0)
    sign = np.sign(signed_volumes(P, T))
    v0 = volume(P, T, sign)
    assert abs(volume(r.frames[1], T, sign) / v0 - 1) < 0.02
    linear = P + 1.5 * (keys[-1] - P)  # extrapolating positions
    assert abs(volume(linear, T, sign) / v0 - 1) > 0.2
    assert bend_angle(linear, P, 8.0) < 115.0


def test_extrapolation_where_a_stretch_vanishes_is_refused_naming_the_time():
    P, T = box_tets((4, 2, 2), (4.0, 1.0, 1.0))
    squashed = P * [0.5, 1.0, 1.0]
    for interpolation in ("linear", "length"):
        with pytest.raises(MorphError, match=r"t = 2\.5"):
            morph_tets_sequence(P, T, [P, squashed], [0.0, 1.0], [0.0, 2.5],
                                interpolation=interpolation)
    # canonical axes = world axes: lengths along x linear in t, 1 + 1.5 (0.5 - 1) = 0.25
    anchors = (corner(P, 0, 0, 0), corner(P, 4, 0, 0), corner(P, 0, 1, 0))
    r = morph_tets_sequence(P, T, [P, squashed], [0.0, 1.0], [1.5], interpolation="length",
                            anchors=anchors)
    expected = P * [0.25, 1.0, 1.0]
    dist = lambda X: np.linalg.norm(X[:, None] - X[None], axis=2)  # noqa: E731
    assert np.abs(dist(r.frames[0]) - dist(expected)).max() < 1e-4


def test_a_tet_whose_curve_would_overshoot_out_of_the_deformations_eases_into_its_keys():
    # x squashed to 0.2 at t = 0.5 and 0.1 at 1: the smooth curve of eps_x passes -1/2 (no
    # length) after t = 0.5; with a zero tangent at that key and the chord at the last, half way
    # the Hermite weights of the keys are (1 - u)(1 + u(1 - u)) = 0.625 and 0.375 (the volume
    # the strain implies, so that the strain curve is met exactly)
    P, T = box_tets((4, 2, 2), (4.0, 1.0, 1.0))
    keys = [P, P * [0.2, 1.0, 1.0], P * [0.1, 1.0, 1.0]]
    anchors = (corner(P, 0, 0, 0), corner(P, 4, 0, 0), corner(P, 0, 1, 0))
    r = morph_tets_sequence(P, T, keys, [0.0, 0.5, 1.0], [0.5, 0.75, 1.0], anchors=anchors,
                            volume="strain")
    assert r.warnings == [] and all(s["converged"] for s in r.stats)
    eps = 0.5 * (np.array([0.2, 0.1]) ** 2 - 1)
    assert np.ptp(r.frames[1][:, 0]) == pytest.approx(4 * np.sqrt(1 + 2 * (eps @ [0.625, 0.375])),
                                                      rel=1e-5)
    only = morph_tets_sequence(P, T, keys, [0.0, 0.5, 1.0], [0.5], anchors=anchors,
                               volume="strain")
    assert np.array_equal(only.frames[0], r.frames[0])  # the easing does not depend on the times


def test_easing_at_the_keys_keeps_each_segment_between_its_keys():
    spline = KeySpline([0.0, 0.3, 0.5, 1.0])
    values = np.random.default_rng(2).normal(size=(4, 2))
    smooth = spline.curve(values)
    eased = spline.curve(values)
    eased.ease_at_keys(np.array([True, False]))
    for k in range(3):
        t0, t1 = spline.times[k], spline.times[k + 1]
        for u in np.linspace(0, 1, 11):
            t = t0 + u * (t1 - t0)
            v = eased(t)
            lo, hi = np.minimum(values[k], values[k + 1]), np.maximum(values[k], values[k + 1])
            assert lo[0] - 1e-12 <= v[0] <= hi[0] + 1e-12  # the eased row stays between
            assert v[1] == smooth(t)[1]  # the other row keeps its curve
    for t in spline.times[1:-1]:  # and stops at the interior keys
        assert abs(eased(t + 1e-6)[0] - eased(t - 1e-6)[0]) < 1e-9


def test_positivity_on_an_interval_is_proven_only_where_it_holds():
    from strain_morph.core.sequence import _stays_positive

    # columns: positive, positive but close to 0 at u = 0.5, negative on a sliver 2e-3 wide
    # (narrower than any sampling would see), a degree-9 polynomial positive throughout
    def values(t):
        u = np.full(1, t)
        return np.column_stack([1 + u, (u - 0.5) ** 2 + 1e-4, (u - 0.3) ** 2 - 1e-6,
                                1.5 + np.prod([u - r for r in np.linspace(0, 1, 9)], axis=0)])

    rows = np.zeros(1, int)
    for columns, expected in (([0], True), ([1], True), ([2], False), ([3], True),
                              ([0, 1, 3], True), ([0, 2], False)):
        got = _stays_positive(lambda t: values(t)[:, columns], 0.0, 1.0, rows)
        assert got.tolist() == [expected], columns


def _bad_sequences():
    P, T = box_tets((2, 1, 1))
    Q = P * 1.1
    nan = Q.copy()
    nan[3, 1] = np.nan
    flipped = P.copy()
    flipped[:, 0] *= -1
    return [
        (dict(keys=[P], key_times=[0.0]), "at least two keys"),
        (dict(keys=[P, Q, Q * 1.1], key_times=[0.0, 0.6, 0.5]), "strictly increasing"),
        (dict(keys=[P, Q], key_times=[0.0, 0.0]), "strictly increasing"),
        (dict(keys=[P, Q], key_times=[0.0, 0.5, 1.0]), "one time per key"),
        (dict(keys=[P, Q[:-1]], key_times=[0.0, 1.0]), "key 1 has"),
        (dict(keys=[P, nan], key_times=[0.0, 1.0]), "key 1 has NaN"),
        (dict(keys=[P, Q], key_times=[0.0, np.nan]), "finite"),
        (dict(keys=[P, Q, flipped], key_times=[0.0, 0.5, 1.0]), "inverted or flat in key 2"),
        (dict(keys=[P, Q], key_times=[0.0, 1.0], times=[0.5, 0.2]), "sorted"),
        (dict(keys=[P, Q], key_times=[0.0, 1.0], interpolation="cubic"), "interpolation"),
        (dict(keys=[P, Q], key_times=[0.0, 1.0], tangents="cubic"), "tangents"),
    ]


@pytest.mark.parametrize("args,message", _bad_sequences())
def test_bad_sequence_input_is_a_morph_error(args, message):
    P, T = box_tets((2, 1, 1))
    args = dict(dict(times=[0.0, 0.5, 1.0]), **args)
    with pytest.raises(MorphError, match=message):
        morph_tets_sequence(None, T, args.pop("keys"), args.pop("key_times"), args.pop("times"),
                            **args)


# ------------------------------------------------------------------------------- surfaces


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("tets")


def test_surface_two_keys_are_morph_surface_and_three_keys_exact(cache):
    P, F = ellipsoid()
    Q = bent(P)
    times = np.array([0.0, 0.3, 0.6, 1.0, 1.2])
    a = core.morph_surface(P, Q, F, times, resolution=RES, cache_dir=cache)
    b = core.morph_sequence([P, Q], F, [0.0, 1.0], times, resolution=RES, cache_dir=cache)
    assert np.abs(a.frames - b.frames).max() <= 1e-9 * np.abs(a.frames).max()
    assert b.anchors == a.anchors and b.fit == [a.fit]

    keys = [P, bent(P, np.pi / 4), bent(P, np.pi / 2)]
    kt = [0.0, 0.4, 1.0]
    times = np.array([0.0, 0.2, 0.4, 0.7, 1.0])
    r = core.morph_sequence(keys, F, kt, times, resolution=RES, cache_dir=cache)
    d = diagonal(P)
    for t, X in zip(kt, keys):
        assert np.abs(r.frames[list(times).index(t)] - X).max() <= 1e-6 * d
    v0 = enclosed_volume(P, F)
    for X in r.frames:
        assert abs(enclosed_volume(X, F) / v0 - 1) < 0.03
    with pytest.raises(MorphError, match="key 2 has"):
        core.morph_sequence([P, Q, Q[:-1]], F, [0.0, 0.5, 1.0], [0.5], resolution=RES,
                            cache_dir=cache)


def test_the_keys_fits_embed_the_source_once_and_report_progress_as_one(tmp_path, monkeypatch):
    from strain_morph.core import surface

    calls = []
    for name in ("embed_points", "barycentric"):   # a search (fTetWild), or the lattice's hosts
        real = getattr(surface, name)
        monkeypatch.setattr(surface, name, lambda *a, real=real: calls.append(1) or real(*a))
    P, F = ellipsoid()
    keys = [P, bent(P, np.pi / 4), bent(P, np.pi / 2), bent(P, 3 * np.pi / 4)]
    seen = []
    r = core.morph_sequence(keys, F, [0.0, 0.3, 0.6, 1.0], [0.5], resolution=RES,
                            cache_dir=tmp_path, progress=lambda f, m: seen.append((f, m)))
    assert len(calls) == 1 and len(r.fit) == 3
    fits = [f for f, m in seen if "fit" in m]
    assert len(fits) > 3 and fits == sorted(fits)  # one progress through the keys' fits
    assert r.timings["fit"] > 0 and r.timings["embed"] > 0


def test_length_rule_through_two_keys_is_the_two_shape_morph_of_a_stretched_sheared_block():
    # both axes stretched 4x, 18 degrees apart: linear shear would leave the deformations
    # part way (interpolation.py); through the keys the cosines of the axes' angles are splined
    F = np.array([[4.0, 4 * np.cos(0.1 * np.pi), 0], [0, 4 * np.sin(0.1 * np.pi), 0], [0, 0, 1]])
    P, T = box_tets((2, 1, 1), (2.0, 1.0, 1.0))
    anchors = (corner(P, 0, 0, 0), corner(P, 2, 0, 0), corner(P, 0, 1, 0))
    times = np.linspace(0, 1, 9)
    seq = morph_tets_sequence(P, T, [P, P @ F.T], [0.0, 1.0], times, interpolation="length",
                              anchors=anchors)
    two = morph_tets(P, T, P @ F.T, times, interpolation="length", anchors=anchors)
    assert seq.warnings == [] and all(s["converged"] for s in seq.stats)
    np.testing.assert_allclose(seq.frames, two.frames, atol=1e-5)


def test_through_keys_every_volume_ratio_follows_the_keys_spline():
    """x stretched 2x at t = 0.5 and 3x at 1: the volume ratios 1, 2, 3 lie on a line, so the
    spline through them is 1 + 2 t; eps_x follows the spline through 0, 1.5, 4, and the strain
    takes that volume keeping its shape (as for two keys, test_pipeline): C = s diag(c, 1, 1),
    c = 1 + 2 eps_x, s = ((1 + 2 t)^2 / c)^(1/3), reached exactly."""
    P, T = box_tets((2, 1, 1), (2.0, 1.0, 1.0))
    keys = [P, P * [2.0, 1.0, 1.0], P * [3.0, 1.0, 1.0]]
    anchors = (corner(P, 0, 0, 0), corner(P, 2, 0, 0), corner(P, 0, 1, 0))
    times = [0.25, 0.75]
    r = morph_tets_sequence(P, T, keys, [0.0, 0.5, 1.0], times, anchors=anchors)
    eps = KeySpline([0.0, 0.5, 1.0]).curve(np.array([0.0, 1.5, 4.0]))
    for t, X in zip(times, r.frames):
        assert KeySpline([0.0, 0.5, 1.0]).curve(np.array([1.0, 2.0, 3.0]))(t) == pytest.approx(1 + 2 * t)
        c = 1 + 2 * eps(t)
        s = np.cbrt((1 + 2 * t) ** 2 / c)
        l, w = np.sqrt(s * c), np.sqrt(s)
        assert np.ptp(X[:, 0]) == pytest.approx(2 * l, rel=1e-6)
        assert np.ptp(X[:, 1]) == pytest.approx(w, rel=1e-6)


def test_a_seam_stays_shut_through_keys():
    from test_surface import seamed

    P, F, copies = seamed(2)
    keys = [P, bend(P, np.pi / 4), bend(P, np.pi / 2)]
    r = core.morph_sequence(keys, F, [0.0, 0.5, 1.0], np.linspace(0.0, 1.0, 7), resolution=RES)
    assert np.isfinite(r.frames).all()
    assert np.array_equal(r.frames[:, copies[:, 0]], r.frames[:, copies[:, 1]])
    assert np.array_equal(r.frames[3], keys[1])
