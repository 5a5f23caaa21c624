"""meshes: vertex normals (area-weighted, and the mask of vertices that have one); the pieces
of a tet mesh joined through triangles, and splitting it where pieces meet at a vertex or an edge;
unique rows of an index array."""

import numpy as np
import pytest

from strain_morph.core.meshes import (box_tets, boundary_faces, face_pieces, orient_tets,
                                     split_at_joints, vertex_normals)


def test_box_surface_normals_point_outwards_and_are_unit():
    points, tets = box_tets((3, 3, 3))
    faces = boundary_faces(orient_tets(points, tets))
    normals, ok = vertex_normals(points, faces)
    on_surface = np.zeros(len(points), bool)
    on_surface[faces] = True
    np.testing.assert_array_equal(ok, on_surface)          # interior vertices have none
    np.testing.assert_array_equal(normals[~ok], 0.0)
    np.testing.assert_allclose(np.linalg.norm(normals[ok], axis=1), 1.0, rtol=0, atol=1e-15)
    outward = points[ok] - 0.5
    assert (np.einsum("ij,ij->i", normals[ok], outward) > 0).all()
    # a vertex inside a face of the box has that face's normal
    centre_of_top = np.flatnonzero(np.all(np.isclose(points, [1 / 3, 1 / 3, 1.0]), axis=1))[0]
    np.testing.assert_allclose(normals[centre_of_top], [0, 0, 1], atol=1e-15)


def test_normals_are_weighted_by_triangle_area():
    # vertex 0 in a big triangle facing +z and a small one facing +x
    points = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0], [0, 0.1, 0], [0, 0, 0.1]], float)
    faces = np.array([[0, 1, 2], [0, 3, 4]])
    normals, ok = vertex_normals(points, faces)
    big, small = 2.0 * 2.0, 0.1 * 0.1                    # twice the areas
    expected = np.array([small, 0.0, big]) / np.hypot(small, big)
    np.testing.assert_allclose(normals[0], expected, rtol=1e-14)
    assert ok.all()


def test_vertex_only_in_degenerate_triangles_has_no_normal():
    points = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0], [3, 0, 0]], float)
    faces = np.array([[0, 1, 2], [1, 3, 4]])              # the second is flat (collinear)
    normals, ok = vertex_normals(points, faces)
    np.testing.assert_array_equal(ok, [True, True, True, False, False])
    np.testing.assert_array_equal(normals[3:], 0.0)


def _corner(origin, scale=1.0):
    return np.asarray(origin, float) + scale * np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])


def test_face_pieces_join_through_triangles_only():
    # tet 0 and 1 share the triangle (1, 2, 3); tet 2 meets tet 0 at vertex 0 only; tet 3
    # meets tet 1 along the edge (1, 4) only
    tets = np.array([[0, 1, 2, 3], [1, 2, 3, 4], [0, 5, 6, 7], [1, 4, 8, 9]])
    count, label = face_pieces(tets)
    assert count == 3
    assert label[0] == label[1] and len({label[0], label[2], label[3]}) == 3


def test_split_at_joints_copies_each_joint_vertex_once_per_piece():
    points = np.vstack([_corner([0, 0, 0]), _corner([0, 0, 0], -1.0)[1:],   # meet at vertex 0
                        _corner([5, 0, 0]), _corner([6, 0, 0])[1:]])        # 7..10 and 11..13
    tets = np.array([[0, 1, 2, 3], [0, 4, 5, 6], [7, 8, 9, 10], [8, 11, 12, 13]])
    q, t = split_at_joints(points, tets)
    # vertex 0 is copied (two pieces meet there); vertex 8 is shared by two tets that meet at
    # that vertex only, so it is copied too
    assert len(q) == len(points) + 2
    np.testing.assert_array_equal(q[t], points[tets])           # every tet keeps its corners
    # no vertex is shared between face pieces any more
    count, label = face_pieces(t)
    assert count == 4
    owners = [set(label[np.any(t == v, axis=1)]) for v in range(len(q))]
    assert all(len(o) == 1 for o in owners)


def test_split_at_joints_leaves_a_face_connected_mesh_alone():
    points, tets = box_tets((2, 2, 2))
    q, t = split_at_joints(points, tets)
    assert q is points and t is tets


@pytest.mark.parametrize("high", [5, 40, 2**40])
def test_unique_rows_is_numpys_unique_along_rows(high):
    """Same unique rows, first indices, inverse and counts as np.unique(axis=0), negative
    entries included; rows too wide for one int64 key take numpy's own path."""
    from strain_morph.core.meshes import unique_rows

    rng = np.random.default_rng(3)
    rows = rng.integers(-high, high, size=(500, 3))
    rows[250:] = rows[:250][rng.permutation(250)]  # duplicates
    want = np.unique(rows, axis=0, return_index=True, return_inverse=True, return_counts=True)
    got = unique_rows(rows, return_index=True, return_inverse=True, return_counts=True)
    for w, g in zip(want, got):
        np.testing.assert_array_equal(np.ravel(w) if w.ndim < 2 else w, g)
    np.testing.assert_array_equal(unique_rows(rows), want[0])
