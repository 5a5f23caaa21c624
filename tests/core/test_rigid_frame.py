import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from strain_morph.core import MorphError
from strain_morph.core.rigid_frame import canonical_frame, interpolated_motion, to_canonical

A, B, C = np.array([1.0, 2.0, 3.0]), np.array([4.0, -1.0, 5.0]), np.array([0.5, 3.0, -2.0])


def test_canonical_placement_puts_a_b_c_where_the_paper_says():
    f = canonical_frame(A, B, C)
    a, b, c = to_canonical(np.array([A, B, C]), f)
    np.testing.assert_allclose(a, 0.0, atol=1e-12)
    np.testing.assert_allclose(b[1:], 0.0, atol=1e-12)
    assert b[0] > 0
    assert abs(c[2]) < 1e-12 and c[1] > 0
    # the frame's parameters are the paper's: T = -A, R unit and normal to x and AB, rotation by alpha
    np.testing.assert_allclose(f.T, -A)
    assert abs(np.linalg.norm(f.R) - 1) < 1e-12 and abs(f.R[0]) < 1e-12
    u = (B - A) / np.linalg.norm(B - A)
    assert abs(f.alpha - np.arccos(u[0])) < 1e-12
    np.testing.assert_allclose(np.linalg.det(f.M), 1.0)


@pytest.mark.parametrize("bad, word", [((A, A, C), "coincide"), ((A, B, 2 * B - A), "collinear"),
                                       ((A, B, A + 1e-7 * (B - A) + [0, 0, 1e-12]), "collinear")])
def test_degenerate_reference_points_are_morph_errors(bad, word):
    with pytest.raises(MorphError, match=word):
        canonical_frame(*bad)


def test_b_already_on_the_axis():
    f = canonical_frame([0, 0, 0], [2, 0, 0], [1, -1, 0])
    c = to_canonical(np.array([[1.0, -1.0, 0.0]]), f)[0]
    assert c[1] > 0 and abs(c[2]) < 1e-12
    f = canonical_frame([0, 0, 0], [-2, 0, 0], [1, 1, 0])
    b = to_canonical(np.array([[-2.0, 0, 0]]), f)[0]
    np.testing.assert_allclose(b, [2, 0, 0], atol=1e-12)


@pytest.mark.parametrize("rigid", ["slerp", "paper"])
def test_motion_inverts_both_frames_at_the_ends(rigid):
    Q = Rotation.from_rotvec([0.4, 2.5, -1.0]).as_matrix()
    pts = np.array([A, B, C])
    moved = pts @ Q.T + [10.0, -4.0, 2.0]
    f0, f1 = canonical_frame(*pts), canonical_frame(*moved)
    for t, world, f in ((0.0, pts, f0), (1.0, moved, f1)):
        Qt, d = interpolated_motion(f0, f1, t, rigid)
        np.testing.assert_allclose(to_canonical(world, f) @ Qt.T + d, world, atol=1e-12)


def test_slerp_rotates_at_constant_rate():
    Q = Rotation.from_rotvec([0.0, 0.0, 2.0]).as_matrix()  # 2 rad about z
    pts = np.array([A, B, C])
    f0, f1 = canonical_frame(*pts), canonical_frame(*(pts @ Q.T))
    for t in (0.25, 0.5, 1.5):
        Qt, _ = interpolated_motion(f0, f1, t, "slerp")
        rel = Rotation.from_matrix(Qt @ f0.M)  # rotation applied to the source so far
        np.testing.assert_allclose(rel.as_rotvec(), [0, 0, 2.0 * t], atol=1e-12)


def test_paper_rule_interpolates_angles_linearly():
    f0 = canonical_frame([0, 0, 0], [1, 0, 0], [0, 1, 0])  # identity frame
    f1 = canonical_frame([0, 0, 0], [1, 0, 0], [0, np.cos(1.0), np.sin(1.0)])  # beta = -1
    assert abs(f1.beta + 1.0) < 1e-12
    Qt, _ = interpolated_motion(f0, f1, 0.5, "paper")
    np.testing.assert_allclose(Rotation.from_matrix(Qt).as_rotvec(), [0.5, 0, 0], atol=1e-12)
