"""meshes.vertex_normals: area-weighted unit normals and the mask of vertices that have one."""

import numpy as np

from strain_morph.core.meshes import box_tets, boundary_faces, orient_tets, vertex_normals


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
