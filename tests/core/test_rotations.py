import numpy as np
from scipy.spatial.transform import Rotation

from strain_morph.core.rotations import rotation_rows, rotation_vectors
from strain_morph.core.strain import as_rows, from_rows


def vectors(seed):
    """Rotation vectors at every kind of angle: random ones, tiny ones, none, and angles of pi
    and just below it about every axis."""
    rng = np.random.default_rng(seed)
    axes = rng.normal(size=(60, 3))
    axes /= np.linalg.norm(axes, axis=1)[:, None]
    angles = np.concatenate([rng.uniform(0, np.pi, 40), 1e-9 * rng.uniform(size=5),
                             np.pi - 10.0 ** -np.arange(4, 9), [0.0], np.full(9, np.pi)])
    return axes * angles[:, None]


def test_rotation_rows_are_rodrigues_at_every_angle():
    omega = np.concatenate([vectors(6), [[0.0, 0.0, 3 * np.pi]]])
    R = from_rows(rotation_rows(omega))
    np.testing.assert_allclose(R, Rotation.from_rotvec(omega).as_matrix(), atol=1e-14)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-14)
    np.testing.assert_allclose(np.einsum("kij,kj->ki", R, omega), omega, atol=1e-14)  # the axis
    assert np.array_equal(rotation_rows(np.ascontiguousarray(omega.T), rows=True),
                          rotation_rows(omega))             # the vectors given as rows


def test_rotation_vectors_invert_rotation_rows():
    omega = vectors(7)
    R = rotation_rows(omega)
    back = rotation_vectors(R, rows=True)
    below = np.linalg.norm(omega, axis=1) < np.pi - 1e-7
    # below pi the vector is the one given; at pi, omega or -omega (the same rotation)
    np.testing.assert_allclose(back.T[below], omega[below], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(back, axis=0), np.linalg.norm(omega, axis=1),
                               atol=1e-12)
    np.testing.assert_allclose(rotation_rows(back, rows=True), R, atol=1e-14)
    assert np.array_equal(rotation_vectors(from_rows(R)), back.T)  # the stack layout


def test_rotation_vectors_are_the_shortest():
    # a rotation by 1.5 pi about an axis is one by pi / 2 about the opposite one
    R = rotation_rows(np.array([[0.0, 0.0, 1.5 * np.pi], [2 * np.pi, 0.0, 0.0]]))
    np.testing.assert_allclose(rotation_vectors(R, rows=True).T,
                               [[0.0, 0.0, -0.5 * np.pi], [0.0, 0.0, 0.0]], atol=1e-14)


def test_rotation_vectors_match_scipy():
    R = Rotation.random(500, random_state=3)
    np.testing.assert_allclose(rotation_vectors(as_rows(R.as_matrix()), rows=True).T,
                               R.as_rotvec(), atol=1e-13)
