"""The lattice tet mesh (strain_morph/core/lattice.py) and the lattice mesher of the surface morph."""

import numpy as np
import pytest

from strain_morph import core
from strain_morph.core import MorphError
from strain_morph.core.embedding import embed_points
from strain_morph.core.lattice import lattice_tets
from strain_morph.core.meshes import boundary_faces
from strain_morph.core.pipeline import _pieces
from strain_morph.core.strain import signed_volumes
from strain_morph.core.tetrahedralize import _clean, tetrahedralize
from test_surface import bent, box_surface, ellipsoid, icosphere, merge


def _lattice(P, F, h):
    return _clean(*lattice_tets(P, F, h))


def test_kuhn_tets_fill_the_cubes_and_conform():
    """A box of 3 x 2 x 1 cubes (its surface inside the cubes' lattice): 6 tets of volume
    h^3 / 6 per cube, every inner triangle shared by two tets, a closed boundary."""
    P, F = box_surface([0.05, 0.05, 0.05], [2.95, 1.95, 0.95], (6, 4, 2))
    X, T = _lattice(P, F, 1.0)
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


def test_every_surface_point_lies_in_a_tet_and_the_inside_is_filled():
    P, F = icosphere(3)
    h = 0.2
    X, T = _lattice(P, F, h)
    _, bary = embed_points(P, X, T)
    assert bary.min() >= -1e-9                    # inside its tet: no extrapolation
    sphere = 4.0 / 3.0 * np.pi
    volume = signed_volumes(X, T).sum()
    assert sphere < volume < 4.0 / 3.0 * np.pi * (1 + np.sqrt(3) * h) ** 3
    assert _pieces(len(X), T)[0] == 1


def test_parts_apart_by_more_than_two_cubes_stay_apart_closer_ones_join():
    a = icosphere(2)
    far = merge(a, (a[0] + [2.5, 0, 0], a[1]))
    near = merge(a, (a[0] + [2.05, 0, 0], a[1]))
    assert _pieces(*(lambda X, T: (len(X), T))(*_lattice(*far, 0.2)))[0] == 2
    assert _pieces(*(lambda X, T: (len(X), T))(*_lattice(*near, 0.2)))[0] == 1


def test_an_open_surface_is_a_shell():
    P, F = box_surface([0.05, 0.05, 0.05], [2.95, 2.95, 2.95], (6, 6, 6))
    top = np.all(np.isclose(P[F][:, :, 2], 2.95), axis=1)
    used, open_faces = np.unique(F[~top], return_inverse=True)
    X, T = _lattice(P[used], open_faces.reshape(-1, 3), 0.5)
    _, bary = embed_points(P[used], X, T)
    assert bary.min() >= -1e-9
    closed = signed_volumes(*_lattice(P, F, 0.5)).sum()
    assert signed_volumes(X, T).sum() < 0.8 * closed   # the inside leaks out: not filled


def test_the_lattice_mesher_of_a_surface_morph(tmp_path):
    P, F = ellipsoid()
    Q = bent(P)
    r = core.morph_surface(P, Q, F, [0.0, 0.5, 1.0], resolution=8, mesher="lattice",
                           cache_dir=tmp_path)
    np.testing.assert_array_equal(r.frames[0], P)
    np.testing.assert_array_equal(r.frames[-1], Q)
    assert r.timings["contacts"] < 0.05 and not list(tmp_path.glob("tets-*"))
    X, T, _ = r.tet_mesh
    diag = np.linalg.norm(P.max(0) - P.min(0))
    edge = np.linalg.norm(X[T[:, 1]] - X[T[:, 0]], axis=1)
    np.testing.assert_allclose(edge.min(), diag / 16, rtol=1e-9)    # cube edge diag / (2 R)
    with pytest.raises(MorphError, match="mesher"):
        core.morph_surface(P, Q, F, [0.5], mesher="voxels", cache_dir=tmp_path)
    with pytest.raises(MorphError, match="mesher"):
        tetrahedralize(P, F, mesher="voxels")
