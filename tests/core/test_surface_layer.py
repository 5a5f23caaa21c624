import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from strain_morph.core.meshes import bend
from strain_morph.core.strain import as_rows, inv3, polar_rotation
from strain_morph.core.surface_layer import (ROTATION_FITS, SurfaceLayer, enclosed_volume,
                                             triangle_frames, triangle_gradient, volume_gradient)


def tube(n_len=24, n_around=12, length=6.0, radius=0.5):
    """Closed tube along x (capped by fans): (points, faces), outward normals."""
    x = np.linspace(0.0, length, n_len)
    a = np.linspace(0.0, 2 * np.pi, n_around, endpoint=False)
    ring = np.stack([np.zeros_like(a), radius * np.cos(a), radius * np.sin(a)], axis=1)
    pts = np.concatenate([ring + [xi, 0, 0] for xi in x] + [[[0, 0, 0]], [[length, 0, 0]]])
    faces = []
    for i in range(n_len - 1):
        for j in range(n_around):
            p, q = i * n_around + j, i * n_around + (j + 1) % n_around
            faces += [[p, p + n_around, q], [q, p + n_around, q + n_around]]
    c0, c1 = len(pts) - 2, len(pts) - 1
    last = (n_len - 1) * n_around
    for j in range(n_around):
        faces.append([c0, j, (j + 1) % n_around])
        faces.append([c1, last + (j + 1) % n_around, last + j])
    faces = np.array(faces)
    if enclosed_volume(pts, faces) < 0:
        faces = faces[:, [0, 2, 1]]
    return pts, faces


def test_gradient_of_a_linear_function_is_its_tangential_part():
    pts, faces = tube()
    a = np.array([0.3, -1.2, 2.0])
    G, area = triangle_gradient(pts, faces)
    g = (G @ (pts @ a)).reshape(-1, 3)
    P = pts[faces]
    n = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    n /= np.linalg.norm(n, axis=1)[:, None]
    tangential = a - (n @ a)[:, None] * n
    assert np.allclose(g, tangential, atol=1e-10)
    assert np.all(area > 0)


def test_volume_and_its_gradient():
    pts, faces = tube(length=6.0, radius=0.5)
    V = enclosed_volume(pts, faces)
    assert 0.95 * np.pi * 0.25 * 6.0 < V < np.pi * 0.25 * 6.0  # inscribed polygon prism
    rng = np.random.default_rng(0)
    d = rng.normal(size=pts.shape)
    h = 1e-6
    fd = (enclosed_volume(pts + h * d, faces) - enclosed_volume(pts - h * d, faces)) / (2 * h)
    assert np.isclose(fd, np.sum(volume_gradient(pts, faces) * d), rtol=1e-6)


def test_ends_are_exact_and_a_rigid_turn_is_reproduced():
    pts, faces = tube()
    Q = Rotation.from_rotvec([0.2, 1.1, -0.4]).as_matrix()
    target = pts @ Q.T + [1.0, 2.0, 3.0]
    rot1 = np.broadcast_to(Q, (len(faces), 3, 3))
    layer = SurfaceLayer(pts, target, faces, rot1, 0.1)
    assert np.allclose(layer.residual_angles(), 0.0, atol=1e-6)
    assert np.allclose(layer.frame(0.0, np.broadcast_to(np.eye(3), rot1.shape), pts), pts, atol=1e-9)
    assert np.allclose(layer.frame(1.0, rot1, target), target, atol=1e-9)
    # half way: the volume says "turned by half", the prior is the half-turned shape
    Qh = Rotation.from_rotvec(0.5 * np.array([0.2, 1.1, -0.4])).as_matrix()
    half = pts @ Qh.T + [0.5, 1.0, 1.5]
    x = layer.frame(0.5, np.broadcast_to(Qh, rot1.shape), half)
    assert np.allclose(x, half, atol=1e-8)
    # the same solve with its 3x3 inputs as rows (strain.as_rows)
    from strain_morph.core.strain import as_rows
    omega, stretch = 0.5 * layer.omega, 0.5 * (np.eye(3) + layer.stretch)
    rows = layer.solve(as_rows(np.broadcast_to(Qh, rot1.shape)), half, np.ascontiguousarray(omega.T),
                       as_rows(stretch), rows=True)
    assert np.array_equal(rows, layer.solve(np.broadcast_to(Qh, rot1.shape), half, omega, stretch))


def edge_lengths(X, faces):
    e = np.unique(np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), 1), axis=0)
    return np.linalg.norm(X[e[:, 0]] - X[e[:, 1]], axis=1)


@pytest.mark.parametrize("degrees", [90.0, 150.0])
def test_what_the_volume_misses_is_bent_not_blended(degrees):
    # the volume carried nothing of the bend (identity rotations; prior: the source moved
    # to the bent tube's centre, its volume right): half way the layer is the tube bent half
    # as much (edge lengths, volume); the linear blend shortens the edges
    pts, faces = tube()
    target = bend(pts, np.radians(degrees))
    half = bend(pts, np.radians(degrees / 2))
    eye = np.broadcast_to(np.eye(3), (len(faces), 3, 3))
    layer = SurfaceLayer(pts, target, faces, eye, 100.0)
    prior = pts + half.mean(axis=0) - pts.mean(axis=0)
    x = layer.frame(0.5, eye, prior)
    L_half = edge_lengths(half, faces)
    assert np.abs(edge_lengths(x, faces) / L_half - 1).max() < 0.01
    assert np.abs(edge_lengths(0.5 * (pts + target), faces) / L_half - 1).max() > 0.25
    assert np.isclose(enclosed_volume(x, faces), enclosed_volume(prior, faces), rtol=1e-6)
    assert abs(enclosed_volume(x, faces) / enclosed_volume(half, faces) - 1) < 0.002


def test_triangle_frames_scale_like_lengths():
    pts, faces = tube()
    F1 = triangle_frames(pts, faces)
    F2 = triangle_frames(3.0 * pts, faces)
    assert np.allclose(F2, 3.0 * F1)


@pytest.mark.parametrize("factor", [0.9, 0.99, 1.01, 1.1])
def test_the_layer_encloses_the_volume_it_is_asked(factor):
    """Given a volume, the layer's Newton steps on the constraint (each leaving about the
    square of the relative gap before it) land within 1e-6 of it, from a gap of 10% too;
    without one, the prior's."""
    pts, faces = tube()
    eye = np.broadcast_to(np.eye(3), (len(faces), 3, 3))
    layer = SurfaceLayer(pts, bend(pts, np.pi / 2), faces, eye, 100.0)
    prior = bend(pts, np.pi / 4)
    omega, stretch = 0.5 * layer.omega, 0.5 * (np.eye(3) + layer.stretch)
    V = enclosed_volume(prior, faces)
    x = layer.solve(eye, prior, omega, stretch, volume=factor * V)
    assert enclosed_volume(x, faces) == pytest.approx(factor * V, rel=1.5e-6)
    assert enclosed_volume(layer.solve(eye, prior, omega, stretch), faces) == pytest.approx(V, rel=1e-6)


def triangle_rotations(a, b, faces):
    """The polar rotation of every triangle's frame map from shape a to shape b."""
    return polar_rotation(triangle_frames(b, faces) @ inv3(triangle_frames(a, faces)))


def test_triangle_frames_as_rows():
    pts, faces = tube()
    assert np.allclose(triangle_frames(pts, faces, rows=True), as_rows(triangle_frames(pts, faces)))


def test_rotation_fits_keep_what_fits_together():
    # a bend is isometric: the half-bent tube, given its own rotations, is what the layer
    # returns with or without the rotation fits (they start where the gradients fit)
    pts, faces = tube()
    target, half = bend(pts, np.radians(150)), bend(pts, np.radians(75))
    R1, Rh = triangle_rotations(pts, target, faces), triangle_rotations(pts, half, faces)
    for fits in (0, ROTATION_FITS):
        layer = SurfaceLayer(pts, target, faces, R1, 100.0, rotation_fits=fits)
        x = layer.frame(0.5, Rh, half)
        assert np.abs(edge_lengths(x, faces) / edge_lengths(half, faces) - 1).max() < 1e-3
        assert np.allclose(layer.frame(1.0, R1, target), target, atol=1e-9)
        assert np.allclose(layer.frame(0.0, np.broadcast_to(np.eye(3), R1.shape), pts), pts,
                           atol=1e-9)


def noisy_half_bend(fits):
    """The tube half bent by the layer with ``fits`` steps from rotations off by a different
    random turn (about 25 degrees, up to about 60) on every triangle: (the mean relative
    edge-length error against the bend, which keeps lengths; the enclosed volume over the
    bend's)."""
    pts, faces = tube()
    target, half = bend(pts, np.radians(150)), bend(pts, np.radians(75))
    R1, Rh = triangle_rotations(pts, target, faces), triangle_rotations(pts, half, faces)
    noise = Rotation.from_rotvec(np.random.default_rng(1).normal(size=(len(faces), 3))
                                 * np.radians(25)).as_matrix()
    x = SurfaceLayer(pts, target, faces, R1, 100.0, rotation_fits=fits).frame(0.5, Rh @ noise, half)
    return (np.abs(edge_lengths(x, faces) / edge_lengths(half, faces) - 1).mean(),
            enclosed_volume(x, faces) / enclosed_volume(half, faces))


def test_rotation_fits_take_the_rotations_from_the_surface():
    # the noisy rotations' gradients do not fit together and the edges between them stretch
    # and shrink; each local/global step brings the edge lengths nearer the bend's, and the
    # volume stays the one asked
    errors, volumes = zip(*[noisy_half_bend(fits) for fits in range(5)])
    np.testing.assert_allclose(volumes, 1.0, rtol=1e-6)
    assert np.all(np.diff(errors) < 0)
    assert errors[0] > 0.05  # without the fits the noise shows
    assert errors[4] < 0.3 * errors[0]


def test_rotation_fits_converge_with_the_volume_met_at_every_placement():
    # the local/global steps are a fixed-point iteration of the volume-constrained fit: with
    # every placement meeting the volume, many steps keep lowering the error (placements that
    # only carried the first one's volume move over stalled from eight steps on)
    errors, volumes = zip(*[noisy_half_bend(fits) for fits in (8, 16, 32)])
    np.testing.assert_allclose(volumes, 1.0, rtol=1e-6)
    assert np.all(np.diff(errors) < 0)
    assert errors[-1] < 0.8 * errors[0]


def test_the_default_fits_the_rotations():
    pts, faces = tube()
    R1 = triangle_rotations(pts, bend(pts, np.radians(150)), faces)
    assert SurfaceLayer(pts, bend(pts, np.radians(150)), faces, R1, 100.0).rotation_fits \
        == ROTATION_FITS >= 1
