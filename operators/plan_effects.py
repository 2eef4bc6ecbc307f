"""`bumplab.plan_effects`: choose per object the cheapest technique under the pixel budget, and optionally set
it up. The choice goes into `scene.bumplab.plan` for the Plan panel."""

import bpy
from bpy.props import BoolProperty, FloatProperty

from ..planning.apply import apply_plan
from ..planning.scene import PlanError, frames, plan_scene, planned_objects
from ..progress import BlenderProgress
from ..shading.material_setup import SetupError


def params_text(params):
    """POM steps or a subdivision level in a few characters, for the panel and the terminal."""
    if "steps" in params:
        return f"{params['steps']} steps + {params.get('refine', 0)}"
    if "subdivision" in params:
        return f"level {params['subdivision']}"
    return ""


def store_plan(settings, entries):
    settings.plan.clear()
    for entry in entries:
        item = settings.plan.add()
        item.object_name = entry["object"]
        item.technique = entry["technique"]
        item.params = params_text(entry["params"])
        item.reason = entry["reason"]
        item.predicted_px = entry["predicted_error_px"]


def summary(counts):
    return (f"{counts['set_up']} set up, {counts['cleared']} cleared, {counts['unchanged']} unchanged; "
            f"{counts['bakes']} bake(s), tangents for {counts['tangents']} mesh(es)")


class BUMPLAB_OT_plan_effects(bpy.types.Operator):
    bl_idname = "bumplab.plan_effects"
    bl_label = "Plan Effects"
    bl_description = ("For every object with a BumpLab height material, choose the cheapest technique whose "
                      "predicted error over every camera and frame stays under the budget")
    bl_options = {'REGISTER', 'UNDO'}

    budget_px: FloatProperty(name="Budget", description="Largest error allowed in pixels; unset uses the "
                             "scene's Plan budget", default=0.5, min=0.01, subtype='PIXEL')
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
        return True

    def execute(self, context):
        scene = context.scene
        settings = scene.bumplab
        budget = self.budget_px if self.properties.is_property_set("budget_px") else settings.plan_budget
        try:
            total = len(frames(scene, planned_objects(scene)))
            with BlenderProgress(context.window_manager, total) as progress:
                entries = plan_scene(scene, budget, progress)
            counts = apply_plan(scene, entries) if self.apply else None
        except (PlanError, SetupError) as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        store_plan(settings, entries)
        for warning in (counts or {}).get("warnings", ()):
            self.report({'WARNING'}, warning)
        chosen = ", ".join(f"{e['object']}: {e['technique']}" for e in entries) or "no object to plan"
        self.report({'INFO'}, chosen + (f" ({summary(counts)})" if counts else ""))
        return {'FINISHED'}


classes = (BUMPLAB_OT_plan_effects,)
