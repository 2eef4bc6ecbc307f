"""Per-scene settings: `scene.bumplab`, the values the sidebar shows and the operators start from.

Every shared option is declared once in `props.py`; only the datablock pointers (the height image, the normal
map to convert, the shadow's Sun lamp) and the last plan are the scene's own.
"""

import bpy
from bpy.props import CollectionProperty, FloatProperty, PointerProperty, StringProperty

from .props import option


class BumpLabPlanEntry(bpy.types.PropertyGroup):
    """One object of the last plan (`bumplab.plan_effects`), for the Plan panel."""
    object_name: StringProperty(name="Object", description="The planned object")
    technique: StringProperty(name="Technique", description="The cheapest technique within the budget, or NONE")
    params: StringProperty(name="Parameters", description="The technique's parameters (POM steps, subdivision)")
    reason: StringProperty(name="Reason", description="Why this technique, in one sentence")
    predicted_px: FloatProperty(name="Predicted Error", description="Predicted error in pixels", subtype='PIXEL')


def _is_sun(_settings, obj):
    return obj.type == 'LIGHT' and obj.data.type == 'SUN'


class BumpLabSettings(bpy.types.PropertyGroup):
    height_image: PointerProperty(
        name="Height Image",
        description="Height map that drives every technique (values in 0..1, times Height Scale in metres)",
        type=bpy.types.Image,
    )
    height_scale: option("height_scale")
    uv_map: option("uv_map")
    filter: option("filter")
    convention: option("convention")
    depth: option("depth")
    wrap: option("wrap")
    backend: option("backend")
    output_dir: option("output_dir")
    technique: option("technique")
    steps: option("steps")
    refine: option("refine")
    subdivision: option("subdivision")
    displacement_mode: option("displacement_mode")
    midlevel: option("midlevel")
    plan_budget: option("plan_budget")
    plan: CollectionProperty(type=BumpLabPlanEntry, name="Plan",
                             description="Per object, the technique the last plan chose and why")
    space: option("space")
    shadow_light: PointerProperty(
        name="Shadow Light", type=bpy.types.Object, poll=_is_sun,
        description="Parallax occlusion: the Sun lamp the relief shadows itself from (it follows the lamp as it "
                    "turns); empty: no self-shadowing")
    shadow_steps: option("shadow_steps")
    shadow_softness: option("shadow_softness")
    normal_map_image: PointerProperty(
        name="Normal Map", type=bpy.types.Image,
        description="The normal map to convert between tangent and object space (read as n * 0.5 + 0.5)")
    convert_to: option("convert_to")
    padding: option("padding")


classes = (BumpLabPlanEntry, BumpLabSettings)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    _register_classes()
    bpy.types.Scene.bumplab = PointerProperty(type=BumpLabSettings, name="BumpLab")


def unregister():
    del bpy.types.Scene.bumplab
    _unregister_classes()
