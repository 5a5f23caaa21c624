import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from strain_morph.core.meshes import box_tets
from strain_morph.core.strain import (
    deformation_gradient,
    green_strain,
    not_metric,
    shape_gradients,
    strain_jacobian,
    strain_of,
    tensor_to_strain,
)


@pytest.fixture
def mesh():
    P, T = box_tets((3, 2, 2), (3.0, 1.5, 1.0))
    rng = np.random.default_rng(0)
    return P + rng.normal(scale=0.05, size=P.shape), T


def test_rigid_motion_has_zero_strain(mesh):
    P, T = mesh
    Q = Rotation.from_rotvec([0.3, -1.2, 2.0]).as_matrix()
    moved = P @ Q.T + [5.0, -3.0, 7.0]
    assert np.abs(green_strain(P, T, moved)).max() < 1e-12


def test_affine_map_gives_analytic_green_strain(mesh):
    P, T = mesh
    A = np.array([[1.3, 0.2, -0.1], [0.05, 0.8, 0.3], [-0.2, 0.1, 1.1]])
    E = 0.5 * (A.T @ A - np.eye(3))
    expected = [E[0, 0], E[1, 1], E[2, 2], 2 * E[1, 2], 2 * E[2, 0], 2 * E[0, 1]]
    e = green_strain(P, T, P @ A.T + [1.0, 2.0, 3.0])
    assert e.shape == (len(T), 6)
    np.testing.assert_allclose(e, np.tile(expected, (len(T), 1)), atol=1e-12)


def test_uniaxial_stretch_matches_eq1(mesh):
    P, T = mesh
    s = 1.7
    e = green_strain(P, T, P * [s, 1.0, 1.0])
    np.testing.assert_allclose(e[:, 0], 0.5 * (s**2 - 1.0), atol=1e-12)
    np.testing.assert_allclose(e[:, 1:], 0.0, atol=1e-12)


def test_shape_gradients_sum_to_zero_and_reproduce_linear_fields(mesh):
    P, T = mesh
    G = shape_gradients(P, T)
    np.testing.assert_allclose(G.sum(axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(deformation_gradient(G, P[T]), np.tile(np.eye(3), (len(T), 1, 1)),
                               atol=1e-12)


def test_strain_jacobian_matches_central_differences(mesh):
    P, T = mesh
    rng = np.random.default_rng(1)
    X = P + rng.normal(scale=0.2, size=P.shape)
    G = shape_gradients(P, T)
    B = strain_jacobian(deformation_gradient(G, X[T]), G)  # (m, 6, 4, 3)
    h = 1e-6
    for k in range(4):
        for i in range(3):
            Xp = X[T].copy()
            Xm = X[T].copy()
            Xp[:, k, i] += h
            Xm[:, k, i] -= h
            fd = (strain_of(deformation_gradient(G, Xp)) - strain_of(deformation_gradient(G, Xm))) / (2 * h)
            np.testing.assert_allclose(B[:, :, k, i], fd, atol=1e-7)


def test_tensor_to_strain_uses_engineering_shear():
    E = np.array([[[0.1, 0.2, 0.3], [0.2, 0.4, 0.5], [0.3, 0.5, 0.6]]])
    np.testing.assert_allclose(tensor_to_strain(E), [[0.1, 0.4, 0.6, 1.0, 0.6, 0.4]])


def test_closed_form_3x3_helpers_match_numpy():
    from strain_morph.core.strain import det3, inv3, polar_rotation

    rng = np.random.default_rng(3)
    A = rng.normal(size=(50, 3, 3)) + 2 * np.eye(3)
    A[det3(A) < 0] *= -1
    np.testing.assert_allclose(det3(A), np.linalg.det(A), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(inv3(A), np.linalg.inv(A), rtol=1e-9, atol=1e-9)
    U, _, Vt = np.linalg.svd(A)
    np.testing.assert_allclose(polar_rotation(A), U @ Vt, atol=1e-10)


def test_products_as_rows_match_matmul_and_round_trip():
    from strain_morph.core.strain import as_rows, from_rows, rows_product

    rng = np.random.default_rng(4)
    A, B = rng.normal(size=(2, 37, 3, 3))
    rows = as_rows(A)
    assert rows.shape == (9, 37) and rows.flags.c_contiguous
    assert np.array_equal(rows[3 * 2 + 1], A[:, 2, 1])    # entry (i, j) in row 3 i + j
    assert np.array_equal(from_rows(rows), A)
    np.testing.assert_allclose(from_rows(rows_product(rows, as_rows(B))), A @ B, atol=1e-14)
    np.testing.assert_allclose(from_rows(rows_product(rows, as_rows(B), transpose_b=True)),
                               A @ np.swapaxes(B, 1, 2), atol=1e-14)
    eye = as_rows(np.broadcast_to(np.eye(3), A.shape))     # a broadcast stack is copied
    assert np.array_equal(from_rows(rows_product(rows, eye)), A)


def test_polar_rotation_is_the_nearest_rotation_whatever_the_determinant():
    from strain_morph.core.strain import det3, polar_rotation

    rng = np.random.default_rng(1)
    M = rng.normal(size=(300, 3, 3))
    M[:50] = np.eye(3) + 1e-3 * rng.normal(size=(50, 3, 3))
    M[50:60] *= 1e-9                   # tiny scale
    M[60:70] *= -np.sign(det3(M[60:70]))[:, None, None]  # reflections: det < 0
    M[70:80, 2] = M[70:80, 1]          # singular (det = 0), rank 2
    assert np.all(det3(M[60:70]) < 0) and np.all(det3(M[70:80]) == 0)
    R = polar_rotation(M)
    np.testing.assert_allclose(np.einsum("kji,kjl->kil", R, R), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-10)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-10)
    # R maximizes trace(R^T M) over all rotations (= minimizes |M - R|): the SVD's U diag(1, 1, s) V^T
    U, sv, Vt = np.linalg.svd(M)
    s = np.sign(np.linalg.det(U @ Vt))
    best = sv[:, 0] + sv[:, 1] + s * sv[:, 2]
    assert np.all(np.abs(np.einsum("kij,kij->k", R, M) - best) <= 1e-9 * sv[:, 0])
    U[:, :, 2] *= s[:, None]
    unique = np.flatnonzero(np.abs(sv[:, 1] + s * sv[:, 2]) > 1e-6 * sv[:, 0])  # not singular
    np.testing.assert_allclose(R[unique], (U @ Vt)[unique], atol=1e-9)
    assert polar_rotation(M[0]).shape == (3, 3)  # one matrix, or any stack
    from strain_morph.core.strain import as_rows
    assert np.array_equal(polar_rotation(as_rows(M), rows=True), as_rows(R))  # as rows


def test_not_metric_closed_forms():
    rng = np.random.default_rng(3)
    F = rng.normal(size=(50, 3, 3))
    F[np.linalg.det(F) < 0] *= -1
    assert not np.any(not_metric(strain_of(F)))  # every deformation's strain is a metric
    assert not_metric(np.array([[-0.5, 0, 0, 0, 0, 0]]))[0]  # zero length along x
    assert not_metric(np.array([[0, 0, 0, 0, 0, 1.0]]))[0]  # x and y axes of length 1, dot 1
    # unit axes, x at 26 degrees from y and from z, y and z almost perpendicular: no such
    # three vectors exist (only the determinant says so)
    assert not_metric(np.array([[0, 0, 0, 0.1, 0.9, 0.9]]))[0]
