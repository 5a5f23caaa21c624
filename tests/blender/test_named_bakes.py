"""Several named bakes on one object, all-or-nothing writing, earlier versions' bakes, the API,
and drivers that work without the add-on (blender/bake.py, api.py)."""

import bpy
import numpy as np
import pytest

import strain_morph
from strain_morph import api, core
from strain_morph.blender import actions, bake, drivers, job


def write(helpers, src, tgt, name="Morph", frames=5, frame_start=1, seed=0, **kw):
    inputs = job.gather(src, tgt, name=name, frames=frames, frame_start=frame_start, **kw)
    result = helpers.known_frames(inputs, seed)
    return bake.write_bake(src, inputs, result), result


def bake_part(snap, obj, name):
    """Everything of bake ``name`` in ``snap``: keys with data, drivers, slider, F-curve, record."""
    records = dict(snap["settings"][obj.name][2])
    ours = set(records.get(name, []))
    blocks, _curves, drivers, _ = snap["keys"][obj.name]
    props, _names, obj_curves, _ = snap["object"][obj.name]
    return ([b for b in blocks if b[0] in ours],
            [d for d in drivers if any(f'"{n}"' in d[0] for n in ours)],
            [p for p in props if p[0] == name],
            [c for c in obj_curves if c[0] == f'["{name}"]'],
            records.get(name))


def smile_offset(src, helpers):
    """What the user's Smile key adds to the mesh now (its value times its offset)."""
    smile = src.data.shape_keys.key_blocks["Smile"]
    basis = helpers.positions(src.data)
    co = np.empty(len(basis) * 3, np.float32)
    smile.data.foreach_get("co", co)
    return smile.value * (co.reshape(-1, 3) - basis)


def test_two_named_bakes_coexist_and_removing_one_leaves_the_other(pair, helpers):
    src, tgt = pair
    helpers.artist_setup(src)
    before = helpers.snapshot()
    keys_a, res_a = write(helpers, src, tgt, name="Morph", frames=5, frame_start=1)
    keys_b, res_b = write(helpers, src, tgt, name="Bend back", frames=3, frame_start=20, seed=1)
    assert api.bakes(src) == ["Morph", "Bend back"]
    assert [k.name for k in keys_b] == ["Bend back 0001", "Bend back 0002", "Bend back 0003"]
    assert [k.name for k in api.baked_keys(src, "Morph")] == [k.name for k in keys_a]
    # each slider drives its own keys only
    bpy.context.scene.frame_set(1)
    with_both = helpers.snapshot()
    assert src["Morph"] == 0.0 and src["Bend back"] == 0.0
    # the slider curves sit in the user's object action, beside its location
    assert {c[0] for c in with_both["object"]["Source"][2]} == \
        {'["Morph"]', '["Bend back"]', "location"}
    # Bend back at 1 while Morph is at 0: the mesh is Bend back's last frame, plus Smile at 0.2
    bpy.context.scene.frame_set(30)
    assert src["Morph"] == 1.0 and src["Bend back"] == 1.0
    basis = helpers.positions(src.data)
    expected = basis + (res_a.frames[-1] - basis) + (res_b.frames[-1] - basis) + \
        smile_offset(src, helpers)
    np.testing.assert_allclose(helpers.evaluated_positions(src, 30), expected, atol=1e-5)

    bpy.context.scene.frame_set(1)
    b_before = bake_part(helpers.snapshot(), src, "Bend back")
    api.remove_bake(src, name="Morph")
    after = helpers.snapshot()
    assert api.bakes(src) == ["Bend back"]
    assert bake_part(after, src, "Bend back") == b_before           # keys, drivers, slider, curve
    assert bake_part(after, src, "Morph") == ([], [], [], [], None)
    assert "Morph" not in src.keys()
    for i in range(3):
        got = helpers.evaluated_positions(src, 20 + i)
        np.testing.assert_allclose(got, res_b.frames[i] + smile_offset(src, helpers), atol=1e-5)
    api.remove_bake(src, name="Bend back")
    helpers.assert_removed(before)


def test_rebaking_a_name_replaces_exactly_that_bake(pair, helpers):
    src, tgt = pair
    helpers.artist_setup(src)
    write(helpers, src, tgt, name="Morph", frames=5)
    write(helpers, src, tgt, name="Other", frames=4, frame_start=40, seed=2)
    bpy.context.scene.frame_set(1)
    other = bake_part(helpers.snapshot(), src, "Other")
    keys, result = write(helpers, src, tgt, name="Morph", frames=3, frame_start=7, seed=3)
    bpy.context.scene.frame_set(1)
    snap = helpers.snapshot()
    assert bake_part(snap, src, "Other") == other
    names = [b[0] for b in snap["keys"]["Source"][0]]
    assert names == ["Basis", "Smile", "Other 0001", "Other 0002", "Other 0003", "Other 0004",
                     "Morph 0001", "Morph 0002", "Morph 0003"]
    assert len(src.data.shape_keys.animation_data.drivers) == 4 + 3
    for i in range(3):
        got = helpers.evaluated_positions(src, 7 + i)
        np.testing.assert_allclose(got, result.frames[i] + smile_offset(src, helpers), atol=1e-5)


class Boom(RuntimeError):
    pass


def _fail_on_call(monkeypatch, module, where, after):
    """Make ``module.<where>`` raise on its call number ``after + 1``."""
    original = getattr(module, where)
    calls = []

    def failing(*args, **kwargs):
        calls.append(1)
        if len(calls) > after:
            raise Boom(f"{where} failed on call {len(calls)}")
        return original(*args, **kwargs)

    monkeypatch.setattr(module, where, failing)
    return calls


@pytest.mark.parametrize("module, where, after", [(bake, "_frame", 2), (drivers, "add_driver", 3),
                                                  (actions, "set_linear_keys", 0)])
def test_an_error_while_writing_leaves_the_previous_bake(pair, helpers, monkeypatch, module, where,
                                                         after):
    src, tgt = pair
    helpers.artist_setup(src)
    write(helpers, src, tgt, name="Morph", frames=4, frame_start=3)
    write(helpers, src, tgt, name="Other", frames=3, frame_start=9, seed=4)
    fc = bake.fcurve_collection(src).find('["Morph"]')
    fc.keyframe_points.insert(30, 0.0)                   # a retimed slider must come back
    fc.keyframe_points[0].interpolation = 'BEZIER'
    fc.keyframe_points[0].easing = 'EASE_IN'
    playback = [helpers.evaluated_positions(src, f) for f in range(1, 12)]
    bpy.context.scene.frame_set(1)
    before = helpers.snapshot()
    kf_before = [(tuple(k.co), k.interpolation, k.easing, tuple(k.handle_left))
                 for k in fc.keyframe_points]
    calls = _fail_on_call(monkeypatch, module, where, after)
    inputs = job.gather(src, tgt, name="Morph", frames=6, frame_start=1)
    with pytest.raises(Boom):
        bake.write_bake(src, inputs, helpers.known_frames(inputs, seed=5))
    assert len(calls) == after + 1                      # it did fail mid-way, not before
    monkeypatch.undo()
    bpy.context.scene.frame_set(1)
    assert helpers.snapshot() == before
    fc = bake.fcurve_collection(src).find('["Morph"]')
    assert [(tuple(k.co), k.interpolation, k.easing, tuple(k.handle_left))
            for k in fc.keyframe_points] == kf_before
    assert not any(kb.name.startswith("Strain Morph") for kb in src.data.shape_keys.key_blocks)
    for f, seen in zip(range(1, 12), playback):          # and it plays as before
        np.testing.assert_array_equal(helpers.evaluated_positions(src, f), seen)


def test_an_error_in_a_first_bake_leaves_no_trace(pair, helpers, monkeypatch):
    src, tgt = pair
    before = helpers.snapshot()
    _fail_on_call(monkeypatch, drivers, "add_driver", 2)
    inputs = job.gather(src, tgt, name="Morph", frames=5, frame_start=1)
    with pytest.raises(Boom):
        bake.write_bake(src, inputs, helpers.known_frames(inputs))
    assert helpers.snapshot() == before
    assert src.data.shape_keys is None and src.animation_data is None
    assert "Morph" not in src.keys() and api.bakes(src) == []


def test_drivers_keep_working_with_the_add_on_unregistered(pair, helpers, tmp_path):
    src, tgt = pair
    _, result = write(helpers, src, tgt, name="Morph", frames=4, frame_start=5)
    path = str(tmp_path / "baked.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    strain_morph.unregister()
    filepaths = bpy.context.preferences.filepaths
    auto_run = filepaths.use_scripts_auto_execute
    filepaths.use_scripts_auto_execute = False          # no Python drivers may run
    try:
        assert not hasattr(bpy.types.Object, "strain_morph")
        bpy.ops.wm.open_mainfile(filepath=path)
        src = bpy.data.objects["Source"]
        for i in range(4):
            np.testing.assert_allclose(helpers.evaluated_positions(src, 5 + i), result.frames[i],
                                       atol=1e-5)
        u = 0.4
        np.testing.assert_allclose(helpers.evaluated_positions(src, 6, subframe=u),
                                   (1 - u) * result.frames[1] + u * result.frames[2], atol=1e-5)
        for fc in src.data.shape_keys.animation_data.drivers:
            assert fc.driver.is_valid and fc.driver.is_simple_expression
    finally:
        filepaths.use_scripts_auto_execute = auto_run
        strain_morph.register()


def _legacy_bake(src, helpers, count=4, start=1):
    """A bake as an earlier version wrote it: keys SM_0001... keyed one by one on the Key's
    action, recorded in ``strain_morph["baked_keys"]``."""
    if src.data.shape_keys is None:
        src.shape_key_add(name="Basis", from_mix=False)
    key = src.data.shape_keys
    if key.animation_data is None or key.animation_data.action is None:
        key.animation_data_create().action = bpy.data.actions.new(f"{src.name}_StrainMorph")
    names = []
    for i in range(count):
        kb = src.shape_key_add(name=f"SM_{i + 1:04d}", from_mix=False)
        co = helpers.positions(src.data)
        co[:, 0] += 0.1 * i
        kb.data.foreach_set("co", co.astype(np.float32).ravel())
        for f, v in ((start + i - 1, 0.0), (start + i, 1.0), (start + i + 1, 0.0)):
            kb.value = v
            kb.keyframe_insert("value", frame=f)
        names.append(kb.name)
    src.strain_morph["baked_keys"] = [{"name": n} for n in names]
    return names


def test_an_earlier_versions_bake_is_listed_and_replaced_by_a_rebake(pair, helpers):
    src, tgt = pair
    helpers.artist_setup(src)
    legacy = _legacy_bake(src, helpers)
    assert api.bakes(src) == ["Morph"]
    assert [k.name for k in api.baked_keys(src)] == legacy
    write(helpers, src, tgt, name="Other", frames=3)              # another name leaves it alone
    assert all(n in src.data.shape_keys.key_blocks for n in legacy)
    keys, _ = write(helpers, src, tgt, name="Morph", frames=3)
    present = [kb.name for kb in src.data.shape_keys.key_blocks]
    assert not any(n in present for n in legacy)
    paths = [fc.data_path for fc in bake.fcurve_collection(src.data.shape_keys)]
    assert paths == ['key_blocks["Smile"].value']        # the user's curve only
    assert src.strain_morph.get("baked_keys") is None
    assert api.bakes(src) == ["Other", "Morph"]


def test_an_earlier_versions_bake_can_be_removed(pair, helpers):
    src, tgt = pair
    helpers.artist_setup(src)
    before = helpers.snapshot()
    _legacy_bake(src, helpers)
    api.remove_bake(src)
    bpy.context.scene.frame_set(1)
    after = helpers.snapshot()
    assert after["keys"] == before["keys"] and after["object"] == before["object"]
    assert api.bakes(src) == []


def test_an_earlier_versions_bake_on_a_clean_object_goes_with_its_action(pair, helpers):
    src, tgt = pair
    src.shape_key_add(name="Basis", from_mix=False)
    before = helpers.snapshot()
    _legacy_bake(src, helpers)
    assert "Source_StrainMorph" in bpy.data.actions
    api.remove_bake(src)
    assert helpers.snapshot() == before
    assert "Source_StrainMorph" not in bpy.data.actions
    assert src.data.shape_keys.animation_data is None


def test_a_key_renamed_by_the_user_is_still_removed_with_its_bake(pair, helpers):
    src, tgt = pair
    keys, _ = write(helpers, src, tgt, name="Morph", frames=4)
    keys[2].name = "my favourite frame"
    assert "my favourite frame" in [k.name for k in api.baked_keys(src)]
    api.remove_bake(src)
    assert [kb.name for kb in src.data.shape_keys.key_blocks] == ["Basis"]
    assert src.data.shape_keys.animation_data is None


def test_names_with_quotes_and_backslashes(pair, helpers):
    src, tgt = pair
    name = 'Say "hi" \\ wave'
    _, result = write(helpers, src, tgt, name=name, frames=3, frame_start=2)
    assert src[name] == 0.0
    for i in range(3):
        np.testing.assert_allclose(helpers.evaluated_positions(src, 2 + i), result.frames[i],
                                   atol=1e-5)
    api.remove_bake(src, name)
    assert name not in src.keys() and api.bakes(src) == []


def test_api_bake_with_the_real_solver(pair, helpers):
    """The full path: solve, write, slider at 0, 0.37 and 1; the scene's start frame by default."""
    src, tgt = pair
    bpy.context.scene.frame_start = 4
    keys = api.bake(src, tgt, name="Bend", frames=5, resolution=8)
    assert [k.name for k in keys] == [f"Bend {i:04d}" for i in range(1, 6)]
    assert api.bakes(src) == ["Bend"] and src.strain_morph.bakes["Bend"].frame_start == 4
    solved = [helpers.evaluated_positions(src, 4 + i) for i in range(5)]
    np.testing.assert_allclose(solved[0], helpers.positions(src.data), atol=1e-5)
    np.testing.assert_allclose(solved[-1], helpers.positions(tgt.data), atol=1e-4)
    co = np.empty(len(solved[0]) * 3, np.float32)
    for i, kb in enumerate(keys):                       # each frame is exactly its key
        kb.data.foreach_get("co", co)
        np.testing.assert_allclose(solved[i], co.reshape(-1, 3), atol=1e-5)
    bake.fcurve_collection(src).find('["Bend"]').mute = True
    for value, expected in ((0.0, solved[0]), (1.0, solved[-1]),
                            (0.37, 0.52 * solved[1] + 0.48 * solved[2])):
        src["Bend"] = value
        np.testing.assert_allclose(helpers.evaluated_now(src), expected, atol=1e-5)
    with pytest.raises(core.MorphError, match="no bake named 'Nope'"):
        api.remove_bake(src, name="Nope")
    api.remove_bake(src, name="Bend")
    assert api.bakes(src) == [] and api.baked_keys(src, "Bend") == []


def test_api_bake_into_a_shape_key_of_the_source(pair, helpers):
    src, tgt = pair
    src.shape_key_add(name="Basis", from_mix=False)
    bent = src.shape_key_add(name="Bent", from_mix=False)
    bent_co = helpers.positions(tgt.data)
    bent.data.foreach_set("co", bent_co.astype(np.float32).ravel())
    bent.value = 0.0                                     # the key itself is not shown
    bpy.context.scene.frame_set(1)
    before = helpers.snapshot()
    keys = api.bake(src, target_key="Bent", name="Bend", frames=3, frame_start=1, resolution=8)
    assert [k.name for k in keys] == ["Bend 0001", "Bend 0002", "Bend 0003"]
    assert src.strain_morph.bakes["Bend"].target_key == "Bent"
    np.testing.assert_allclose(helpers.evaluated_positions(src, 3), bent_co, atol=1e-4)
    bpy.context.scene.frame_set(1)
    user = [b for b in helpers.snapshot()["keys"]["Source"][0] if b[0] in ("Basis", "Bent")]
    assert user == [b for b in before["keys"]["Source"][0]]     # the user's key is untouched
    api.remove_bake(src, name="Bend")
    bpy.context.scene.frame_set(1)
    after = helpers.snapshot()
    assert after["keys"] == before["keys"] and after["object"] == before["object"]


def test_api_bake_refuses_a_bad_name_before_solving(pair, helpers, monkeypatch):
    src, tgt = pair
    src["Morph"] = 0.5                                   # the user's property, not a bake
    solved = []
    monkeypatch.setattr(job, "solve_blocking", lambda inputs: solved.append(inputs))
    before = helpers.snapshot()
    with pytest.raises(core.MorphError, match="custom property 'Morph'"):
        api.bake(src, tgt, frames=3)
    assert solved == [] and helpers.snapshot() == before
