"""Add-on preferences: where the tetrahedralization cache lives, clearing it, and whether the
volume mesh is prepared in the background before the click."""

import os
import re
from pathlib import Path

import bpy
from bpy.props import BoolProperty, StringProperty


#: The add-on's package (``strain_morph``, or ``bl_ext.<repository>.strain_morph`` as an extension).
PACKAGE = __package__.rsplit(".", 1)[0]

#: Files the core writes into the cache: ``<kind>-<sha256>.npz``, and partial writes.
CACHE_FILE = re.compile(r"^[a-z_]+-[0-9a-f]{64}(\.npz|\.\w+\.tmp)$|^tmp\w+\.part\.npz$")


class STRAINMORPH_AP_preferences(bpy.types.AddonPreferences):
    """Preferences of the Strain Morph add-on"""

    bl_idname = PACKAGE

    cache_dir: StringProperty(
        name="Cache Folder", subtype='DIR_PATH', default="",
        description="Folder for the solver's cached volume meshes; empty uses the default "
                    "folder shown below")
    prework: BoolProperty(
        name="Prepare in the Background", default=True,
        description="Build the volume mesh of a source and target that fit at low priority "
                    "while the panel shows them, so Morph & Bake and Preview start sooner")

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "cache_dir")
        layout.prop(self, "prework")
        folder = cache_folder()
        iface = bpy.app.translations.pgettext_iface
        layout.label(text=iface("In use: {}").format(folder), translate=False)
        row = layout.row()
        row.operator("strain_morph.clear_cache", icon='TRASH')
        row.label(text=iface("{} cached files").format(len(cache_files(folder))),
                  translate=False)


def preferences():
    """The add-on's preferences, or None when it runs without being enabled (the bpy module)."""
    addon = bpy.context.preferences.addons.get(PACKAGE)
    return getattr(addon, "preferences", None) if addon is not None else None


def prework_enabled():
    """Whether the panel may prepare the volume mesh before the click (the preference; on
    when the add-on runs without being enabled)."""
    prefs = preferences()
    return bool(getattr(prefs, "prework", True))


def _default_folder():
    if PACKAGE.startswith("bl_ext.") and hasattr(bpy.utils, "extension_path_user"):
        return Path(bpy.utils.extension_path_user(PACKAGE, path="cache", create=True))
    return None


def cache_dir():
    """The cache folder to hand to the core, or None for the core's own default."""
    prefs = preferences()
    if prefs is not None and prefs.cache_dir:
        return bpy.path.abspath(prefs.cache_dir)
    folder = _default_folder()
    return str(folder) if folder is not None else None


def cache_folder():
    """The folder the cache is in now (the preference, the extension's, or the core's default)."""
    folder = cache_dir()
    if folder is not None:
        return Path(folder)
    from ..core.tetrahedralize import default_cache_dir

    return default_cache_dir()


def cache_files(folder):
    """The core's cache files in ``folder`` (nothing else that may live there)."""
    try:
        names = os.listdir(folder)
    except OSError:
        return []
    return [Path(folder) / n for n in names if CACHE_FILE.match(n)]


class STRAINMORPH_OT_clear_cache(bpy.types.Operator):
    """Delete the cached volume meshes; the next bake of each mesh computes them again"""

    bl_idname = "strain_morph.clear_cache"
    bl_label = "Strain Morph: Clear Cache"
    bl_options = {'REGISTER'}

    def execute(self, context):
        folder = cache_folder()
        removed, failed = 0, []
        for path in cache_files(folder):
            try:
                path.unlink()
                removed += 1
            except OSError as e:
                failed.append(f"{path.name}: {e.strerror}")
        if failed:
            self.report({'ERROR'}, f"Could not delete {len(failed)} cached files in {folder} "
                                   f"({failed[0]})")
            return {'CANCELLED'}
        self.report({'INFO'}, f"Deleted {removed} cached files from {folder}")
        return {'FINISHED'}


classes = (STRAINMORPH_AP_preferences, STRAINMORPH_OT_clear_cache)
