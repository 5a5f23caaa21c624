"""Geometric nested dissection (strain_morph/core/nested_dissection.py)."""

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from strain_morph.core.linear_solve import OrderedLU
from strain_morph.core.meshes import box_tets
from strain_morph.core.nested_dissection import nested_dissection


def _laplacian(P, T):
    n = len(P)
    rows, cols = np.repeat(T, 4, axis=1).ravel(), np.tile(T, (1, 4)).ravel()
    A = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    return (sp.diags(np.asarray(A.sum(axis=1)).ravel() + 1.0) - A).tocsc()


def _fill(A, order=None):
    M = A if order is None else A[order][:, order].tocsc()
    spec = "MMD_AT_PLUS_A" if order is None else "NATURAL"
    return spla.splu(M, permc_spec=spec, diag_pivot_thresh=0.0,
                     options={"SymmetricMode": True}).nnz


def test_an_order_of_every_vertex():
    P, T = box_tets((9, 5, 4), (3.0, 1.0, 1.0))
    order = nested_dissection(P, T, leaf=4)
    assert np.array_equal(np.sort(order), np.arange(len(P)))


def test_the_last_vertices_separate_the_mesh():
    """A 12 x 6 x 6 grid is first cut across its longest axis: the 7 x 7 vertices of the
    middle plane are numbered last, and every vertex on one side of it before every vertex
    on the other (eliminating one side never fills in across the plane)."""
    P, T = box_tets((12, 6, 6), (2.0, 1.0, 1.0))
    order = nested_dissection(P, T)
    position = np.empty(len(P), int)
    position[order] = np.arange(len(P))
    middle = np.isclose(P[:, 0], 1.0)
    assert middle.sum() == 49 and np.all(position[middle] >= len(P) - 49)
    left, right = P[:, 0] < 1.0 - 1e-9, P[:, 0] > 1.0 + 1e-9
    assert position[left].max() < position[right].min() or \
        position[right].max() < position[left].min()


def test_less_fill_than_minimum_degree_on_a_cube():
    """On a 12^3 grid of tets nested dissection fills at least a tenth less than minimum degree
    (George's O(n^4/3) against minimum degree's larger constant in 3-D)."""
    P, T = box_tets((12, 12, 12), (1.0, 1.0, 1.0))
    A = _laplacian(P, T)
    assert _fill(A, nested_dissection(P, T)) < 0.9 * _fill(A)


def test_the_solver_keeps_the_ordering_that_fills_least():
    """A thin rod fills less with minimum degree, a cube with nested dissection: the first
    factorization keeps whichever is better, and the factors solve the system either way."""
    for shape in ((40, 6, 6), (12, 12, 12)):
        P, T = box_tets(shape, (1.0, 1.0, 1.0))
        A = _laplacian(P, T)
        nd = nested_dissection(P, T)
        lu, _ = OrderedLU.first(A, (nd,))
        assert lu.lu.nnz == min(_fill(A), _fill(A, nd))
        b = np.random.default_rng(0).normal(size=len(P))
        np.testing.assert_allclose(A @ lu.solve(b), b, atol=1e-10)
