"""embed_points / apply_embedding: containing tets, nearest tets outside, exact reproduction."""

import numpy as np
import pytest
from scipy.optimize import nnls

from strain_morph.core import MorphError
from strain_morph.core import embedding as E
from strain_morph.core.embedding import apply_embedding, embed_points
from strain_morph.core.meshes import box_tets


def grid_tets(n=3, jitter=0.15, seed=0):
    """A jittered n x n x n block of unit cubes, 6 tets each, positively oriented."""
    pts, tets = box_tets((n, n, n), (n, n, n))
    inner = np.all((pts > 0) & (pts < n), axis=1)
    pts[inner] += np.random.default_rng(seed).uniform(-jitter, jitter, (inner.sum(), 3))
    x = pts[tets]
    vol = np.einsum("ij,ij->i", np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), x[:, 3] - x[:, 0])
    flip = vol < 0
    tets[flip, 2], tets[flip, 3] = tets[flip, 3].copy(), tets[flip, 2].copy()
    return pts, tets


def reference_distance(p, corners):
    """Distance from p to the tet with (4, 3) corners: min |sum l_i x_i - p|, l >= 0, sum l = 1,
    solved as a non-negative least-squares problem with a heavily weighted sum row."""
    w = 1e4
    a = np.vstack([corners.T, w * np.ones((1, 4))])
    b = np.concatenate([p, [w]])
    lam, _ = nnls(a, b)
    lam /= lam.sum()
    return float(np.linalg.norm(lam @ corners - p))


def test_points_inside_find_their_tet_and_coordinates():
    pts, tets = grid_tets()
    rng = np.random.default_rng(1)
    which = rng.integers(0, len(tets), 400)
    bary = rng.dirichlet(np.ones(4), 400)
    bary = 0.02 + 0.92 * bary                          # strictly inside, away from faces
    bary /= bary.sum(1, keepdims=True)
    q = np.einsum("nj,njd->nd", bary, pts[tets[which]])
    ti, b = embed_points(q, pts, tets)
    assert ti.dtype == np.int64 and b.shape == (400, 4)
    np.testing.assert_array_equal(ti, which)           # interiors of tets do not overlap
    np.testing.assert_allclose(b, bary, atol=1e-12)


def test_embedding_matrix_gives_the_embedded_points():
    from strain_morph.core.embedding import apply_embedding, embedding_matrix

    pts, tets = grid_tets()
    rng = np.random.default_rng(3)
    q = pts.min(0) + rng.random((300, 3)) * (pts.max(0) - pts.min(0))
    ti, b = embed_points(q, pts, tets)
    moved = pts + 0.1 * rng.normal(size=pts.shape)
    E = embedding_matrix(ti, b, tets, len(pts))
    assert E.shape == (300, len(pts))
    np.testing.assert_allclose(E @ pts, q, atol=1e-12)    # the rest positions: the points
    np.testing.assert_allclose(E @ moved, apply_embedding(ti, b, tets, moved), atol=1e-14)


def test_vertices_and_face_points_get_a_containing_tet():
    pts, tets = grid_tets()
    ti, b = embed_points(pts, pts, tets)               # every tet vertex lies on tets
    assert b.min() >= -1e-12
    np.testing.assert_allclose(apply_embedding(ti, b, tets, pts), pts, rtol=0, atol=1e-12)


def test_outside_points_reproduced_exactly_with_unclamped_coordinates():
    pts, tets = grid_tets()
    rng = np.random.default_rng(2)
    # points around the block (side 3), outside it by up to 0.5
    q = rng.uniform(-0.5, 3.5, (300, 3))
    q = q[np.any((q < 0) | (q > 3), axis=1)]
    ti, b = embed_points(q, pts, tets)
    np.testing.assert_allclose(b.sum(1), 1.0, rtol=0, atol=1e-12)
    assert (b.min(1) < 0).all()                        # outside: not clamped
    rec = (b[:, :, None] * pts[tets[ti]]).sum(1)
    scale = np.abs(q).max()
    assert np.abs(rec - q).max() <= 1e-12 * scale


def test_outside_points_get_a_nearest_tet():
    pts, tets = grid_tets(n=2)
    rng = np.random.default_rng(3)
    q = rng.uniform(-0.6, 2.6, (60, 3))
    q = q[np.any((q < 0) | (q > 2), axis=1)]
    ti, _ = embed_points(q, pts, tets)
    for p, t in zip(q, ti):
        d_all = np.array([reference_distance(p, pts[tt]) for tt in tets])
        d_min = d_all.min()
        # the nearest tet, or a tie within the documented tolerance chosen for less extrapolation
        assert d_all[t] <= (1 + E._TIE) * d_min + 1e-9


def test_far_point_still_embedded():
    pts, tets = grid_tets(n=2)
    q = np.array([[100.0, -50.0, 30.0]])
    ti, b = embed_points(q, pts, tets)
    np.testing.assert_allclose((b[:, :, None] * pts[tets[ti]]).sum(1), q, rtol=1e-12)


def test_apply_embedding_follows_affine_maps_for_one_and_many_frames():
    pts, tets = grid_tets()
    rng = np.random.default_rng(4)
    q = rng.uniform(-0.5, 3.5, (200, 3))               # inside and outside
    ti, b = embed_points(q, pts, tets)
    maps = [(rng.normal(size=(3, 3)), rng.normal(size=3)) for _ in range(3)]
    frames = np.stack([pts @ a.T + t for a, t in maps])
    one = apply_embedding(ti, b, tets, frames[0])
    many = apply_embedding(ti, b, tets, frames)
    assert one.shape == (200, 3) and many.shape == (3, 200, 3)
    for k, (a, t) in enumerate(maps):
        np.testing.assert_allclose(many[k], q @ a.T + t, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(one, many[0])


def test_degenerate_tet_in_the_mesh_is_never_needed():
    pts, tets = grid_tets(n=2)
    # add a flat tet made of four points on the z = 0 face
    flat = np.array([[0.1, 0.1, 0.0], [0.9, 0.1, 0.0], [0.1, 0.9, 0.0], [0.5, 0.5, 0.0]])
    pts2 = np.vstack([pts, flat])
    tets2 = np.vstack([tets, np.arange(len(pts), len(pts) + 4)[None]])
    q = np.array([[0.4, 0.3, 0.2], [0.4, 0.3, -0.1]])
    ti, b = embed_points(q, pts2, tets2)
    assert (ti < len(tets)).all()
    np.testing.assert_allclose((b[:, :, None] * pts2[tets2[ti]]).sum(1), q, atol=1e-12)


def test_orientation_of_tets_does_not_matter():
    pts, tets = grid_tets()
    flipped = tets[:, [0, 1, 3, 2]]
    rng = np.random.default_rng(5)
    q = rng.uniform(0.2, 2.8, (100, 3))
    ti, b = embed_points(q, pts, flipped)
    assert b.min() >= -1e-12
    np.testing.assert_allclose((b[:, :, None] * pts[flipped[ti]]).sum(1), q, atol=1e-12)


def test_no_points():
    pts, tets = grid_tets(n=1)
    ti, b = embed_points(np.zeros((0, 3)), pts, tets)
    assert ti.shape == (0,) and b.shape == (0, 4)


@pytest.mark.parametrize("bad", ["points_shape", "tets_shape", "tets_range", "nan", "empty_tets"])
def test_bad_input_raises_morph_error(bad):
    pts, tets = grid_tets(n=1)
    q = np.zeros((2, 3))
    if bad == "points_shape":
        q = np.zeros((2, 2))
    elif bad == "tets_shape":
        tets = tets[:, :3]
    elif bad == "tets_range":
        tets = tets.copy()
        tets[0, 0] = len(pts)
    elif bad == "nan":
        q = np.array([[np.nan, 0, 0]])
    elif bad == "empty_tets":
        tets = tets[:0]
    with pytest.raises(MorphError):
        embed_points(q, pts, tets)
