"""The lattice tet mesh (strain_morph/core/lattice.py) and the lattice mesher of the surface morph."""

import numpy as np
import pytest

from strain_morph import core
from strain_morph.core import MorphError
from strain_morph.core.embedding import barycentric
from strain_morph.core.lattice import lattice_tets, winding_numbers
from strain_morph.core.meshes import boundary_faces
from strain_morph.core.pipeline import _pieces
from strain_morph.core.strain import signed_volumes
from strain_morph.core.tetrahedralize import _clean, tetrahedralize
from test_surface import bent, box_surface, ellipsoid, icosphere, merge


def _lattice(P, F, h, split=None):
    """The cleaned lattice tet mesh and the host tet of every surface point."""
    X, T, hosts = lattice_tets(P, F, h) if split is None else lattice_tets(P, F, h, split)
    X, cleaned = _clean(X, T)
    assert len(cleaned) == len(T)                # no tet dropped: the hosts stay valid
    return X, cleaned, hosts


def _count_pieces(X, T):
    return _pieces(len(X), T)[0]


def test_kuhn_tets_fill_the_cubes_and_conform():
    """A box of 3 x 2 x 1 cubes (its surface inside the cubes' lattice): 6 tets of volume
    h^3 / 6 per cube, every inner triangle shared by two tets, a closed boundary."""
    P, F = box_surface([0.05, 0.05, 0.05], [2.95, 1.95, 0.95], (6, 4, 2))
    X, T, _ = _lattice(P, F, 1.0)
    vol = signed_volumes(X, T)
    assert np.all(vol > 0)
    np.testing.assert_allclose(vol, 1.0 / 6.0)
    cubes = len(T) // 6
    assert len(T) == 6 * cubes and vol.sum() == pytest.approx(cubes)
    B = boundary_faces(T)
    edges = np.sort(np.concatenate([B[:, [0, 1]], B[:, [1, 2]], B[:, [2, 0]]]), axis=1)
    _, count = np.unique(edges, axis=0, return_counts=True)
    assert np.all(count == 2)                    # closed, manifold boundary
    local = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])
    _, count = np.unique(np.sort(T[:, local].reshape(-1, 3), axis=1), axis=0, return_counts=True)
    assert count.max() == 2                      # no triangle in three tets: conforming


def test_every_surface_point_lies_in_its_host_tet_and_the_inside_is_filled():
    P, F = icosphere(3)
    h = 0.2
    X, T, hosts = _lattice(P, F, h)
    bary = barycentric(P, X[T[hosts]])
    assert bary.min() >= -1e-9                    # inside its tet: no extrapolation
    np.testing.assert_allclose(np.einsum("nk,nkd->nd", bary, X[T[hosts]]), P, atol=1e-12)
    sphere = 4.0 / 3.0 * np.pi
    volume = signed_volumes(X, T).sum()
    assert sphere < volume < 4.0 / 3.0 * np.pi * (1 + np.sqrt(3) * h) ** 3
    assert _count_pieces(X, T) == 1


def test_parts_closer_than_a_cube_get_copies_of_its_cubes():
    """Two balls 0.1 apart on a lattice of 0.2 cubes (8 voxels each): the cubes between them
    hold a piece of each, so they are copied, and the balls stay two pieces with each
    surface point in a tet of its own ball. Closer than a voxel, they join."""
    a = icosphere(2)
    near = merge(a, (a[0] + [2.1, 0, 0], a[1]))
    X, T, hosts = _lattice(*near, 0.2)
    assert _count_pieces(X, T) == 2
    piece = _pieces(len(X), T)[1]                          # (p,) piece of every vertex
    ball = np.repeat([0, 1], len(a[0]))
    of_host = piece[T[hosts, 0]]
    assert np.all(of_host == np.where(ball == 0, of_host[0], of_host[-1]))
    assert of_host[0] != of_host[-1]
    corners = np.round(X[T].min(axis=1) / 0.2).astype(int)      # each tet's cube
    cubes, copies = np.unique(corners, axis=0, return_counts=True)
    assert np.any(copies == 12)                            # a cube copied: 2 x 6 tets
    X1, T1, _ = _lattice(*near, 0.2, split=1)              # one voxel per cube: no copies
    assert _count_pieces(X1, T1) == 1
    touching = merge(a, (a[0] + [2.01, 0, 0], a[1]))
    assert _count_pieces(*_lattice(*touching, 0.2)[:2]) == 1


def test_parts_apart_by_more_than_two_cubes_stay_apart():
    a = icosphere(2)
    far = merge(a, (a[0] + [2.5, 0, 0], a[1]))
    assert _count_pieces(*_lattice(*far, 0.2)[:2]) == 2


def test_holes_smaller_than_a_cube_are_filled_through_the_winding_number():
    """A sphere with a few triangles missing (holes wider than a voxel, narrower than a
    cube): the same solid as the closed sphere's."""
    P, F = icosphere(3)
    closed = _lattice(P, F, 0.25)
    holes = np.ones(len(F), bool)
    holes[::97] = False
    X, T, hosts = _lattice(P, F[holes], 0.25)
    assert len(T) == len(closed[1])
    np.testing.assert_allclose(signed_volumes(X, T).sum(), signed_volumes(*closed[:2]).sum())
    assert barycentric(P, X[T[hosts]]).min() >= -1e-9


def test_an_open_surface_is_a_shell():
    P, F = box_surface([0.05, 0.05, 0.05], [2.95, 2.95, 2.95], (6, 6, 6))
    top = np.all(np.isclose(P[F][:, :, 2], 2.95), axis=1)
    used, open_faces = np.unique(F[~top], return_inverse=True)
    X, T, hosts = _lattice(P[used], open_faces.reshape(-1, 3), 0.5)
    assert barycentric(P[used], X[T[hosts]]).min() >= -1e-9
    closed = signed_volumes(*_lattice(P, F, 0.5)[:2]).sum()
    assert signed_volumes(X, T).sum() < 0.8 * closed   # the inside leaks out: not filled


def test_winding_numbers_closed_forms():
    """1 inside an outward sphere and 0 outside; -1 inside it turned inward; 1/2 at the
    centre of an open hemisphere (half the full solid angle)."""
    P, F = icosphere(3)
    q = np.array([[0.0, 0.0, 0.0], [0.3, -0.2, 0.1], [2.0, 0.0, 0.0], [0.0, -3.0, 1.0]])
    np.testing.assert_allclose(winding_numbers(q, P, F), [1, 1, 0, 0], atol=1e-9)
    np.testing.assert_allclose(winding_numbers(q[:2], P, F[:, ::-1]), [-1, -1], atol=1e-9)
    upper = P[F].mean(axis=1)[:, 2] > 0
    w = winding_numbers(q[:1], P, F[upper])
    assert abs(w[0] - 0.5) < 0.05                 # the faceted cut is not the equator


def test_the_lattice_mesher_of_a_surface_morph(tmp_path):
    P, F = ellipsoid()
    Q = bent(P)
    r = core.morph_surface(P, Q, F, [0.0, 0.5, 1.0], resolution=8, mesher="lattice",
                           cache_dir=tmp_path)
    np.testing.assert_array_equal(r.frames[0], P)
    np.testing.assert_array_equal(r.frames[-1], Q)
    assert not list(tmp_path.glob("tets-*")) and len(list(tmp_path.glob("lattice-*"))) == 1
    X, T, _ = r.tet_mesh
    diag = np.linalg.norm(P.max(0) - P.min(0))
    edge = np.linalg.norm(X[T[:, 1]] - X[T[:, 0]], axis=1)
    np.testing.assert_allclose(edge.min(), diag / 8, rtol=1e-9)     # cube edge diag / R
    again = core.morph_surface(P, Q, F, [0.0, 0.5, 1.0], resolution=8, cache_dir=tmp_path / "b")
    for a, b in zip(r.tet_mesh, again.tet_mesh):      # the default, and the same every time
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(r.frames, again.frames)
    cached = core.morph_surface(P, Q, F, [0.0, 0.5, 1.0], resolution=8, cache_dir=tmp_path)
    for a, b in zip(r.tet_mesh, cached.tet_mesh):     # from the cache: the same mesh
        np.testing.assert_array_equal(a, b)
    with pytest.raises(MorphError, match="mesher"):
        core.morph_surface(P, Q, F, [0.5], mesher="voxels", cache_dir=tmp_path)
    with pytest.raises(MorphError, match="mesher"):
        tetrahedralize(P, F, mesher="voxels")


def test_a_ball_spinning_beside_another_closer_than_a_voxel_leaves_it_still(tmp_path):
    """Two unit balls 0.02 apart (half a voxel at resolution 12): the contact search pulls
    them apart, each gets tets of its own, so the ball that stays is exactly still and the
    one that spins in place keeps its radius."""
    a = icosphere(2)
    P, F = merge(a, (a[0] + [2.02, 0, 0], a[1]))
    c, s = np.cos(0.8), np.sin(0.8)
    Q = P.copy()
    Q[len(a[0]):] = a[0] @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T + [2.02, 0, 0]
    r = core.morph_surface(P, Q, F, np.linspace(0, 1, 5), resolution=12, cache_dir=tmp_path)
    n = len(a[0])
    np.testing.assert_array_equal(r.frames[:, :n], np.broadcast_to(P[:n], r.frames[:, :n].shape))
    radius = np.linalg.norm(r.frames[:, n:] - [2.02, 0, 0], axis=2)
    np.testing.assert_allclose(radius, np.broadcast_to(np.linalg.norm(a[0], axis=1), radius.shape),
                               atol=1e-9)
