"""`bumplab.setup_material` and `bumplab.clear_material`: one of the five techniques on the target meshes,
through `setup.techniques` (which validates every object before anything changes)."""

import bpy

from ..blender.selection import target_meshes
from ..choices import TECHNIQUE_LABELS, TECHNIQUE_OPTIONS
from ..errors import BumpLabError
from ..props import RANGES, check, option, scene_value
from ..setup import techniques


def _poll_objects(cls, context):
    if getattr(context.scene, "bumplab", None) is None:
        cls.poll_message_set("BumpLab's scene settings are not registered")
        return False
    if not target_meshes(context):
        cls.poll_message_set("Select a mesh object")
        return False
    return True


def _shadow_light_name(operator, settings):
    """The operator's shadow light when the caller set one (empty: none), else the scene's Sun lamp."""
    if operator.properties.is_property_set("shadow_light"):
        return operator.shadow_light
    return settings.shadow_light.name if settings.shadow_light is not None else ""


def _options(operator, context, technique):
    """SetupOptions from the operator and the scene; OptionError for a value the technique reads that lies
    outside its valid range (the others it ignores)."""
    settings = context.scene.bumplab
    values = {name: scene_value(operator, context, name) for name in (
        "height_scale", "uv_map", "steps", "refine", "subdivision", "displacement_mode", "midlevel", "space",
        "shadow_steps", "shadow_softness")}
    for name in ("height_scale",) + TECHNIQUE_OPTIONS.get(technique, ()):
        if name in RANGES:
            check(name, values[name])
    return techniques.SetupOptions(**values, filter=settings.filter, wrap=settings.wrap,
                                   shadow_light=_shadow_light_name(operator, settings))


class BUMPLAB_OT_setup_material(bpy.types.Operator):
    bl_idname = "bumplab.setup_material"
    bl_label = "Set Up Material"
    bl_description = ("Set up bump, normal, parallax, parallax occlusion or displacement from the height map on "
                      "the selected meshes, replacing only BumpLab's previous setup; options left unset come "
                      "from the scene's BumpLab settings")
    bl_options = {'REGISTER', 'UNDO'}

    technique: option("technique")
    height_image: option("height_image_name")
    height_scale: option("height_scale")
    uv_map: option("uv_map")
    steps: option("steps")
    refine: option("refine")
    subdivision: option("subdivision")
    displacement_mode: option("displacement_mode")
    midlevel: option("midlevel")
    space: option("space")
    shadow_light: option("shadow_light")
    shadow_steps: option("shadow_steps")
    shadow_softness: option("shadow_softness")

    @classmethod
    def poll(cls, context):
        if context.mode != 'OBJECT':
            cls.poll_message_set("Switch to Object Mode to set up (mesh data is not up to date in Edit Mode)")
            return False
        return _poll_objects(cls, context)

    def execute(self, context):
        settings = context.scene.bumplab
        image = bpy.data.images.get(self.height_image) if self.height_image else settings.height_image
        if self.height_image and image is None:
            self.report({'ERROR'}, f"no image named '{self.height_image}'")
            return {'CANCELLED'}
        technique = scene_value(self, context, "technique")
        try:
            done = techniques.set_up(target_meshes(context), technique, image, _options(self, context, technique))
        except BumpLabError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        for warning in done.warnings:
            self.report({'WARNING'}, warning)
        self.report({'INFO'}, f"{TECHNIQUE_LABELS[technique]} set up on {done.objects} object(s)")
        return {'FINISHED'}


class BUMPLAB_OT_clear_material(bpy.types.Operator):
    bl_idname = "bumplab.clear_material"
    bl_label = "Clear BumpLab Setup"
    bl_description = ("Remove BumpLab's nodes and modifiers from the selected meshes and restore the "
                      "material's original wiring")
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return _poll_objects(cls, context)

    def execute(self, context):
        try:
            count = techniques.clear(target_meshes(context))
        except BumpLabError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        self.report({'INFO'}, "Cleared BumpLab's setup" if count else "Nothing of BumpLab's to clear")
        return {'FINISHED'}


classes = (BUMPLAB_OT_setup_material, BUMPLAB_OT_clear_material)
