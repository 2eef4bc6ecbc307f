"""`bumplab.compare`: every technique on the active mesh against a true-displacement reference (quick sweep),
through `comparison.runner.compare`."""

import os

import bpy
from bpy.props import BoolProperty

from ..comparison.runner import compare
from ..errors import BumpLabError
from ..preferences import output_folder
from ..props import check, option


class BUMPLAB_OT_compare(bpy.types.Operator):
    bl_idname = "bumplab.compare"
    bl_label = "Compare Techniques"
    bl_description = ("Render the active mesh with every technique and measure each against true displacement "
                      "from every camera; writes report.md, a contact sheet and an accuracy-against-time plot")
    bl_options = {'REGISTER', 'UNDO'}

    full: BoolProperty(name="Full Sweep", description="Every normal-map size and filter, POM 4-64 steps, every "
                       "subdivision level (slow); off runs the quick sweep", default=False)
    samples: option("samples")
    resolution: option("resolution")

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        if obj is None or obj.type != 'MESH':
            cls.poll_message_set("Make a mesh object active")
            return False
        if context.scene.bumplab.height_image is None:
            cls.poll_message_set("Pick a height image in the BumpLab panel")
            return False
        if not any(o.type == 'CAMERA' for o in context.scene.objects):
            cls.poll_message_set("The scene needs a camera to compare from")
            return False
        if context.mode != 'OBJECT':
            cls.poll_message_set("Switch to Object Mode to compare (mesh data is not up to date in Edit Mode)")
            return False
        return True

    def execute(self, context):
        scene, settings = context.scene, context.scene.bumplab
        render = scene.render
        height = max(16, round(self.resolution * render.resolution_y / max(render.resolution_x, 1)))
        window_manager = context.window_manager
        window_manager.progress_begin(0, 1)
        try:
            check("samples", self.samples)
            check("resolution", self.resolution)
            check("height_scale", settings.height_scale)
            compared = compare(scene, context.active_object, settings.height_image, settings.height_scale,
                               os.path.join(output_folder(context), "compare"), samples=self.samples,
                               resolution=(self.resolution, height), full=self.full, log=lambda *a: None,
                               progress=lambda done, total: window_manager.progress_update(done / total))
        except BumpLabError as error:
            self.report({'ERROR'}, f"Comparison failed: {error}")
            return {'CANCELLED'}
        finally:
            window_manager.progress_end()
        self.report({'INFO'}, f"Rendered {compared.rendered} view(s); report: {compared.report_md}")
        return {'FINISHED'}


classes = (BUMPLAB_OT_compare,)
