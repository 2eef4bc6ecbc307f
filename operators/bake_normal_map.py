"""`bumplab.bake_normal_map`: a tangent-space normal map from a height map (numpy filters or Cycles), through
`setup.normal_maps.bake_normal_map`.

Every option the caller does not set comes from the scene settings ``scene.bumplab``, so the sidebar button
and ``bpy.ops.bumplab.bake_normal_map(height_image="...", filter='SOBEL', height_scale=0.02)`` from Python both
work. ``scale=`` is the deprecated name of ``height_scale`` (it still works, with a warning, until 0.2).
"""

import bpy
from bpy.props import StringProperty

from ..bake.options import OptionError
from ..errors import BumpLabError
from ..preferences import output_folder
from ..props import RANGES, check, deprecated_alias, deprecated_value, option, scene_value
from ..setup.normal_maps import BakeOptions, bake_normal_map

REMOVED_IN = "0.2"


def _texel_size(value):
    """(sx, sy) in metres, or (0, 0) to measure it on the object's UVs; OptionError for anything else."""
    texel = tuple(value)
    if texel == (0.0, 0.0):
        return texel
    if 0.0 in texel:
        raise OptionError(RANGES["texel_size"], f"must be 0 in both components (measured on the object's UVs) "
                                                f"or set in both, got {texel}")
    return check("texel_size", texel)


class BUMPLAB_OT_bake_normal_map(bpy.types.Operator):
    bl_idname = "bumplab.bake_normal_map"
    bl_label = "Bake Normal Map"
    bl_description = ("Bake a tangent-space normal map from the height map at the active object's texel size, "
                      "save it to the output folder and load it as '<height>_normal'")
    bl_options = {'REGISTER', 'UNDO'}

    height_image: option("height_image_name")
    height_path: StringProperty(
        name="Height File",
        description="Height map file to read instead of an image datablock (PNG, TIFF, EXR)",
        default="", subtype='FILE_PATH',
    )
    channel: StringProperty(
        name="Channel",
        description="Channel holding the height (e.g. R, or a file's channel name); empty uses luminance",
        default="",
    )
    filter: option("filter")
    height_scale: option("height_scale")
    scale: deprecated_alias("height_scale", REMOVED_IN)
    convention: option("convention")
    depth: option("depth")
    wrap: option("wrap")
    backend: option("backend")
    texel_size: option("texel_size")
    uv_map: option("uv_map")
    output_dir: option("output_dir")

    @classmethod
    def poll(cls, context):
        if context.scene is None:
            cls.poll_message_set("Needs a scene")
            return False
        if context.mode != 'OBJECT':
            cls.poll_message_set("Switch to Object Mode to bake (mesh data is not up to date in Edit Mode)")
            return False
        return True

    def execute(self, context):
        height_scale, deprecation = deprecated_value(self, context, "height_scale", "scale", REMOVED_IN)
        if deprecation:
            self.report({'WARNING'}, deprecation)
        try:
            options = BakeOptions(height_scale=check("height_scale", height_scale), channel=self.channel,
                                  texel_size=_texel_size(self.texel_size),
                                  **{name: scene_value(self, context, name) for name in (
                                      "filter", "convention", "depth", "wrap", "backend", "uv_map")})
        except OptionError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        height_image = self.height_image
        settings = getattr(context.scene, "bumplab", None)
        if not height_image and not self.height_path and settings is not None and settings.height_image is not None:
            height_image = settings.height_image.name
        try:
            baked = bake_normal_map(context, output_folder(context, self.output_dir), options,
                                    height_image=height_image, height_path=self.height_path)
        except BumpLabError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        for warning in baked.warnings:
            self.report({'WARNING'}, warning)
        texel = baked.texel_size
        self.report({'INFO'}, f"Baked '{baked.image.name}' ({baked.size[0]}x{baked.size[1]}, "
                              f"{baked.params['filter']}, texel {texel[0]:.4g} x {texel[1]:.4g} m) to "
                              f"{baked.path} in {baked.seconds:.2f} s")
        return {'FINISHED'}


classes = (BUMPLAB_OT_bake_normal_map,)
