"""Blender conventions: labels, menus, pickers, preferences and the cache, Remove Bake."""

import types

import bpy
import pytest

from strain_morph import core
from strain_morph.blender import anchor_ops, bake, modal, operators, prefs, properties


def _all_operators():
    return operators.classes + anchor_ops.classes + prefs.classes[1:]


def test_operator_labels_read_well_in_search_and_undo_history():
    for cls in _all_operators():
        assert cls.bl_label.startswith("Strain Morph: "), cls.bl_label
        doc = cls.__doc__
        assert "\n" not in doc and "eq." not in doc and not doc.endswith("."), doc


def test_every_icon_drawn_exists():
    import inspect
    import re

    from strain_morph.blender import panel

    icons = set(bpy.types.UILayout.bl_rna.functions["label"].parameters["icon"].enum_items.keys())
    used = set()
    for module in (panel, operators, anchor_ops, prefs):
        used |= set(re.findall(r"icon='([A-Z_0-9]+)'", inspect.getsource(module)))
    assert used and used <= icons, used - icons


def test_tooltips_have_no_paper_equation_numbers():
    for items in (properties.INTERPOLATION_ITEMS, properties.RIGID_ITEMS, properties.SPACE_ITEMS):
        for _, _, tip in items:
            assert "eq" not in tip.lower().split() and "eq." not in tip, tip


def test_menu_entries_beside_join_as_shapes_and_in_object_animation():
    for menu, fn in (("MESH_MT_shape_key_context_menu", "draw_shape_key_menu"),
                     ("VIEW3D_MT_object_animation", "draw_animation_menu")):
        cls = getattr(bpy.types, menu)
        drawn = [f.__name__ for f in cls._dyn_ui_initialize()]
        assert fn in drawn, (menu, drawn)


def test_object_pickers_list_meshes_only(pair):
    src, _ = pair
    empty = bpy.data.objects.new("Empty", None)
    for owner, name in ((bpy.types.Object, "strain_morph_target"),
                        (bpy.types.Scene, "strain_morph_source")):
        poll = owner.bl_rna.properties[name]
        assert poll.fixed_type.identifier == "Object"
    assert properties.is_mesh_object(None, src) and not properties.is_mesh_object(None, empty)


def test_pick_uses_the_eyedropper_enter_accepts_and_cancel_clears(pair):
    src, _ = pair
    src.strain_morph.anchor_a, src.strain_morph.anchor_b = 3, 4
    area = next(a for a in bpy.context.screen.areas if a.type == 'VIEW_3D')
    region = next(r for r in area.regions if r.type == 'WINDOW')
    cls = anchor_ops.STRAINMORPH_OT_pick_anchors
    for end, result, kept in (('RET', {'FINISHED'}, (3, 4, -1)),
                              ('ESC', {'CANCELLED'}, (3, 4, -1))):
        op = types.SimpleNamespace(first=0, single=False, reports=[])
        op.report = lambda kind, msg: op.reports.append((kind, msg))
        for name in ("begin", "modal", "cancel", "_pick", "_header", "_finish"):
            setattr(op, name, getattr(cls, name).__get__(op))
        with bpy.context.temp_override(area=area, region=region):
            op.begin(bpy.context)
            entry = modal.entry_of(op)
            assert entry.cursor and entry.header_area == area.as_pointer()
            event = types.SimpleNamespace(type=end, value='PRESS', mouse_x=0, mouse_y=0)
            assert op.modal(bpy.context, event) == result
        assert modal.entry_of(op) is None
        assert properties.get_anchors(src.strain_morph) == kept
    # Blender calls cancel() when it ends the modal itself (file closed)
    with bpy.context.temp_override(area=area, region=region):
        op.begin(bpy.context)
        op.cancel(bpy.context)
    assert modal.entry_of(op) is None


def test_remove_bake_operator_removes_that_bake_only(pair, helpers, monkeypatch):
    monkeypatch.setattr(core, "morph_surface", helpers.fake_morph())
    src, _ = pair
    bpy.ops.strain_morph.bake(frames=3, name="Grow")
    bpy.ops.strain_morph.bake(frames=4, name="Shrink")
    grow = bake.key_names(src, "Grow")
    before = helpers.snapshot()
    with pytest.raises(RuntimeError, match="no bake named 'Nope'.*'Grow', 'Shrink'"):
        bpy.ops.strain_morph.remove_bake(name="Nope")
    assert helpers.snapshot() == before
    assert bpy.ops.strain_morph.remove_bake(name="Shrink") == {'FINISHED'}
    assert bake.bakes(src) == ["Grow"] and bake.key_names(src, "Grow") == grow
    assert operators.STRAINMORPH_OT_remove_bake.bl_label == "Strain Morph: Remove Bake"


def test_preferences_cache_folder_and_clear_cache(tmp_path, monkeypatch):
    assert prefs.STRAINMORPH_AP_preferences.bl_idname == "strain_morph"
    monkeypatch.setenv("STRAIN_MORPH_CACHE", str(tmp_path))
    # not installed as an extension here: the core's default folder
    assert prefs.cache_dir() is None and prefs.cache_folder() == tmp_path
    ours = [tmp_path / ("tets-" + "a" * 64 + ".npz"), tmp_path / ("fit-" + "b" * 64 + ".npz")]
    theirs = tmp_path / "notes.txt"
    for path in ours + [theirs]:
        path.write_bytes(b"x")
    assert sorted(prefs.cache_files(tmp_path)) == sorted(ours)
    assert bpy.ops.strain_morph.clear_cache() == {'FINISHED'}
    assert not any(p.exists() for p in ours) and theirs.exists()


def test_extension_cache_folder_is_the_extensions_user_folder(monkeypatch, tmp_path):
    calls = []

    def extension_path_user(package, path="", create=False):
        calls.append((package, path, create))
        return str(tmp_path / path)

    monkeypatch.setattr(prefs, "PACKAGE", "bl_ext.user_default.strain_morph")
    monkeypatch.setattr(bpy.utils, "extension_path_user", extension_path_user)
    assert prefs.cache_dir() == str(tmp_path / "cache")
    assert calls == [("bl_ext.user_default.strain_morph", "cache", True)]
