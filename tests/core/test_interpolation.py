import numpy as np
import pytest

from strain_morph.core import MorphError
from strain_morph.core.interpolation import interpolate_strain
from strain_morph.core.strain import not_metric, strain_of, strain_to_tensor


def test_linear_is_eq4():
    e1 = np.array([[0.3, -0.1, 0.2, 0.05, -0.02, 0.4]])
    np.testing.assert_allclose(interpolate_strain(e1, 0.25, "linear"), 0.25 * e1)
    np.testing.assert_allclose(interpolate_strain(e1, 1.5, "linear"), 1.5 * e1)


@pytest.mark.parametrize("s", [3.0, 0.4])
def test_length_rule_changes_axis_length_linearly(s):
    # uniform stretch by s along canonical x: eps_x = (s^2 - 1) / 2
    e1 = np.array([[0.5 * (s**2 - 1), 0, 0, 0.02, 0.04, 0.06]])
    for t in (0.0, 0.3, 0.5, 1.0, 1.2):
        length = np.sqrt(1 + 2 * interpolate_strain(e1, t, "length")[0, 0])
        assert abs(length - (1 + t * (s - 1))) < 1e-12  # eq. (17): linear in t
        if 1 + t * (s**2 - 1) <= 0:  # eq. (4) extrapolated shrinks x to nothing first
            with pytest.raises(MorphError, match="extrapolate less"):
                interpolate_strain(e1, t, "linear")
            continue
        lin_sq = 1 + 2 * interpolate_strain(e1, t, "linear")[0, 0]
        assert abs(lin_sq - (1 + t * (s**2 - 1))) < 1e-12  # closed form of eq. (4): squared length
    mid_lin = np.sqrt(1 + 2 * interpolate_strain(e1, 0.5, "linear")[0, 0])
    assert abs(mid_lin - (1 + s) / 2) > 0.05  # linear strain does not change length linearly
    np.testing.assert_allclose(interpolate_strain(e1, 1.0, "length"), e1, rtol=1e-12)


def axes_of(F):
    """Lengths (3,) of the deformed canonical axes F e_a and the cosines of their angles
    (yz, zx, xy)."""
    length = np.linalg.norm(F, axis=0)
    unit = F / length
    return length, np.array([unit[:, 1] @ unit[:, 2], unit[:, 2] @ unit[:, 0], unit[:, 0] @ unit[:, 1]])


def test_length_rule_changes_lengths_and_the_cosines_of_the_axes_angles_linearly():
    F = np.array([[3.0, 2.5, 0.2], [0.4, 2.0, -0.3], [0.1, 0.5, 1.5]])  # stretched and sheared
    e1 = strain_of(F[None])
    l1, c1 = axes_of(F)
    for t in (0.0, 0.2, 0.35, 0.5, 0.8, 1.0):
        C = np.eye(3) + 2 * strain_to_tensor(interpolate_strain(e1, t, "length"))[0]
        lt = np.sqrt(np.diag(C))
        np.testing.assert_allclose(lt, 1 + t * (l1 - 1), rtol=1e-12)
        ct = np.array([C[1, 2], C[2, 0], C[0, 1]]) / lt[[1, 2, 0]] / lt[[2, 0, 1]]
        np.testing.assert_allclose(ct, t * c1, atol=1e-12)


def test_length_rule_without_stretch_is_the_papers_linear_shear():
    e1 = np.array([[0.0, 0.0, 0.0, 0.3, -0.2, 0.4]])
    for t in (0.25, 0.5, 0.9):
        np.testing.assert_allclose(interpolate_strain(e1, t, "length"), t * e1, atol=1e-15)


def test_length_rule_keeps_a_deformation_where_linear_shear_would_not():
    # both axes stretched 4x, 18 degrees apart: eq. (20)-(22) with linear shear part way is a
    # "tensor" whose xy entry exceeds the product of the axis lengths (no deformation has it)
    F = np.array([[4.0, 4 * np.cos(0.1 * np.pi), 0], [0, 4 * np.sin(0.1 * np.pi), 0], [0, 0, 1]])
    e1 = strain_of(F[None])
    ts = np.linspace(0, 1, 101)
    papers = []
    for t in ts:
        e = interpolate_strain(e1, t, "length")
        assert not not_metric(e)[0]
        paper = e.copy()
        paper[:, 3:] = t * e1[:, 3:]
        papers.append(not_metric(paper)[0])
    assert any(papers)


def test_extrapolation_that_leaves_the_deformations_is_a_morph_error():
    e1 = np.array([[0.5 * (0.25 - 1), 0, 0, 0, 0, 0]])  # x halved: C_xx(t) = 1 - 0.75 t
    interpolate_strain(e1, 1.2, "linear")
    with pytest.raises(MorphError, match="extrapolate less"):
        interpolate_strain(e1, 1.5, "linear")


def test_length_rule_undefined_is_a_morph_error():
    with pytest.raises(MorphError, match="undefined"):
        interpolate_strain(np.array([[-0.5, 0, 0, 0, 0, 0]]), 0.5, "length")
    with pytest.raises(MorphError, match="zero length"):  # s = 0.5 extrapolated to t = 3
        interpolate_strain(np.array([[0.5 * (0.25 - 1), 0, 0, 0, 0, 0]]), 3.0, "length")
    with pytest.raises(MorphError, match="interpolation"):
        interpolate_strain(np.zeros((1, 6)), 0.5, "cubic")


def test_a_block_stretched_and_sheared_follows_the_length_rule_exactly():
    # a homogeneous target: every interpolated field is one deformation's; with the volume the
    # strain implies W = 0 is reached and the frames' distances are the closed form
    # sqrt(d^T C(t) d)
    from strain_morph.core import morph_tets
    from strain_morph.core.meshes import box_tets

    F = np.array([[4.0, 4 * np.cos(0.1 * np.pi), 0], [0, 4 * np.sin(0.1 * np.pi), 0], [0, 0, 1]])
    P, T = box_tets((2, 1, 1), (2.0, 1.0, 1.0))
    times = np.linspace(0, 1, 9)
    corner = lambda *x: int(np.flatnonzero(np.all(np.isclose(P, x), axis=1))[0])  # noqa: E731
    anchors = (corner(0, 0, 0), corner(2, 0, 0), corner(0, 1, 0))  # canonical axes = world axes
    r = morph_tets(P, T, P @ F.T, times, interpolation="length", anchors=anchors,
                   volume="strain")
    assert r.warnings == [] and all(s["converged"] for s in r.stats)
    d = P[:, None] - P[None]
    for t, X in zip(times, r.frames):
        C = np.eye(3) + 2 * strain_to_tensor(interpolate_strain(strain_of(F[None]), t, "length"))[0]
        got = np.linalg.norm(X[:, None] - X[None], axis=2)
        np.testing.assert_allclose(got, np.sqrt(np.einsum("ija,ab,ijb->ij", d, C, d)), atol=1e-5)  # the stop rule


def test_the_target_interpolates_every_volume_ratio_linearly():
    from strain_morph.core.interpolation import check_volume, interpolate_target
    from strain_morph.core.strain import det3

    rng = np.random.default_rng(4)
    F = np.eye(3) + 0.15 * rng.normal(size=(6, 3, 3))
    F[det3(F) < 0, 0] *= -1.0
    e1 = strain_of(F)
    for method in ("linear", "length"):
        for t in (0.0, 0.3, 1.0, 1.1):
            out = interpolate_target(e1, t, method)
            assert out.shape == (6, 7)
            np.testing.assert_allclose(out[:, 6], (1 - t) + t * det3(F), rtol=1e-12)
            # the strain takes that volume (sqrt det C = J) and keeps the rule's shape
            C = np.eye(3) + 2 * strain_to_tensor(out[:, :6])
            rule = np.eye(3) + 2 * strain_to_tensor(interpolate_strain(e1, t, method))
            np.testing.assert_allclose(np.sqrt(np.linalg.det(C)), out[:, 6], rtol=1e-12)
            np.testing.assert_allclose(C / np.cbrt(np.linalg.det(C))[:, None, None],
                                       rule / np.cbrt(np.linalg.det(rule))[:, None, None],
                                       atol=1e-12)
        np.testing.assert_allclose(interpolate_target(e1, 1.0, method)[:, :6], e1, atol=1e-14)
        assert np.all(interpolate_target(e1, 0.0, method)[:, :6] == 0.0)
    # a tet grown 3x in volume: back in time its volume reaches zero at t = -1/2
    grown = strain_of(np.cbrt(3.0) * np.eye(3)[None])
    assert interpolate_target(grown, -0.45)[0, 6] == pytest.approx(0.1)
    with pytest.raises(MorphError, match="volume of tetrahedron 0 reaches zero"):
        interpolate_target(grown, -0.55)
    with pytest.raises(MorphError, match="volume must be one of"):
        check_volume("cubic")


def test_with_volume_scales_a_metric_to_the_volume_keeping_its_shape():
    from strain_morph.core.interpolation import with_volume
    from strain_morph.core.strain import volume_ratio

    rng = np.random.default_rng(5)
    F = np.eye(3) + 0.3 * rng.normal(size=(8, 3, 3))
    e = strain_of(F)
    J = rng.uniform(0.2, 3.0, 8)
    out = with_volume(e, J)
    np.testing.assert_allclose(volume_ratio(out), J, rtol=1e-12)
    # the same deformation up to a uniform scale: J^(1/3) / |det F|^(1/3) times F's strain
    k = np.cbrt(J / np.abs(np.linalg.det(F)))
    np.testing.assert_allclose(out, strain_of(k[:, None, None] * F), atol=1e-12)
    np.testing.assert_allclose(with_volume(e, volume_ratio(e)), e, atol=1e-14)  # its own: unchanged
