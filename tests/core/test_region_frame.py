"""The frame of a weighted region: closed forms of the least-squares rigid fit."""

import numpy as np
from scipy.spatial.transform import Rotation

from strain_morph.core.region_frame import principal_axes, reference_region, region_frame
from strain_morph.core.rigid_frame import to_canonical

RNG = np.random.default_rng(7)
P = RNG.normal(size=(40, 3)) * [3.0, 1.5, 0.7]
Q = Rotation.from_rotvec([0.9, -2.1, 0.4]).as_matrix()
W = RNG.uniform(0.5, 2.0, size=40)
ALL = np.arange(40)


def test_a_rigidly_moved_shape_has_the_sources_canonical_placement():
    axes = principal_axes(P, W)
    region = reference_region(P, ALL, W, axes)
    moved = P @ Q.T + [4.0, -1.0, 2.5]
    np.testing.assert_allclose(to_canonical(moved, region_frame(moved, region)),
                               to_canonical(P, region_frame(P, region)), atol=1e-12)


def test_the_source_frame_is_the_given_axes_at_the_weighted_centroid():
    axes = Rotation.from_rotvec([0.3, 0.2, -1.0]).as_matrix()
    f = region_frame(P, reference_region(P, ALL, W, axes))
    np.testing.assert_allclose(f.M, axes, atol=1e-12)
    np.testing.assert_allclose(-f.T, W @ P / W.sum(), atol=1e-12)


def test_vertices_outside_the_region_do_not_matter():
    some = np.arange(0, 40, 3)
    region = reference_region(P, some, W[some], np.eye(3))
    other = P.copy()
    rest = np.setdiff1d(ALL, some)
    other[rest] += RNG.normal(size=(len(rest), 3))
    a, b = region_frame(P @ Q.T, region), region_frame(other @ Q.T, region)
    np.testing.assert_allclose(a.M, b.M, atol=1e-12)
    np.testing.assert_allclose(a.T, b.T, atol=1e-12)


def test_the_frame_is_the_least_squares_rigid_fit():
    region = reference_region(P, ALL, W, principal_axes(P, W))
    noisy = P @ Q.T + 0.05 * RNG.normal(size=P.shape)
    f = region_frame(noisy, region)

    def misfit(M, c):
        return W @ np.sum(((noisy - c) @ M.T - region.reference) ** 2, axis=1)

    best = misfit(f.M, -f.T)
    for _ in range(20):  # any other rotation or centre fits worse
        turn = Rotation.from_rotvec(1e-3 * RNG.normal(size=3)).as_matrix()
        assert misfit(turn @ f.M, -f.T) > best
        assert misfit(f.M, -f.T + 1e-3 * RNG.normal(size=3)) > best


def test_principal_axes_turn_with_the_points():
    axes = principal_axes(P, W)
    np.testing.assert_allclose(axes @ axes.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(axes) > 0
    spread = [W @ ((P - W @ P / W.sum()) @ e) ** 2 for e in axes]
    assert spread[0] > spread[1] > spread[2]
    np.testing.assert_allclose(principal_axes(P @ Q.T, W), axes @ Q.T, atol=1e-9)
