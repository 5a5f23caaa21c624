"""The bundled demo assets (tools/make_assets.py, assets/)."""

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tools"))
import make_assets as M  # noqa: E402

from strain_morph.core.strain import signed_volumes  # noqa: E402
from strain_morph.core.surface_layer import enclosed_volume  # noqa: E402

PROCEDURAL = [p for p in M.PAIRS if p != "suzanne"]
HAVE_BPY = importlib.util.find_spec("bpy") is not None


@pytest.mark.parametrize("name", M.PAIRS)
def test_files_are_consistent_pairs(name):
    src, fs = M.read_obj(REPO / "assets" / name / "source.obj")
    tgt, ft = M.read_obj(REPO / "assets" / name / "target.obj")
    assert src.shape == tgt.shape and src.shape[0] > 100
    assert fs == ft
    assert max(max(f) for f in fs) == len(src) - 1  # every vertex used, none missing
    assert len({i for f in fs for i in f}) == len(src)
    assert not np.allclose(src, tgt)
    for which in ("source.obj", "target.obj"):
        assert (REPO / "assets" / name / which).stat().st_size < 300_000


@pytest.mark.parametrize("name", PROCEDURAL)
def test_committed_files_equal_a_fresh_build(name, tmp_path):
    """The committed OBJs are exactly what the script writes now (deterministic, up to date)."""
    M.write_pair(M.build_pair(name), tmp_path)
    for which in ("source.obj", "target.obj"):
        assert (tmp_path / name / which).read_bytes() == \
            (REPO / "assets" / name / which).read_bytes()


@pytest.mark.parametrize("name", PROCEDURAL)
def test_tet_grid_and_surface_agree(name):
    p = M.build_pair(name)
    assert np.array_equal(p.source, p.rest[p.surface_index])
    assert np.array_equal(p.target, p.goal[p.surface_index])
    v0 = signed_volumes(p.rest, p.tets)
    v1 = signed_volumes(p.goal, p.tets)
    assert (v0 > 0).all() and (v1 > 0).all()  # no inverted element at either end
    # closed, consistently oriented surface: each directed edge once, its reverse once
    F = p.faces
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    assert len(np.unique(E, axis=0)) == len(E)
    assert set(map(tuple, E)) == set(map(tuple, E[:, ::-1]))
    # outward: enclosed volume of the surface equals the tet volume, at both ends
    for X, V in ((p.source, v0.sum()), (p.target, v1.sum())):
        assert enclosed_volume(X, F) == pytest.approx(V, rel=1e-9)


def test_twist_target_is_source_twisted_by_180_degrees():
    """Closed form of the twist: each cross-section turned by 180 * (x - x0) / L about x."""
    src, _ = M.read_obj(REPO / "assets" / "twist" / "source.obj")
    tgt, _ = M.read_obj(REPO / "assets" / "twist" / "target.obj")
    x0, x1 = src[:, 0].min(), src[:, 0].max()
    phi = math.pi * (src[:, 0] - x0) / (x1 - x0)
    expect = np.stack([src[:, 0],
                       np.cos(phi) * src[:, 1] - np.sin(phi) * src[:, 2],
                       np.sin(phi) * src[:, 1] + np.cos(phi) * src[:, 2]], axis=1)
    np.testing.assert_allclose(tgt, expect, atol=2e-6)  # files hold 6 decimals
    end = np.isclose(src[:, 0], x1)
    np.testing.assert_allclose(tgt[end, 1:], -src[end, 1:], atol=2e-6)  # far end upside down
    start = np.isclose(src[:, 0], x0)
    np.testing.assert_allclose(tgt[start], src[start], atol=2e-6)
    # the twist preserves every cross-section's distances from the axis
    np.testing.assert_allclose(np.hypot(tgt[:, 1], tgt[:, 2]), np.hypot(src[:, 1], src[:, 2]),
                               atol=2e-6)


def test_bend_keeps_the_centre_line_length_and_turns_the_tip_by_90_degrees():
    p = M.build_pair("bend")
    tip = p.axis_param[p.surface_index] == 1.0
    base = p.axis_param[p.surface_index] == 0.0
    np.testing.assert_allclose(p.target[base], p.source[base], atol=1e-12)
    # the tip's end face: its normal (was -z) now points along +x
    tip_face = p.target[tip]
    c = tip_face - tip_face.mean(0)
    normal = np.linalg.svd(c)[2][-1]
    assert abs(abs(normal[0]) - 1.0) < 1e-6
    # quarter circle of radius 2L/pi: the tip centre lies at (R, 0, -R)
    R = 2 * M.BEND_LENGTH / math.pi
    np.testing.assert_allclose(tip_face.mean(0), [R, 0.0, -R], atol=1e-4)


def test_trunk_curls_by_270_degrees_at_the_tip():
    p = M.build_pair("trunk")
    s = p.axis_param
    tip = p.goal[s == 1.0] - p.goal[s == 1.0].mean(0)
    normal = np.linalg.svd(tip)[2][-1]
    # tangent at the tip is (sin 270, 0, -cos 270) = (-1, 0, 0)
    assert abs(abs(normal[0]) - 1.0) < 1e-6
    # tip radius is the built one (the bend does not squash cross-sections)
    assert np.abs(tip).max() == pytest.approx(M.TRUNK_RADII[1], rel=1e-9)


def test_grid_builder_counts():
    P, T = M.tube_grid(3, 2)
    assert P.shape == (4 * 9, 3) and T.shape == (6 * 3 * 4, 4)
    assert np.allclose(np.abs(signed_volumes(P, T)).sum(), 1.0 * 2 * 2)  # the box's volume


def test_build_pair_rejects_unknown_names():
    with pytest.raises(ValueError, match="unknown pair"):
        M.build_pair("teapot")


@pytest.mark.blender
@pytest.mark.skipif(not HAVE_BPY, reason="needs the bpy module")
def test_suzanne_file_equals_a_fresh_build():
    p = M.build_suzanne()
    src, faces = M.read_obj(REPO / "assets" / "suzanne" / "source.obj")
    tgt, _ = M.read_obj(REPO / "assets" / "suzanne" / "target.obj")
    assert faces == [tuple(f) for f in p.faces]
    np.testing.assert_allclose(src, p.source, atol=2e-6)
    np.testing.assert_allclose(tgt, p.target, atol=2e-6)
    # the pose moves the top of the head, not the whole model rigidly
    moved = np.linalg.norm(tgt - src, axis=1)
    assert moved.max() > 0.3 and np.median(moved) > 0.05
