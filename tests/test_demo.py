"""The demo (tools/demo.py): its measures (tools/demo_metrics.py) and one small end-to-end run in bpy."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tools"))
import demo  # noqa: E402
import demo_metrics  # noqa: E402
import make_assets as M  # noqa: E402

HAVE_BPY = importlib.util.find_spec("bpy") is not None


@pytest.fixture(scope="module")
def trunk_curves():
    """Strain of the trunk's tip tetrahedron, on a coarser grid than the asset (faster)."""
    return demo_metrics.strain_curve_data("trunk", 9, n_along=20, n_cross=4)


def test_linear_blend_is_what_shape_keys_do():
    a = np.zeros((2, 3))
    b = np.array([[2.0, 0, 0], [0, 4.0, 0]])
    f = demo_metrics.linear_blend(a, b, [0.0, 0.25, 1.0])
    np.testing.assert_allclose(f[1], 0.25 * b)
    np.testing.assert_allclose(f[0], a)
    np.testing.assert_allclose(f[2], b)


def test_monotone_check():
    t = np.linspace(0, 1, 9)[:, None]
    assert demo_metrics.is_monotone(np.hstack([t, -t, 0 * t]), 1e-12)
    dip = (t - 0.5) ** 2  # falls by 0.25, rises by 0.25
    np.testing.assert_allclose(demo_metrics.reversal(dip), [0.25])
    np.testing.assert_allclose(demo_metrics.reversal(np.hstack([t, 2 * dip])), [0.0, 0.5], atol=1e-12)
    assert not demo_metrics.is_monotone(dip, 0.2)
    assert demo_metrics.is_monotone(dip, 0.3)  # a reversal below the tolerance is accepted


def test_tip_tet_is_in_the_last_layer_on_the_axis():
    p = M.build_pair("trunk", n_along=12, n_cross=2)
    k = demo_metrics.tip_tet(p)
    assert p.axis_param[p.tets[k]].min() == pytest.approx(11 / 12)
    # touches the axis: one of its vertices is a cross-section centre
    assert np.any(np.linalg.norm(p.rest[p.tets[k], :2], axis=1) < 1e-12)


def test_volume_deviation_of_a_collapsing_blend():
    """Linear blending of a half turn passes through a flat element at t = 0.5."""
    rest = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    tets = np.array([[0, 1, 2, 3]])
    goal = rest * np.array([-1.0, -1.0, 1.0])  # rotated by 180 degrees about z
    times = np.linspace(0, 1, 5)
    d = demo_metrics.volume_deviation(rest, tets, goal, demo_metrics.linear_blend(rest, goal, times), times)
    assert d["worst"] == pytest.approx(0.0, abs=1e-12)
    assert d["total"] == pytest.approx(1.0) and d["element"] == pytest.approx(1.0)
    rigid = np.array([rest, goal])  # the ends only: no deviation
    assert demo_metrics.volume_deviation(rest, tets, goal, rigid, [0.0, 1.0])["total"] == 0.0


def test_tip_strain_linear_blend_is_not_monotone_strain_field_is(trunk_curves):
    """The paper's Fig. 3: linear blending compresses the tip then restores it."""
    d = trunk_curves
    lin, st = d["linear"], d["strain"]
    np.testing.assert_allclose(lin[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(st[0], 0.0, atol=1e-6)
    # both end at the target's strain
    np.testing.assert_allclose(st[-1], lin[-1], atol=1e-3 * np.abs(lin[-1]).max() + 1e-6)
    scale = np.abs(np.vstack([lin, st])).max()
    # The interpolated strain field is not exactly compatible, so the solved
    # strain of components that should stay near zero wobbles a little (paper:
    # "nearly identical to zero"); on this grid by about 3 % of the largest
    # component, shrinking as the grid is refined. Linear blending reverses by
    # most of the scale (the tip is squeezed and released).
    tol = 0.05 * scale
    assert not demo_metrics.is_monotone(lin, tol)
    assert demo_metrics.is_monotone(st, tol)
    assert demo_metrics.reversal(lin).max() > 0.5 * scale  # squeezed and released
    # the tip turns by 270 degrees: blending I and that rotation halves the
    # squared lengths in the bending plane at t = 0.5 (strain about -1/4)
    assert lin.min() < -0.15


def test_strain_field_keeps_volumes_better_than_linear_blending(trunk_curves):
    v = trunk_curves["volume"]
    assert v["strain"]["element"] < 0.5 * v["linear"]["element"]
    assert v["strain"]["worst"] > 0.5  # no element squashed
    assert v["linear"]["worst"] < 0.2  # linear blending squashes the part that turns by 180


def smallest_pair():
    sizes = {name: len(M.read_obj(REPO / "assets" / name / "source.obj")[0])
             for name in M.PAIRS}
    return min(sizes, key=sizes.get)


@pytest.mark.blender
@pytest.mark.slow
@pytest.mark.skipif(not HAVE_BPY, reason="needs the bpy module")
def test_demo_runs_end_to_end_on_the_smallest_pair(tmp_path):
    import bpy

    pair = smallest_pair()
    lines = []
    r = demo.run(pair, tmp_path, size=160, frames=5, plot_frames=5,
                 grid=dict(n_along=6, n_cross=2), log=lines.append)
    for key in ("blend", "png", "curves"):
        assert r[key].exists() and r[key].stat().st_size > 1000, key
    img = demo_image(r["png"])
    assert img.shape[1] >= 160 and img.shape[0] > 20
    assert any("volume deviation" in line for line in lines)
    # the saved file has the baked keys on the timeline
    bpy.ops.wm.open_mainfile(filepath=str(r["blend"]))
    src = bpy.data.objects["Source"]
    keys = src.data.shape_keys.key_blocks
    assert len(keys) == 1 + 5  # Basis + one per baked frame
    assert src.data.shape_keys.animation_data is not None
    bpy.ops.wm.read_factory_settings(use_empty=True)


def demo_image(path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.imread(str(path))


def test_closed_surface_volume_only_for_closed_triangle_surfaces():
    P = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    closed = [(1, 2, 3), (0, 3, 2), (0, 1, 3), (0, 2, 1)]  # outward faces of a tet
    assert demo_metrics.closed_surface_volume(P, closed) == pytest.approx(1 / 6)
    assert demo_metrics.closed_surface_volume(P, closed[:3]) is None  # open
    assert demo_metrics.closed_surface_volume(P, [(0, 1, 2, 3)] + closed[1:]) is None  # not triangles
    frames = np.array([P, 2 * P])  # scaling by 2: volume 8x, straight path at t=0.5 is 4.5x
    dev = demo_metrics.surface_volume_deviation(np.array([P, 1.5 * P, 2 * P]), closed, [0.0, 0.5, 1.0])
    assert dev == pytest.approx(abs(1.5**3 / 4.5 - 1))
    assert demo_metrics.surface_volume_deviation(frames, closed[:3], [0.0, 1.0]) is None
