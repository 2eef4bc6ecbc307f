"""`bumplab.convert_normal_map`: a normal map converted between tangent and object space for the active mesh,
into a new image datablock (and a file, when given), through `setup.normal_spaces.convert_image`."""

import bpy
from bpy.props import BoolProperty, StringProperty

from ..errors import BumpLabError
from ..props import check, option, scene_value
from ..setup.normal_spaces import convert_image


class BUMPLAB_OT_convert_normal_map(bpy.types.Operator):
    bl_idname = "bumplab.convert_normal_map"
    bl_label = "Convert Normal Map"
    bl_description = ("Convert a normal map between tangent and object space for the active mesh, with the "
                      "tangent frames Cycles renders with, into a new image '<map>_object' or '<map>_tangent' "
                      "(the source is never changed)")
    bl_options = {'REGISTER', 'UNDO'}

    image: StringProperty(name="Normal Map", default="",
                          description="Image datablock to convert; empty uses the BumpLab panel's normal map")
    to: option("convert_to")
    uv_map: option("uv_map")
    padding: option("padding")
    convention: option("convention")
    use_modifiers: BoolProperty(
        name="Use Modifiers", default=True,
        description="Convert on the mesh as its modifiers make it (what Cycles renders and Blender bakes); off: "
                    "on the base mesh, its rest shape")
    filepath: StringProperty(name="File", default="", subtype='FILE_PATH',
                             description="Also write the result to this file (.png, .tif or .exr); empty: only "
                                         "the datablock")
    depth: option("depth")

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        if obj is None or obj.type != 'MESH':
            cls.poll_message_set("Make a UV-mapped mesh object active: the map belongs to its UV layout")
            return False
        if context.mode != 'OBJECT':
            cls.poll_message_set("Switch to Object Mode (mesh data is not up to date in Edit Mode)")
            return False
        return True

    def execute(self, context):
        settings = context.scene.bumplab
        image = bpy.data.images.get(self.image) if self.image else settings.normal_map_image
        if image is None:
            self.report({'ERROR'}, f"no image named '{self.image}'" if self.image else
                        "no normal map: pick one in the BumpLab panel or pass image")
            return {'CANCELLED'}
        to = self.to if self.properties.is_property_set("to") else settings.convert_to
        values = {name: scene_value(self, context, name) for name in ("uv_map", "padding", "convention")}
        try:
            check("padding", values["padding"])
            converted = convert_image(context.active_object, image, to, **values,
                                      use_modifiers=self.use_modifiers, filepath=self.filepath,
                                      depth=self.depth if self.properties.is_property_set("depth") else None)
        except BumpLabError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        for warning in converted.warnings:
            self.report({'WARNING'}, warning)
        written = f" and {converted.path}" if converted.path else ""
        self.report({'INFO'}, f"Converted '{image.name}' to {to.lower()} space: '{converted.image.name}'{written} "
                              f"({converted.inside:.0%} of the texels in UV islands, {converted.seconds:.2f} s)")
        return {'FINISHED'}


classes = (BUMPLAB_OT_convert_normal_map,)
