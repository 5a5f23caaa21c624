"""Ray to nearest vertex of the hit face (strain_morph/picking.py): plain numpy, no Blender."""

import numpy as np
import pytest

from strain_morph.picking import nearest_vertex_on_ray

# a unit quad in the z = 0 plane made of two triangles, plus a second quad at z = -1
CO = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
               [0, 0, -1], [1, 0, -1], [1, 1, -1], [0, 1, -1]], float)
TRIS = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
TRI_POLY = np.array([0, 0, 1, 1])
LOOP_START = np.array([0, 4])
LOOP_TOTAL = np.array([4, 4])
LOOPS = np.array([0, 1, 2, 3, 4, 5, 6, 7])


def cast(origin, direction, polys=True):
    kw = dict(tri_polygon=TRI_POLY, poly_loop_start=LOOP_START, poly_loop_total=LOOP_TOTAL,
              loop_vertex=LOOPS) if polys else {}
    return nearest_vertex_on_ray(origin, direction, CO, TRIS, **kw)


@pytest.mark.parametrize("xy, vertex", [((0.1, 0.2), 0), ((0.8, 0.1), 1), ((0.9, 0.7), 2),
                                         ((0.2, 0.9), 3)])
def test_straight_down_hits_top_quad_nearest_corner(xy, vertex):
    v, point, poly = cast((*xy, 5.0), (0, 0, -1))
    assert (v, poly) == (vertex, 0)
    np.testing.assert_allclose(point, (*xy, 0.0), atol=1e-12)


def test_nearest_vertex_is_taken_over_the_whole_polygon():
    # quad 0-1-2-3 split along the diagonal 0-2; the point lies in triangle (0, 2, 3) but its
    # nearest corner is 1, which only the polygon data reveals
    co = np.array([[0, 0, 0], [1, 0, 0], [3, 1, 0], [0, 1, 0]], float)
    tris = np.array([[0, 1, 2], [0, 2, 3]])
    point = np.array([1.1, 0.45])
    assert point[1] > point[0] / 3                    # above the diagonal: triangle (0, 2, 3)
    d = np.linalg.norm(co[:, :2] - point, axis=1)
    assert np.argmin(d) == 1 and np.argmin(d[[0, 2, 3]]) == 0
    kw = dict(tri_polygon=np.array([0, 0]), poly_loop_start=np.array([0]),
              poly_loop_total=np.array([4]), loop_vertex=np.array([0, 1, 2, 3]))
    v, _, poly = nearest_vertex_on_ray((*point, 1), (0, 0, -1), co, tris, **kw)
    assert (v, poly) == (1, 0)
    v, _, tri = nearest_vertex_on_ray((*point, 1), (0, 0, -1), co, tris)
    assert (v, tri) == (0, 1)                         # triangles alone: the hit triangle's nearest


def test_first_hit_along_the_ray_wins_from_either_side():
    assert cast((0.9, 0.9, 5), (0, 0, -1))[2] == 0          # from above: top quad
    v, point, poly = cast((0.9, 0.9, -5), (0, 0, 1))        # from below: bottom quad first
    assert poly == 1 and v == 6
    np.testing.assert_allclose(point, (0.9, 0.9, -1))


def test_direction_length_does_not_matter_and_behind_origin_misses():
    a = cast((0.3, 0.3, 2), (0, 0, -1))
    b = cast((0.3, 0.3, 2), (0, 0, -1e-3))
    assert a[0] == b[0] and np.allclose(a[1], b[1])
    assert cast((0.3, 0.3, 2), (0, 0, 1)) is None           # both quads are behind the origin
    assert cast((3, 3, 2), (0, 0, -1)) is None               # beside the mesh


def test_oblique_ray():
    origin = np.array([-1.0, 0.8, 1.0])
    target = np.array([0.85, 0.8, 0.0])
    v, point, poly = cast(origin, target - origin)
    assert poly == 0 and v == 2
    np.testing.assert_allclose(point, target, atol=1e-12)
