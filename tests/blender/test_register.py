"""register()/unregister() of the add-on, and what importing needs."""

import subprocess
import sys

import bpy

import strain_morph
from strain_morph.blender import UI_MODULES


def _classes():
    return [cls for m in UI_MODULES for cls in m.classes]


def _state():
    return dict(
        classes=[cls.is_registered for cls in _classes()],
        object_prop=hasattr(bpy.types.Object, "strain_morph"),
        pickers=(hasattr(bpy.types.Object, "strain_morph_target"),
                 hasattr(bpy.types.Scene, "strain_morph_source")),
        handlers=len(bpy.app.handlers.load_pre),
    )


def test_register_unregister_twice_leaves_nothing_behind():
    registered = _state()                      # the session fixture registered the add-on
    assert all(registered["classes"]) and registered["object_prop"]
    assert registered["pickers"] == (True, True)
    strain_morph.unregister()
    gone = _state()
    assert not any(gone["classes"]) and not gone["object_prop"]
    assert gone["pickers"] == (False, False)
    assert gone["handlers"] == registered["handlers"] - 1
    strain_morph.register()
    assert _state() == registered
    strain_morph.unregister()
    assert _state() == gone
    strain_morph.register()
    assert _state() == registered
    assert bpy.ops.strain_morph.bake.get_rna_type().name == "Strain Morph: Morph & Bake"


def _ours(cls):
    return cls.__module__.split(".")[0] == strain_morph.__name__


def _declared(cls):
    """The properties the add-on's code declares on cls, its mixins' included."""
    return {name for c in cls.__mro__ if _ours(c) for name in vars(c).get("__annotations__", {})}


def _registered(cls):
    """The properties Blender registered for cls, without those its bpy base type brings (a
    group that declares its own "name" lists both)."""
    if issubclass(cls, bpy.types.Operator):
        module, name = cls.bl_idname.split(".")
        rna = getattr(getattr(bpy.ops, module), name).get_rna_type()
        base = bpy.types.OperatorProperties.bl_rna
    else:
        rna, base = cls.bl_rna, next(c for c in cls.__mro__ if not _ours(c)).bl_rna
    builtin = {p.as_pointer() for p in base.properties}
    return [p for p in rna.properties if p.as_pointer() not in builtin]


def test_every_property_has_a_one_sentence_description():
    checked, declared = [], []
    for cls in _classes():
        for prop in _registered(cls):
            assert prop.description, f"{cls.__name__}.{prop.identifier} has no description"
            assert not prop.description.endswith("."), prop.description
            assert ". " not in prop.description, prop.description
            checked.append(f"{cls.__name__}.{prop.identifier}")
        declared += [f"{cls.__name__}.{name}" for name in _declared(cls)]
    for owner, name in ((bpy.types.Object, "strain_morph_target"),
                        (bpy.types.Scene, "strain_morph_source")):
        description = owner.bl_rna.properties[name].description
        assert description and not description.endswith(".") and ". " not in description
    assert sorted(checked) == sorted(declared)


def test_import_strain_morph_needs_no_bpy_but_the_api_does():
    code = ("import sys; sys.modules['bpy'] = None\n"
            "import strain_morph, strain_morph.core\n"
            "try:\n    import strain_morph.api\nexcept ImportError:\n    print('api needs bpy')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "api needs bpy"


def test_bake_is_one_undo_step_and_does_not_remember_script_arguments():
    """Undo cannot run in background Blender; check the flags that give one undo step and
    keep a script's arguments from leaking into the next panel bake."""
    from strain_morph.blender.operators import STRAINMORPH_OT_bake

    assert 'UNDO' in STRAINMORPH_OT_bake.bl_options
    rna = bpy.ops.strain_morph.bake.get_rna_type()
    for identifier in STRAINMORPH_OT_bake.__annotations__:
        assert rna.properties[identifier].is_skip_save, identifier


def test_a_process_that_registered_and_unregistered_exits_cleanly():
    """Blender 4.2's bpy module segfaults at exit after a registered PropertyGroup had a
    Python method or property callback (get=/update=/poll=); the mesh-only pickers are
    pointers with a module-level poll attached to Object and Scene themselves, which does
    not, and neither do the add-on preferences."""
    code = ("import bpy, strain_morph\nstrain_morph.register()\n"
            "o = bpy.data.objects.new('M', bpy.data.meshes.new('M'))\n"
            "o.strain_morph_target = o\nbpy.context.scene.strain_morph_source = o\n"
            "strain_morph.unregister()\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-2000:])


def test_property_groups_have_no_python_callbacks():
    from strain_morph.blender import properties

    for cls in properties.classes:
        methods = [n for n, v in vars(cls).items() if callable(v) and not n.startswith("__")]
        assert methods == [], (cls.__name__, methods)
        for identifier, spec in cls.__annotations__.items():
            keywords = getattr(spec, "keywords", {})
            assert not {"get", "set", "update", "poll"} & set(keywords), (cls.__name__, identifier)
