"""Volumetric ARAP fit of a target tet mesh to a target surface (strain_morph/core/target_fit.py)."""

import threading

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from strain_morph.core import Cancelled
from strain_morph.core import target_fit
from strain_morph.core.meshes import box_tets
from strain_morph.core.strain import signed_volumes, vertex_rotations
from strain_morph.core.meshes import vertex_areas
from strain_morph.core.target_fit import fit_target, tet_rotations

grid = box_tets  # structured tet mesh of a box (Kuhn subdivision)


def random_embedding(tet_points, tets, n, rng):
    """n points at random barycentric positions in random tets (all inside)."""
    ti = rng.integers(0, len(tets), n)
    b = rng.dirichlet(np.ones(4), n)
    pts = np.einsum("nk,nkj->nj", b, tet_points[tets[ti]])
    return ti, b, pts


def embedded(ti, b, tets, X):
    return np.einsum("nk,nkj->nj", b, X[tets[ti]])


def volume_ratios(X0, X, tets):
    return signed_volumes(X, tets) / signed_volumes(X0, tets)


def test_tet_rotations_of_a_rigid_motion_are_that_rotation():
    X0, tets = grid((2, 2, 2), (1.0, 1.0, 1.0))
    Q = Rotation.from_rotvec([0.4, -1.1, 0.7]).as_matrix()
    X = X0 @ Q.T + [3.0, -2.0, 1.0]
    R = tet_rotations(X0, tets, X)
    assert np.abs(R - Q).max() < 1e-12
    Rk = tet_rotations(X0, tets, np.stack([X0, X]))
    assert Rk.shape == (2, len(tets), 3, 3)
    assert np.abs(Rk[0] - np.eye(3)).max() < 1e-12 and np.abs(Rk[1] - Q).max() < 1e-12


def test_vertex_rotations_rigid_and_bent():
    X0, tets = grid((4, 2, 2), (4.0, 1.0, 1.0))
    Q = Rotation.from_rotvec([1.0, 0.2, -0.4]).as_matrix()
    V = vertex_rotations(X0, tets, np.stack([X0, X0 @ Q.T - 1.0]))
    assert V.shape == (2, len(X0), 3, 3)
    assert np.abs(V[0] - np.eye(3)).max() < 1e-12 and np.abs(V[1] - Q).max() < 1e-12
    # a twist about x: the frame at x turns by the local twist angle
    ang = 0.3 * X0[:, 0]
    c, s_ = np.cos(ang), np.sin(ang)
    y, z = X0[:, 1] - 0.5, X0[:, 2] - 0.5
    X = np.stack([X0[:, 0], 0.5 + c * y - s_ * z, 0.5 + s_ * y + c * z], axis=1)
    got = Rotation.from_matrix(vertex_rotations(X0, tets, X)).as_rotvec()
    mid = (X0[:, 0] > 0.5) & (X0[:, 0] < 3.5)  # end vertices see only one side
    # the neighbourhood reaches one cell (0.3 rad of twist) either way, unevenly (Kuhn cells):
    # within half a cell's twist of the vertex's own angle, and about the x axis
    assert np.abs(got[mid, 0] - ang[mid]).max() < 0.15
    assert np.abs(got[mid, 1:]).max() < 0.15


def test_rigid_target_gives_the_rigid_motion_of_every_tet_vertex():
    rng = np.random.default_rng(2)
    X0, tets = grid((4, 2, 2), (2.0, 1.0, 1.0))
    ti, b, src = random_embedding(X0, tets, 300, rng)
    Q = Rotation.from_rotvec([2.0, 0.5, -0.3]).as_matrix()
    d = np.array([0.5, 4.0, -1.0])
    X, info = fit_target(X0, tets, ti, b, src @ Q.T + d)
    assert np.abs(X - (X0 @ Q.T + d)).max() < 1e-9
    assert info["inverted"] == 0 and info["residual_max"] < 1e-9


def test_bent_bar_is_followed_closely_without_inversions():
    rng = np.random.default_rng(3)
    X0, tets = grid((10, 2, 2), (5.0, 1.0, 1.0))
    ti, b, src = random_embedding(X0, tets, 2000, rng)

    def bend(p, angle=np.pi / 2):  # circular arc of the centre line, lengths kept
        r = 5.0 / angle
        a = p[:, 0] / r
        rad = r - (p[:, 1] - 0.5)
        return np.stack([rad * np.sin(a), r - rad * np.cos(a) + 0.5, p[:, 2]], axis=1)

    target = bend(src)
    X, info = fit_target(X0, tets, ti, b, target)
    assert info["inverted"] == 0
    ratio = volume_ratios(X0, X, tets)
    assert ratio.min() > 0.5
    # soft surface weights: the fit is pulled most of the way (the rest is the residual that
    # morph_surface carries in local frames) ...
    moved = np.linalg.norm(target - src, axis=1).max()
    res = np.linalg.norm(embedded(ti, b, tets, X) - target, axis=1)
    assert res.max() < 0.1 * moved
    # ... and the interior follows the bend too (ARAP, not just the constrained points)
    assert np.abs(X - bend(X0)).max() < 0.1 * moved


def test_vertex_areas_are_a_third_of_each_triangle():
    # a unit square in two triangles (area 1/2 each) and a loose vertex
    P = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [5, 5, 5]], float)
    F = np.array([[0, 1, 2], [0, 2, 3]])
    np.testing.assert_allclose(vertex_areas(P, F), [1 / 3, 1 / 6, 1 / 3, 1 / 6, 0], atol=1e-15)
    assert vertex_areas(P * 3, F).sum() == pytest.approx(9.0)


def test_a_point_split_in_two_halves_fits_as_the_point():
    # with weights, the surface term is an integral: a point counted twice with half its weight
    # each is the same term, so the fit is the same (a tessellation that puts more vertices
    # somewhere does not pull the fit there)
    rng = np.random.default_rng(11)
    X0, tets = grid((6, 2, 2), (3.0, 1.0, 1.0))
    ti, b, src = random_embedding(X0, tets, 400, rng)
    target = src * [1.3, 0.9, 1.0] + 0.2 * np.sin(src[:, [0]]) * [0.0, 1.0, 0.5]
    w = rng.uniform(0.5, 2.0, len(src))
    X, info = fit_target(X0, tets, ti, b, target, point_weights=w)
    k = np.arange(0, 400, 3)  # every third point split in two
    w2 = w.copy()
    w2[k] /= 2
    X2, info2 = fit_target(X0, tets, np.r_[ti, ti[k]], np.r_[b, b[k]], np.r_[target, target[k]],
                           point_weights=np.r_[w2, w2[k]])
    assert np.abs(X2 - X).max() < 1e-9
    # without the weights the split points pull harder, and the fit moves
    X3, _ = fit_target(X0, tets, np.r_[ti, ti[k]], np.r_[b, b[k]], np.r_[target, target[k]])
    X4, _ = fit_target(X0, tets, ti, b, target)
    assert np.abs(X3 - X4).max() > 1e-3


@pytest.mark.parametrize("bad", [np.full(400, -1.0), np.full(3, 1.0), np.full(400, np.nan)])
def test_bad_point_weights_are_refused(bad):
    from strain_morph.core import MorphError
    rng = np.random.default_rng(12)
    X0, tets = grid((2, 2, 2), (1.0, 1.0, 1.0))
    ti, b, src = random_embedding(X0, tets, 400, rng)
    with pytest.raises(MorphError, match="point weights"):
        fit_target(X0, tets, ti, b, src, point_weights=bad)


def test_anderson_mixing_ends_nearer_the_fixed_point_in_fewer_iterations():
    rng = np.random.default_rng(5)
    X0, tets = grid((12, 2, 2), (6.0, 1.0, 1.0))
    ti, b, src = random_embedding(X0, tets, 1500, rng)
    ang = 0.25 * src[:, 0]                                        # a bar twisted by 1.5 rad
    y, z = src[:, 1] - 0.5, src[:, 2] - 0.5
    target = np.stack([src[:, 0], 0.5 + np.cos(ang) * y - np.sin(ang) * z,
                       0.5 + np.sin(ang) * y + np.cos(ang) * z], axis=1)

    def fit(**kw):
        return fit_target(X0, tets, ti, b, target, settings=target_fit.FitSettings(**kw))

    strict, _ = fit(anderson_window=0, max_iterations=3000, tolerance=1e-12)
    plain, plain_info = fit(anderson_window=0)
    mixed, mixed_info = fit()
    assert mixed_info["iterations"] < 0.5 * plain_info["iterations"]
    assert np.abs(mixed - strict).max() < np.abs(plain - strict).max()


def test_inversions_forced_by_the_surface_are_relaxed_away():
    # corner point of the box dragged through the box: pinning it (heavy weights) would invert
    # its tets
    X0, tets = grid((3, 3, 3), (1.0, 1.0, 1.0))
    p = len(X0)
    # embed every tet vertex exactly (as a corner of one of its tets)
    first = np.full(p, -1)
    first[tets[:, 0]] = np.arange(len(tets))
    for k in range(1, 4):  # fill vertices that are never corner 0 (three small passes)
        miss = first < 0
        cand = np.full(p, -1)
        cand[tets[:, k]] = np.arange(len(tets))
        first[miss] = cand[miss]
    corner = np.argmax(tets[first] == np.arange(p)[:, None], axis=1)
    ti = first
    b = np.zeros((p, 4))
    b[np.arange(p), corner] = 1.0
    target = X0.copy()
    c = int(np.argmin(np.linalg.norm(X0, axis=1)))  # the (0, 0, 0) corner
    target[c] = [0.6, 0.6, 0.6]
    X, info = fit_target(X0, tets, ti, b, target, settings=target_fit.FitSettings(surface_weight=1e3))
    assert info["inverted_initial"] > 0
    assert info["inverted"] == 0
    assert volume_ratios(X0, X, tets).min() > 0
    assert info["relaxed_points"] > 0
    # points far from the corner are still on target
    far = np.linalg.norm(X0, axis=1) > 1.2
    assert np.abs(embedded(ti, b, tets, X)[far] - target[far]).max() < 0.05


def test_cancel_and_progress():
    rng = np.random.default_rng(4)
    X0, tets = grid((3, 2, 2), (3.0, 1.0, 1.0))
    ti, b, src = random_embedding(X0, tets, 100, rng)
    calls = []
    fit_target(X0, tets, ti, b, src * 1.1, progress=lambda f, m: calls.append((f, m)))
    assert calls and all(0.0 <= f <= 1.0 for f, _ in calls)
    ev = threading.Event()
    ev.set()
    with pytest.raises(Cancelled):
        fit_target(X0, tets, ti, b, src * 1.1, cancel=ev)
    ev2 = threading.Event()

    def cancel_on_second(f, m):
        if len(calls) == 1:  # during the second iteration
            ev2.set()
        calls.append(f)

    calls.clear()
    with pytest.raises(Cancelled):
        fit_target(X0, tets, ti, b, src * 1.1, progress=cancel_on_second, cancel=ev2)
    assert len(calls) == 2  # stopped at the next iteration


def test_untangle_repairs_a_fold_and_moves_only_its_neighbourhood():
    """An interior vertex pushed through its neighbours folds six tets; untangle
    unfolds them all and leaves vertices away from the fold where they were."""
    from strain_morph.core.meshes import box_tets, orient_tets
    from strain_morph.core.target_fit import untangle

    P, T = box_tets((6, 6, 6), (1.0, 1.0, 1.0))
    T = orient_tets(P, T)
    Q = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    X = P @ Q.T * 1.3 + 2.0  # any similarity of the source is a valid start
    inner = np.flatnonzero(np.all((P > 0.2) & (P < 0.8), axis=1))
    v = inner[len(inner) // 2]
    X[v] += 0.45 * 1.3 * Q[:, 0]
    bad = signed_volumes(X, T) * np.sign(signed_volumes(P, T)) <= 0
    assert bad.sum() > 0
    Y, left = untangle(X, P, T, bad)
    assert left == 0
    assert np.all(signed_volumes(Y, T) * np.sign(signed_volumes(P, T)) > 0)
    far = np.linalg.norm(P - P[v], axis=1) > 0.6
    np.testing.assert_array_equal(Y[far], X[far])


def _crushed_band(seed):
    """A bar whose middle is squashed to 5% of its length, its vertices there jittered along
    the bar by half the squashed spacing: (source, folded positions, tets, folded mask)."""
    from strain_morph.core.meshes import orient_tets

    P, T = box_tets((10, 6, 6), (1.0, 0.6, 0.6))
    T = orient_tets(P, T)
    x = P[:, 0]
    X = P.copy()
    X[:, 0] = np.where(x < 0.3, x, np.where(x > 0.7, x - 0.4 * 0.95, 0.3 + (x - 0.3) * 0.05))
    inside = (x > 0.3 + 1e-9) & (x < 0.7 - 1e-9) & np.all(
        (P[:, 1:] > 1e-9) & (P[:, 1:] < 0.6 - 1e-9), axis=1)
    X[inside, 0] += np.random.default_rng(seed).normal(0.0, 0.5 * 0.1 * 0.05, inside.sum())
    folded = signed_volumes(X, T) * np.sign(signed_volumes(P, T)) <= 0
    return P, X, T, folded


@pytest.mark.parametrize("seed", range(3))
def test_untangle_never_leaves_a_crushed_band_more_folded(seed):
    """In a crushed part (every tet at 5% of its volume) a minimisation that may pass through
    folded states can end with more folds than it started with; untangle returns the least
    folded state it reached, counting every tet, not only those it was given."""
    from strain_morph.core.target_fit import untangle

    P, X, T, folded = _crushed_band(seed)
    assert folded.sum() > 0
    Y, left = untangle(X, P, T, folded)
    ratio = signed_volumes(Y, T) * np.sign(signed_volumes(P, T))
    assert left == int(np.sum(ratio <= 0)) <= folded.sum()


def test_untangle_unfolds_a_crushed_band():
    """The folded tets of a crushed band are unfolded: the moving region grows around every
    tet still folded, those folded on the way included."""
    from strain_morph.core.target_fit import untangle

    P, X, T, folded = _crushed_band(0)
    Y, left = untangle(X, P, T, folded)
    assert left == 0
    assert np.all(signed_volumes(Y, T) * np.sign(signed_volumes(P, T)) > 0)


@pytest.mark.parametrize("eps", [0.3, 0.01])
def test_untangling_Distortion_gradient_matches_finite_differences(eps):
    """The gradient of untangle's regularised distortion (tangled and untangled tets alike)."""
    from strain_morph.core.meshes import orient_tets
    from strain_morph.core.strain import shape_gradients
    from strain_morph.core.target_fit import _Distortion

    P, T = box_tets((3, 3, 3), (1.0, 1.0, 1.0))
    T = orient_tets(P, T)
    rng = np.random.default_rng(1)
    X = P + rng.normal(0.0, 0.15, P.shape)  # some tets inverted
    assert np.any(signed_volumes(X, T) * np.sign(signed_volumes(P, T)) <= 0)
    free = np.arange(0, len(P), 2)
    energy = _Distortion(X, free, T, shape_gradients(P, T), np.sign(signed_volumes(P, T)))
    energy.eps = eps
    z = X[free].ravel()
    _, grad = energy(z)
    for _ in range(3):
        d = rng.normal(size=z.shape)
        h = 1e-6
        fd = (energy(z + h * d)[0] - energy(z - h * d)[0]) / (2 * h)
        assert fd == pytest.approx(grad @ d, rel=1e-5)


def test_untangle_with_a_floor_lifts_crushed_tets_above_it():
    """A band of a bar crushed to 5% of its volume (nothing inverted) comes out above the
    floor of 0.2, and no tet is inverted on the way."""
    from strain_morph.core.target_fit import untangle

    P, X, T, _ = _crushed_band(0)
    X[:, 0] = np.where(P[:, 0] < 0.3, P[:, 0], np.where(
        P[:, 0] > 0.7, P[:, 0] - 0.4 * 0.95, 0.3 + (P[:, 0] - 0.3) * 0.05))  # no jitter
    sign = np.sign(signed_volumes(P, T))
    ratio = signed_volumes(X, T) * sign / np.abs(signed_volumes(P, T))
    assert ratio.min() > 0 and np.sum(ratio <= 0.2) > 0
    Y, left = untangle(X, P, T, ratio <= 0.2, floor=0.2)
    after = signed_volumes(Y, T) * sign / np.abs(signed_volumes(P, T))
    assert left == 0
    assert after.min() > 0.2


def test_fit_lifts_the_tets_a_tight_fit_crushes():
    """A tight fit (surface weight 10) to a bar whose middle fifth is squashed to 5% of its
    length crushes tets below a tenth of their volume; with the default lift ratio every
    fitted tet keeps more than 0.2 of its volume, and the surface takes the difference."""
    from strain_morph.core.embedding import embed_points
    from strain_morph.core.meshes import orient_tets
    from strain_morph.core.target_fit import FitSettings

    P, T = box_tets((10, 4, 4), (1.0, 0.4, 0.4))
    T = orient_tets(P, T)
    surface = P[np.any((P < 1e-9) | (P > np.array([1.0, 0.4, 0.4]) - 1e-9), axis=1)]
    ti, b = embed_points(surface, P, T)
    x = surface[:, 0]
    target = surface.copy()
    target[:, 0] = np.where(x < 0.4, x, np.where(x > 0.6, x - 0.2 * 0.95, 0.4 + (x - 0.4) * 0.05))

    def fit(lift):
        X, info = fit_target(P, T, ti, b, target,
                             settings=FitSettings(surface_weight=10.0, lift_ratio=lift))
        return volume_ratios(P, X, T).min(), info

    crushed, _ = fit(0.0)
    lifted, info = fit(FitSettings().lift_ratio)
    assert crushed < 0.15
    assert lifted > FitSettings().lift_ratio
    assert info["lifted"] > 0 and info["inverted"] == 0


def test_untangle_never_moves_fixed_vertices():
    """Vertices marked fixed (the fit's pinned ones: where the target is the source) stay
    exactly where they are, and the fold is still repaired around them."""
    from strain_morph.core.target_fit import untangle

    P, X, T, folded = _crushed_band(0)
    fixed = np.zeros(len(P), bool)
    fixed[T[folded][0, 0]] = True  # one corner of a folded tet
    fixed[P[:, 0] < 1e-9] = True   # and the bar's first face
    Y, left = untangle(X, P, T, folded, fixed=fixed)
    np.testing.assert_array_equal(Y[fixed], X[fixed])
    assert left == 0
