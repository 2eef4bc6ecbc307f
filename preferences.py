"""Add-on preferences: defaults that hold across blend files."""

import bpy
from bpy.props import EnumProperty, FloatProperty, StringProperty

from .choices import FILTER_ITEMS


class BUMPLAB_AddonPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    output_dir: StringProperty(
        name="Output Folder",
        description="Where baked maps and reports go; '//' is the blend file's folder",
        subtype='DIR_PATH',
        default="//bumplab/",
    )
    default_height_scale: FloatProperty(
        name="Default Height Scale",
        description="Height scale in metres for new scenes: a height value of 1 lifts the surface by this much",
        default=0.02, min=0.0, soft_max=1.0, unit='LENGTH', precision=4,
    )
    default_filter: EnumProperty(
        name="Default Filter",
        description="Derivative filter new scenes start with",
        items=FILTER_ITEMS,
        default='SOBEL',
    )

    def draw(self, context):
        col = self.layout.column()
        col.prop(self, "output_dir")
        col.prop(self, "default_height_scale")
        col.prop(self, "default_filter")


class _Defaults:
    """The preference defaults, for when BumpLab runs without being enabled as an add-on (venv tests, CLI)."""
    output_dir = "//bumplab/"
    default_height_scale = 0.02
    default_filter = 'SOBEL'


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
