"""`bumplab.build_demo_scene`: the demo scene (its own scene, a floor and a sphere sharing one height map)."""

import os

import bpy

from ..errors import BumpLabError
from ..preferences import output_folder
from ..props import check, option
from ..scenes import demo


class BUMPLAB_OT_build_demo_scene(bpy.types.Operator):
    bl_idname = "bumplab.build_demo_scene"
    bl_label = "Build Demo Scene"
    bl_description = ("Add the scene 'BumpLab Demo': a floor and a sphere with a procedural brick-and-rivet "
                      "height map, a camera and a sun (rebuilding replaces the previous demo scene)")
    bl_options = {'REGISTER', 'UNDO'}

    map_size: option("map_size")

    def execute(self, context):
        try:
            check("map_size", self.map_size)
            height_path = demo.write_height(os.path.join(output_folder(context), "bumplab_demo_height.exr"),
                                            self.map_size)
        except BumpLabError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        scene = demo.build(height_path)
        if context.window is not None:
            context.window.scene = scene
        self.report({'INFO'}, f"Built scene '{scene.name}' (height map {height_path})")
        return {'FINISHED'}


classes = (BUMPLAB_OT_build_demo_scene,)
