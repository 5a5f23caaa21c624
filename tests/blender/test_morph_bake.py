"""Morph & Bake end to end with the real solver (core.morph_surface), inside Blender."""

import math
import time
import warnings

import bpy
import numpy as np
import pytest

from strain_morph import api, core
from strain_morph.blender import job
from strain_morph.blender.properties import get_anchors, set_anchors


@pytest.fixture
def recorder(monkeypatch):
    """Wrap the real core.morph_surface and keep what it returned."""
    real = core.morph_surface
    results = []

    def morph(*args, **kwargs):
        r = real(*args, **kwargs)
        results.append((args, kwargs, r))
        return r

    monkeypatch.setattr(core, "morph_surface", morph)
    return results


def _diag(co):
    return float(np.linalg.norm(co.max(0) - co.min(0)))


def test_operator_bake_equals_the_solved_frames(pair, helpers, recorder):
    src, tgt = pair
    assert bpy.ops.strain_morph.bake(frames=5, frame_start=3, interpolation="LENGTH") == \
        {'FINISHED'}
    (args, kwargs, r), = recorder
    assert kwargs["interpolation"] == "length" and len(args[3]) == 5
    keys = [kb.name for kb in src.data.shape_keys.key_blocks]
    assert keys == ["Basis"] + [f"Morph {i:04d}" for i in range(1, 6)]
    source, target = helpers.positions(src.data), helpers.positions(tgt.data)
    tol = 1e-6 * _diag(source) + 1e-6          # float32 shape keys
    for i in range(5):
        got = helpers.evaluated_positions(src, 3 + i)
        np.testing.assert_allclose(got, r.frames[i], atol=tol)
    np.testing.assert_allclose(helpers.evaluated_positions(src, 3), source, atol=tol)
    np.testing.assert_allclose(helpers.evaluated_positions(src, 7), target, atol=tol)
    got = helpers.evaluated_positions(src, 5, subframe=0.5)
    np.testing.assert_allclose(got, 0.5 * (r.frames[2] + r.frames[3]), atol=tol)
    # the morph is not the straight blend (else this test could not tell them apart)
    straight = 0.5 * (source + target)
    assert np.abs(r.frames[2] - straight).max() > 100 * tol
    # the frame stays automatic, so a re-bake reproduces the same morph
    assert get_anchors(src.strain_morph) == (-1, -1, -1)
    assert bpy.ops.strain_morph.bake(frames=5, frame_start=3, interpolation="LENGTH") == \
        {'FINISHED'}
    (_, kwargs, r2) = recorder[-1]
    assert kwargs["anchors"] is None
    np.testing.assert_allclose(r2.frames, r.frames, atol=1e-9 * _diag(source))


def test_api_bake_world_space_rigid_target_gives_rigid_frames(pair, helpers, recorder):
    src, tgt = pair
    tgt.data = src.data.copy()                       # same shape, only the object moves
    tgt.location = (2.0, -1.0, 0.5)
    tgt.rotation_euler = (math.radians(30), math.radians(-20), math.radians(75))
    bpy.context.view_layer.update()
    keys = api.bake(src, tgt, frames=4, space="WORLD")
    assert [k.name for k in keys] == [f"Morph {i:04d}" for i in range(1, 5)]
    rest = helpers.positions(src.data)
    diag = _diag(rest)
    m_src = np.array(src.matrix_world)
    for i in range(4):
        world = helpers.evaluated_positions(src, 1 + i) @ m_src[:3, :3].T + m_src[:3, 3]
        # best rigid fit of the rest shape onto this frame (Kabsch): residual ~ 0
        a, b = rest - rest.mean(0), world - world.mean(0)
        u, _, vt = np.linalg.svd(a.T @ b)
        d = np.sign(np.linalg.det(u @ vt))
        R = u @ np.diag([1, 1, d]) @ vt
        assert np.abs(a @ R - b).max() < 1e-4 * diag, f"frame {i} is not rigid"
    m_tgt = np.array(tgt.matrix_world)
    np.testing.assert_allclose(world, rest @ m_tgt[:3, :3].T + m_tgt[:3, 3], atol=1e-5 * diag)
    # linear blending of this pair shrinks the shape mid-way (radius of gyration); the morph not
    def gyration(p):
        return float(np.sqrt(((p - p.mean(0)) ** 2).sum(1).mean()))

    world_rest = rest @ m_src[:3, :3].T + m_src[:3, 3]
    world_target = rest @ m_tgt[:3, :3].T + m_tgt[:3, 3]
    blend = 0.5 * (world_rest + world_target)
    assert gyration(blend) < 0.95 * gyration(rest)
    mid = helpers.evaluated_positions(src, 2)
    assert abs(gyration(mid) - gyration(rest)) < 1e-4 * diag


def _inputs(src, tgt, frames=6):
    return job.gather(src, tgt, frames=frames, frame_start=1, anchors=None,
                      interpolation="LINEAR", rigid="SLERP", space="LOCAL", resolution=0)


def test_polls_stay_responsive_with_the_real_solver(pair, helpers, monkeypatch, tmp_path):
    """The longest gap between two polls stays under 0.1 s, tetrahedralization included.

    The better of two runs counts: a worker that holds the GIL too long does so in both,
    while a shared machine that deschedules this process for a moment does it in one."""
    src, tgt = pair
    gaps = []
    for run in range(2):
        monkeypatch.setenv("STRAIN_MORPH_CACHE", str(tmp_path / str(run)))  # no cached mesh
        j = job.start(_inputs(src, tgt))
        longest, messages = helpers.drive(j)
        assert j.poll() == job.DONE, j.error
        assert any("tetra" in m.lower() for m in messages), sorted(set(messages))[:5]
        gaps.append(longest)
        if longest < 0.1:
            break
    assert min(gaps) < 0.1, f"main thread starved for {min(gaps):.3f} s in both runs"
    result, keys = job.finish(j, lambda kind, msg: None)
    assert result == {'FINISHED'} and len(keys) == 6


def test_cancel_during_tetrahedralization(pair, helpers, monkeypatch, tmp_path):
    monkeypatch.setenv("STRAIN_MORPH_CACHE", str(tmp_path))
    src, tgt = pair
    before = helpers.snapshot()
    j = job.start(_inputs(src, tgt))
    helpers.drive(j, until=lambda j: "tetra" in j.message.lower())
    assert j.poll() == job.RUNNING
    j.cancel()
    t0 = time.monotonic()
    helpers.drive(j)
    assert j.poll() == job.CANCELLED and time.monotonic() - t0 < 1.0
    assert job.finish(j, lambda kind, msg: None) == ({'CANCELLED'}, [])
    assert helpers.snapshot() == before


def test_auto_button_shows_the_solvers_choice(pair, helpers):
    src, tgt = pair
    assert get_anchors(src.strain_morph) == (-1, -1, -1)
    assert bpy.ops.strain_morph.anchors_auto() == {'FINISHED'}
    chosen = get_anchors(src.strain_morph)
    assert len(set(chosen)) == 3 and all(0 <= a < len(src.data.vertices) for a in chosen)
    # a bake with automatic anchors names the same three as its start for choosing them, and
    # leaves the frame automatic
    set_anchors(src.strain_morph, (-1, -1, -1))
    bpy.ops.strain_morph.bake(frames=3)
    assert get_anchors(src.strain_morph) == (-1, -1, -1)
    assert "auto (" + "/".join(map(str, chosen)) + ")" in src.strain_morph.bake_info


def test_core_error_arrives_as_one_report(helpers):
    """A sheet whose target folds it flat onto a line passes the Blender-side checks, but
    the engine finds the target's area zero."""
    verts = [(x, y, 0.0) for y in range(4) for x in range(4)]
    faces = [(i + 4 * j, i + 1 + 4 * j, i + 5 + 4 * j, i + 4 + 4 * j)
             for j in range(3) for i in range(3)]
    ma = bpy.data.meshes.new("Sheet")
    ma.from_pydata(verts, [], faces)
    mb = ma.copy()
    co = helpers.positions(mb)
    co[:, 2] = 0.3 * co[:, 0] ** 2
    co[:, 1] = 0.0
    helpers.set_positions(mb, co)
    a, b = helpers.link("Sheet", ma), helpers.link("Sheet.bent", mb)
    helpers.select(a, b)
    before = helpers.snapshot()
    with pytest.raises(RuntimeError) as info:
        bpy.ops.strain_morph.bake(frames=3)
    assert str(info.value).count("Error:") == 1, str(info.value)
    assert "unexpectedly" not in str(info.value)
    assert helpers.snapshot() == before


def test_api_bake_issues_what_the_panel_reports_as_warnings(pair, helpers, recorder):
    # the panel reports a bake's warnings; a script gets them as MorphWarning, after the keys
    # are written, and a bake without any issues none
    src, tgt = pair
    tgt.scale = (1.0, 1.0, 2.5)                      # non-uniform scale, Local space: a warning
    bpy.context.view_layer.update()
    with pytest.warns(api.MorphWarning, match="non-uniform scale") as caught:
        keys = api.bake(src, tgt, frames=3, frame_start=1)
    assert [k.name for k in keys] == [f"Morph {i:04d}" for i in range(1, 4)]
    ((_, _, result),) = recorder
    assert [str(w.message) for w in caught] == (
        job.gather(src, tgt, frames=3, frame_start=1).warnings + list(result.warnings))
    tgt.scale = (1.0, 1.0, 1.0)
    bpy.context.view_layer.update()
    with warnings.catch_warnings():
        warnings.simplefilter("error", api.MorphWarning)
        api.bake(src, tgt, frames=3, frame_start=1)


def test_a_mesh_split_along_a_seam_stays_shut(helpers):
    # edges split into two copies of their vertices (a UV seam, an imported mesh): the copies
    # are one point of the body and stay together on every frame, as shape keys keep them
    import bmesh

    mesh = helpers.bar_mesh("SeamedMesh")
    bm = bmesh.new()
    bm.from_mesh(mesh)
    ring = [e for e in bm.edges if all(abs(v.co.z - 0.5) < 1e-6 for v in e.verts)]
    bmesh.ops.split_edges(bm, edges=ring)
    bm.to_mesh(mesh)
    bm.free()
    src = helpers.link("Seamed", mesh)
    tgt_mesh = mesh.copy()
    helpers.set_positions(tgt_mesh, helpers.bend(helpers.positions(mesh), math.radians(60)))
    tgt = helpers.link("SeamedTarget", tgt_mesh)
    rest = helpers.positions(mesh)
    _, first, index = np.unique(rest, axis=0, return_index=True, return_inverse=True)
    index = np.asarray(index).reshape(-1)
    assert len(first) < len(rest)                  # the split made copies
    api.bake(src, tgt, frames=5)
    for frame in range(1, 6):
        co = helpers.evaluated_positions(src, frame)
        np.testing.assert_array_equal(co, co[first][index])
