"""`bumplab.compute_tangents`: MikkTSpace tangents as corner attributes on the target meshes
(`setup.tangents`, which computes every mesh before writing any)."""

import bpy

from ..blender.selection import target_meshes
from ..errors import BumpLabError
from ..props import option
from ..setup.tangents import compute_tangents


class BUMPLAB_OT_compute_tangents(bpy.types.Operator):
    bl_idname = "bumplab.compute_tangents"
    bl_label = "Compute Tangents"
    bl_description = (
        "Store MikkTSpace tangents and bitangent signs as corner attributes "
        "(bumplab_tangent, bumplab_tangent_sign) on the selected meshes, n-gons included"
    )
    bl_options = {'REGISTER', 'UNDO'}

    uv_map: option("uv_map")

    @classmethod
    def poll(cls, context):
        if not target_meshes(context):
            cls.poll_message_set("Select a mesh object")
            return False
        return True

    def execute(self, context):
        # Names before the mode switch: it may invalidate the objects' references.
        names = [obj.name for obj in target_meshes(context)]
        if context.mode != 'OBJECT':
            # Edit-mode meshes hold their data in BMesh; leaving edit mode writes it back first.
            bpy.ops.object.mode_set(mode='OBJECT')
        try:
            written = compute_tangents(names, self.uv_map)
        except BumpLabError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        self.report({'INFO'}, f"Tangents for {written.meshes} mesh(es), {written.corners} corners")
        return {'FINISHED'}


classes = (BUMPLAB_OT_compute_tangents,)
