"""Add-on preferences: what holds across blend files (the output folder), and where BumpLab writes."""

import bpy

from .props import option


class BUMPLAB_AddonPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    output_dir: option("output_dir", default="//bumplab/",
                       description="Where baked maps and reports go when the scene names no folder; '//' is "
                                   "the blend file's folder")

    def draw(self, context):
        self.layout.column().prop(self, "output_dir")


class _Defaults:
    """The preference defaults, for when BumpLab runs without being enabled as an add-on (venv tests, CLI)."""
    output_dir = "//bumplab/"


def get_preferences(context=None):
    context = context or bpy.context
    addon = context.preferences.addons.get(__package__)
    return addon.preferences if addon is not None else _Defaults


def output_folder(context=None, override=""):
    """Absolute folder for BumpLab's files: `override`, else the scene's setting, else the preference.

    A blend-relative '//' path in an unsaved file has no folder to be relative to; Blender's temporary
    folder stands in then.
    """
    context = context or bpy.context
    settings = getattr(context.scene, "bumplab", None)
    folder = override or (settings.output_dir if settings is not None else "") or get_preferences(context).output_dir
    if folder.startswith("//") and not bpy.data.filepath:
        return bpy.app.tempdir
    return bpy.path.abspath(folder)


classes = (BUMPLAB_AddonPreferences,)
register, unregister = bpy.utils.register_classes_factory(classes)
