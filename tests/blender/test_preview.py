"""Preview bakes: a coarse morph of a few frames, labelled, replaced by the full bake
(blender/inputs.py, bake.py, operators.py, panel.py, api.py)."""

import bpy
import numpy as np
import pytest

from strain_morph import api, core
from strain_morph.blender import inputs as inputs_module
from strain_morph.blender import job
from test_ui import draw_panel, labels, operators_drawn

PREVIEW = inputs_module.PREVIEW_FRAMES
RES = inputs_module.PREVIEW_RESOLUTION


@pytest.fixture
def solves(monkeypatch):
    """The keyword arguments of every core.morph_surface call (the real solve runs)."""
    calls = []
    real = core.morph_surface

    def spy(source, target, faces, times, **kwargs):
        calls.append(dict(kwargs, frames=len(times)))
        return real(source, target, faces, times, **kwargs)

    monkeypatch.setattr(core, "morph_surface", spy)
    return calls


def slider_keys(obj, name):
    from strain_morph.blender.bake import fcurve_collection, slider_path

    fc = fcurve_collection(obj).find(slider_path(name))
    co = np.empty(len(fc.keyframe_points) * 2, np.float32)
    fc.keyframe_points.foreach_get("co", co)
    return co.reshape(-1, 2).tolist()


def test_preview_is_coarse_labelled_and_keeps_the_full_settings(pair, helpers, solves):
    src, tgt = pair
    keys = api.bake(src, tgt, name="Morph", frames=30, frame_start=1, resolution=20,
                    preview=True, progress=lambda f, m: None)
    assert [k.name for k in keys] == [f"Morph Preview {i:04d}" for i in range(1, PREVIEW + 1)]
    assert api.bakes(src) == ["Morph Preview"]
    assert src.strain_morph.bakes["Morph Preview"].preview
    (call,) = solves
    assert call["frames"] == PREVIEW and call["resolution"] == RES
    # on the calling thread no bound on CHOLMOD's factorizations: the preview's options alone
    assert call["solver_options"] == inputs_module.PREVIEW_SOLVER
    assert "mesher" not in call                       # the default lattice, coarser
    # played over the frames the full bake will take, ending exactly at the target
    assert slider_keys(src, "Morph Preview") == [[1.0, 0.0], [30.0, 1.0]]
    np.testing.assert_allclose(helpers.evaluated_positions(src, 30),
                               helpers.positions(tgt.data), atol=1e-5)
    np.testing.assert_allclose(helpers.evaluated_positions(src, 1),
                               helpers.positions(src.data), atol=1e-5)
    # the panel's settings are still those of the full bake
    props = src.strain_morph
    assert (props.name, props.frames, props.resolution) == ("Morph", 30, 20)


def test_full_bake_replaces_its_preview(pair, helpers, solves):
    src, tgt = pair
    helpers.artist_setup(src)
    before = helpers.snapshot()
    api.bake(src, tgt, name="Morph", frames=6, resolution=RES, preview=True)
    keys = api.bake(src, tgt, name="Morph", frames=6, resolution=RES)
    assert [c.get("solver_options") for c in solves] == [inputs_module.PREVIEW_SOLVER, None]
    assert [c.get("mesher") for c in solves] == [None, None]        # both the default lattice
    assert api.bakes(src) == ["Morph"]
    assert not src.strain_morph.bakes["Morph"].preview
    assert [k.name for k in keys] == [f"Morph {i:04d}" for i in range(1, 7)]
    names = [kb.name for kb in src.data.shape_keys.key_blocks]
    assert not any("Preview" in n for n in names)
    assert "Morph Preview" not in src.keys()
    api.remove_bake(src, "Morph")
    bpy.context.scene.frame_set(1)
    after = helpers.snapshot()
    assert after["keys"] == before["keys"] and after["object"] == before["object"]


def test_a_preview_leaves_the_full_bake_and_other_previews_alone(pair, helpers, solves):
    src, tgt = pair
    api.bake(src, tgt, name="Morph", frames=4, resolution=RES)
    api.bake(src, tgt, name="Other", frames=4, resolution=RES, preview=True)
    api.bake(src, tgt, name="Morph", frames=4, resolution=RES, preview=True)
    assert api.bakes(src) == ["Morph", "Other Preview", "Morph Preview"]
    api.bake(src, tgt, name="Morph", frames=4, resolution=RES)
    assert api.bakes(src) == ["Morph", "Other Preview"]


def test_operator_preview_in_background(pair, solves):
    src, _ = pair
    src.strain_morph.resolution = 30
    assert bpy.ops.strain_morph.bake(frames=12, preview=True) == {'FINISHED'}
    assert api.bakes(src) == ["Morph Preview"]
    assert solves[0]["resolution"] == RES and solves[0]["frames"] == PREVIEW
    assert src.strain_morph.resolution == 30 and src.strain_morph.frames == 12


def test_a_lower_resolution_than_the_previews_is_kept(pair, solves):
    src, tgt = pair
    api.bake(src, tgt, frames=3, resolution=RES - 2, preview=True)
    assert solves[0]["resolution"] == RES - 2 and solves[0]["frames"] == 3


def test_a_bad_name_is_refused_before_solving(pair, solves):
    src, tgt = pair
    before = [kb.name for kb in (src.data.shape_keys.key_blocks if src.data.shape_keys else ())]
    with pytest.raises(core.MorphError, match="too long"):
        api.bake(src, tgt, name="x" * 55, preview=True)
    assert solves == []
    assert [kb.name for kb in (src.data.shape_keys.key_blocks
                               if src.data.shape_keys else ())] == before


def test_panel_has_a_preview_button_and_labels_previews(pair, helpers, monkeypatch):
    monkeypatch.setattr(core, "morph_surface", helpers.fake_morph())
    src, _ = pair
    log = draw_panel()
    bakes = operators_drawn(log, "strain_morph.bake")
    assert [getattr(op, "preview", False) for op in bakes] == [False, True]
    assert bpy.ops.strain_morph.bake(frames=3, name="Grow") == {'FINISHED'}
    monkeypatch.setattr(core, "morph_surface", _accepting_solver_options(helpers.fake_morph()))
    assert bpy.ops.strain_morph.bake(frames=3, name="Grow", preview=True) == {'FINISHED'}
    assert bpy.ops.strain_morph.bake(frames=3, name="Shrink", preview=True) == {'FINISHED'}
    log = draw_panel()
    assert "Grow (held while its preview exists)" in labels(log)
    assert "Grow Preview (preview)" in labels(log) and "Shrink Preview (preview)" in labels(log)


def _accepting_solver_options(morph):
    def wrapped(*args, solver_options=None, mesher=None, **kwargs):
        return morph(*args, **kwargs)
    return wrapped


def test_preview_button_has_its_own_tooltip():
    from strain_morph.blender.operators import STRAINMORPH_OT_bake

    full = STRAINMORPH_OT_bake.description(bpy.context, type("P", (), {"preview": False})())
    quick = STRAINMORPH_OT_bake.description(bpy.context, type("P", (), {"preview": True})())
    assert full == STRAINMORPH_OT_bake.__doc__ and "coarse" in quick and quick != full


def test_preview_through_the_job_runner(pair, helpers, solves):
    src, tgt = pair
    j = job.start(job.gather(src, tgt, frames=20, resolution=RES, preview=True))
    helpers.drive(j)
    result, keys = job.finish(j, lambda *a: None)
    assert result == {'FINISHED'} and len(keys) == PREVIEW
    assert api.bakes(src) == ["Morph Preview"] and solves[0]["frames"] == PREVIEW
    # beside the interface: the preview's options and the bound on CHOLMOD's factorizations
    assert solves[0]["solver_options"] == dict(inputs_module.PREVIEW_SOLVER, **job.INTERFACE_SOLVER)
    assert "frames 1-20" in src.strain_morph.bakes["Morph Preview"].info


def test_a_preview_over_a_full_bake_holds_it_at_the_source(pair, helpers, solves):
    from strain_morph.blender.bake import fcurve_collection, slider_path

    src, tgt = pair
    full = api.bake(src, tgt, name="Morph", frames=4, resolution=RES)
    last_full = helpers.evaluated_positions(src, 4)
    api.bake(src, tgt, name="Morph", frames=4, resolution=RES, preview=True)
    slider = fcurve_collection(src).find(slider_path("Morph"))
    assert slider.mute
    # only the preview plays: it ends at the target, not at the target plus the full bake
    np.testing.assert_allclose(helpers.evaluated_positions(src, 4),
                               helpers.positions(tgt.data), atol=1e-5)
    assert src["Morph"] == 0.0 and src["Morph Preview"] == 1.0
    api.remove_bake(src, "Morph Preview")
    assert not slider.mute and api.bakes(src) == ["Morph"]
    np.testing.assert_allclose(helpers.evaluated_positions(src, 4), last_full, atol=1e-6)
    assert [k.name for k in api.baked_keys(src, "Morph")] == [k.name for k in full]
    # previewed again, then replaced by a new full bake: that one plays
    api.bake(src, tgt, name="Morph", frames=4, resolution=RES, preview=True)
    api.bake(src, tgt, name="Morph", frames=4, resolution=RES)
    assert not fcurve_collection(src).find(slider_path("Morph")).mute
    assert api.bakes(src) == ["Morph"]
    np.testing.assert_allclose(helpers.evaluated_positions(src, 4),
                               helpers.positions(tgt.data), atol=1e-5)


def test_the_volume_option_reaches_the_solver_and_changes_the_in_between_frames(pair, solves):
    src, tgt = pair
    middle = {}
    for volume in ("LINEAR", "STRAIN"):
        keys = api.bake(src, tgt, name=volume.title(), frames=5, volume=volume, preview=True,
                        progress=lambda f, m: None)
        assert solves[-1]["volume"] == volume.lower()
        co = np.empty(len(src.data.vertices) * 3, np.float32)
        keys[PREVIEW // 2].data.foreach_get("co", co)
        middle[volume] = co.reshape(-1, 3)
        info = src.strain_morph.bakes[f"{volume.title()} Preview"].info
        assert f"{volume.lower()} volume" in info
    assert src.strain_morph.volume == "STRAIN"
    # the bent bar: the volume the blended strain gives is not the steadily changing one
    size = float(np.linalg.norm(np.ptp(middle["LINEAR"], axis=0)))
    assert np.abs(middle["STRAIN"] - middle["LINEAR"]).max() > 1e-4 * size


def test_a_preview_uses_the_lattice_whatever_the_volume_mesh(pair, solves):
    src, tgt = pair
    api.bake(src, tgt, frames=3, resolution=RES, mesher="FTETWILD", preview=True)
    api.bake(src, tgt, frames=3, resolution=RES, mesher="FTETWILD")
    assert [c.get("mesher") for c in solves] == [None, "ftetwild"]
    assert src.strain_morph.mesher == "FTETWILD"
