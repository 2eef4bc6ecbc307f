"""`bumplab.plan_effects`: choose per object the cheapest technique under the pixel budget, and optionally set
it up. The choice goes into `scene.bumplab.plan` for the Plan panel."""

import bpy
from bpy.props import BoolProperty

from ..errors import BumpLabError
from ..planning.apply import apply_plan
from ..planning.results import store_plan, summary
from ..planning.scene import frames, plan_scene, planned_objects
from ..progress import BlenderProgress
from ..props import check, option


class BUMPLAB_OT_plan_effects(bpy.types.Operator):
    bl_idname = "bumplab.plan_effects"
    bl_label = "Plan Effects"
    bl_description = ("For every object with a BumpLab height material, choose the cheapest technique whose "
                      "predicted error over every camera and frame stays under the budget")
    bl_options = {'REGISTER', 'UNDO'}

    budget_px: option("plan_budget")
    apply: BoolProperty(name="Set Up", description="Set the chosen techniques up (only what changed)",
                        default=False)

    @classmethod
    def poll(cls, context):
        settings = getattr(context.scene, "bumplab", None)
        if settings is None:
            cls.poll_message_set("BumpLab's scene settings are not registered")
            return False
        if settings.height_image is None:
            cls.poll_message_set("Pick a height image in the BumpLab panel")
            return False
        if context.mode != 'OBJECT':
            cls.poll_message_set("Switch to Object Mode to plan (mesh data is not up to date in Edit Mode)")
            return False
        return True

    def execute(self, context):
        scene = context.scene
        settings = scene.bumplab
        budget = self.budget_px if self.properties.is_property_set("budget_px") else settings.plan_budget
        try:
            check("plan_budget", budget, "budget_px")
            check("height_scale", settings.height_scale)
            total = len(frames(scene, planned_objects(scene)))
            with BlenderProgress(context.window_manager, total) as progress:
                entries = plan_scene(scene, budget, progress)
            counts = apply_plan(scene, entries) if self.apply else None
        except BumpLabError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        store_plan(settings, entries)
        for warning in (counts or {}).get("warnings", ()):
            self.report({'WARNING'}, warning)
        chosen = ", ".join(f"{e['object']}: {e['technique']}" for e in entries) or "no object to plan"
        self.report({'INFO'}, chosen + (f" ({summary(counts)})" if counts else ""))
        return {'FINISHED'}


classes = (BUMPLAB_OT_plan_effects,)
