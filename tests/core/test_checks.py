import numpy as np
import pytest

from strain_morph.core import MorphError
from strain_morph.core.checks import check_anchors, check_cells, check_points, check_times


def test_points_come_back_as_float_arrays():
    out = check_points([[0, 1, 2], [3, 4, 5]], "rest")
    assert out.dtype == np.float64 and out.shape == (2, 3)


@pytest.mark.parametrize("points, message", [
    ([[0.0, 1.0]], r"rest must have shape \(n, 3\)"),
    (np.zeros((0, 3)), "rest has no vertices"),
    ([[0, 0, 0], [0, np.inf, 0]], "first at vertex 1"),
    ([["a", "b", "c"]], "rest must be an"),
])
def test_bad_points_name_the_argument(points, message):
    with pytest.raises(MorphError, match=message):
        check_points(points, "rest")


def test_times_are_a_flat_float_array():
    out = check_times([[0], [0.5], [1]])
    assert out.dtype == np.float64 and out.tolist() == [0.0, 0.5, 1.0]


def test_anchors_accept_integer_valued_numbers_and_name_what_they_index():
    assert check_anchors(np.array([4.0, 1.0, 7.0]), 8) == (4, 1, 7)
    with pytest.raises(MorphError, match="three surface vertex indices"):
        check_anchors([1.5, 2, 3], 8, "surface vertex")
    with pytest.raises(MorphError, match=r"out of range 0\.\.7"):
        check_anchors([1, 2, 8], 8)


def test_cells_accept_integer_valued_floats_and_name_the_first_bad_cell():
    tets = check_cells(np.array([[0.0, 1, 2, 3], [1, 2, 3, 4]]), 5, 4, name="tets", cell="tetrahedron")
    assert tets.dtype == np.int64
    with pytest.raises(MorphError, match=r"tetrahedron 1 \[1, 2, 3, 5\] has a vertex index out of range"):
        check_cells([[0, 1, 2, 3], [1, 2, 3, 5]], 5, 4, name="tets", cell="tetrahedron")
    with pytest.raises(MorphError, match=r"face 0 \[0, 0, 1\] repeats a vertex"):
        check_cells([[0, 0, 1]], 5, 3, name="faces", cell="face")
    assert check_cells([[0, 0, 1]], 5, 3, name="faces", cell="face", distinct=False).shape == (1, 3)
    with pytest.raises(MorphError, match="integer vertex indices"):
        check_cells([[0, 1, 2.5]], 5, 3, name="faces", cell="face")
    with pytest.raises(MorphError, match="faces is empty"):
        check_cells(np.zeros((0, 3), int), 5, 3, name="faces", cell="face")
