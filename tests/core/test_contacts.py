"""contacts: parts of a surface that face each other across a small gap are found and pulled
apart; the two sides of a thin part (back to back) are not contacts."""

import numpy as np

from strain_morph.core.contacts import ContactSettings, find_contacts, separate_contacts
from strain_morph.core.meshes import boundary_faces, box_tets, orient_tets

EDGE = 0.1   # tet edge length: contacts closer than 0.3 * EDGE, moved by 0.25 * EDGE


def sheet(z, facing_up=True, n=21):
    """A flat unit square at height z, (n x n) vertices, its normal +z or -z."""
    return sheets([(z, facing_up)], n)


def sheets(layers, n=21):
    """Flat unit squares, one per (height, facing up) in ``layers``, vertices in that order."""
    g = np.linspace(0.0, 1.0, n)
    u, w = np.meshgrid(g, g, indexing="ij")
    i = (np.arange(n - 1)[:, None] * n + np.arange(n - 1)[None, :]).ravel()
    up = np.vstack([np.c_[i, i + n, i + 1], np.c_[i + 1, i + n, i + n + 1]])   # normal +z
    points = np.vstack([np.c_[u.ravel(), w.ravel(), np.full(u.size, z)] for z, _ in layers])
    faces = np.vstack([(up if facing_up else up[:, [0, 2, 1]]) + k * n * n
                       for k, (_, facing_up) in enumerate(layers)])
    return points, faces


def facing_sheets(gap, far=None):
    """A sheet facing up at 0, one facing down at ``gap`` (and one facing up at ``far``)."""
    return sheets([(0.0, True), (gap, False)] + ([(far, True)] if far is not None else []))


def test_sheets_facing_across_a_small_gap_are_in_contact_vertex_by_vertex():
    points, faces = facing_sheets(gap=0.01)
    n = len(points) // 2
    i, j = find_contacts(points, faces, EDGE)
    pairs = set(zip(i.tolist(), j.tolist()))
    assert {(k, k + n) for k in range(n)} <= pairs        # each vertex and the one across
    assert {(k + n, k) for k in range(n)} <= pairs
    assert ((i < n) != (j < n)).all()                       # never two on the same sheet
    assert (np.linalg.norm(points[i] - points[j], axis=1) < ContactSettings().radius * EDGE).all()


def test_a_gap_wider_than_the_contact_radius_is_no_contact():
    points, faces = facing_sheets(gap=0.5 * EDGE)          # radius is 0.3 * EDGE
    i, j = find_contacts(points, faces, EDGE)
    assert len(i) == len(j) == 0


def test_the_two_sides_of_a_thin_slab_are_no_contact():
    points, tets = box_tets((10, 10, 1), (1.0, 1.0, 0.01))   # 0.01 thick, far below the radius
    faces = boundary_faces(orient_tets(points, tets))
    i, j = find_contacts(points, faces, EDGE)
    assert len(i) == 0


def test_separate_contacts_pulls_each_sheet_back_and_leaves_the_rest():
    gap = 0.01
    points, faces = facing_sheets(gap, far=5.0)
    n = len(points) // 3
    shifted, moved = separate_contacts(points, faces, EDGE)
    shift = ContactSettings().shift * EDGE
    np.testing.assert_array_equal(moved, np.arange(3 * n) < 2 * n)
    np.testing.assert_array_equal(shifted[:, :2], points[:, :2])   # only along the normals
    np.testing.assert_allclose(shifted[:n, 2], -shift, rtol=0, atol=1e-15)
    np.testing.assert_allclose(shifted[n:2 * n, 2], gap + shift, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(shifted[2 * n:], points[2 * n:])


def test_without_contacts_the_surface_is_returned_unchanged():
    points, faces = sheet(0.0)
    shifted, moved = separate_contacts(points, faces, EDGE)
    np.testing.assert_array_equal(shifted, points)
    assert not moved.any()
