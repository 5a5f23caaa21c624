import numpy as np
import pytest

from strain_morph.core import MorphError
from strain_morph.core.interpolation import interpolate_strain


def test_linear_is_eq4():
    e1 = np.array([[0.3, -0.1, 0.2, 0.05, -0.02, 0.4]])
    np.testing.assert_allclose(interpolate_strain(e1, 0.25, "linear"), 0.25 * e1)
    np.testing.assert_allclose(interpolate_strain(e1, 1.5, "linear"), 1.5 * e1)


@pytest.mark.parametrize("s", [3.0, 0.4])
def test_length_rule_changes_axis_length_linearly(s):
    # uniform stretch by s along canonical x: eps_x = (s^2 - 1) / 2
    e1 = np.array([[0.5 * (s**2 - 1), 0, 0, 0.1, 0.2, 0.3]])
    for t in (0.0, 0.3, 0.5, 1.0, 1.2):
        length = np.sqrt(1 + 2 * interpolate_strain(e1, t, "length")[0, 0])
        assert abs(length - (1 + t * (s - 1))) < 1e-12  # eq. (17): linear in t
        lin_sq = 1 + 2 * interpolate_strain(e1, t, "linear")[0, 0]
        assert abs(lin_sq - (1 + t * (s**2 - 1))) < 1e-12  # closed form of eq. (4): squared length
    mid_lin = np.sqrt(1 + 2 * interpolate_strain(e1, 0.5, "linear")[0, 0])
    assert abs(mid_lin - (1 + s) / 2) > 0.05  # linear strain does not change length linearly
    np.testing.assert_allclose(interpolate_strain(e1, 0.5, "length")[0, 3:], 0.5 * e1[0, 3:])


def test_length_rule_undefined_is_a_morph_error():
    with pytest.raises(MorphError, match="undefined"):
        interpolate_strain(np.array([[-0.5, 0, 0, 0, 0, 0]]), 0.5, "length")
    with pytest.raises(MorphError, match="zero length"):  # s = 0.5 extrapolated to t = 3
        interpolate_strain(np.array([[0.5 * (0.25 - 1), 0, 0, 0, 0, 0]]), 3.0, "length")
    with pytest.raises(MorphError, match="interpolation"):
        interpolate_strain(np.zeros((1, 6)), 0.5, "cubic")
