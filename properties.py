"""Per-scene settings: `scene.bumplab`, the values the sidebar shows and the operators start from."""

import bpy
from bpy.props import BoolProperty, CollectionProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty
from bpy.props import StringProperty

from .choices import BACKEND_ITEMS, CONVENTION_ITEMS, DEPTH_ITEMS, FILTER_ITEMS
from .choices import DISPLACEMENT_MODE_ITEMS, TECHNIQUE_ITEMS


class BumpLabPlanEntry(bpy.types.PropertyGroup):
    """One object of the last plan (`bumplab.plan_effects`), for the Plan panel."""
    object_name: StringProperty(name="Object", description="The planned object")
    technique: StringProperty(name="Technique", description="The cheapest technique within the budget, or NONE")
    params: StringProperty(name="Parameters", description="The technique's parameters (POM steps, subdivision)")
    reason: StringProperty(name="Reason", description="Why this technique, in one sentence")
    predicted_px: FloatProperty(name="Predicted Error", description="Predicted error in pixels", subtype='PIXEL')


class BumpLabSettings(bpy.types.PropertyGroup):
    height_image: PointerProperty(
        name="Height Image",
        description="Height map that drives every technique (values in 0..1, times Height Scale in metres)",
        type=bpy.types.Image,
    )
    height_scale: FloatProperty(
        name="Height Scale",
        description="World height of a height value of 1, in metres; the same for bump, normal, parallax and displacement",
        default=0.02, min=0.0, soft_max=1.0, unit='LENGTH', precision=4,
    )
    uv_map: StringProperty(
        name="UV Map",
        description="UV map for tangents and texel size; empty uses the mesh's active render UV map",
        default="",
    )
    filter: EnumProperty(
        name="Filter",
        description="Derivative filter used to turn height into normals",
        items=FILTER_ITEMS,
        default='SOBEL',
    )
    convention: EnumProperty(
        name="Convention",
        description="Normal map green-channel convention",
        items=CONVENTION_ITEMS,
        default='OPENGL',
    )
    depth: EnumProperty(
        name="Depth",
        description="Bit depth and format of written normal maps",
        items=DEPTH_ITEMS,
        default='16',
    )
    wrap: BoolProperty(
        name="Tiling",
        description="Treat the height map as tiling; off clamps derivatives at the border",
        default=True,
    )
    backend: EnumProperty(
        name="Backend",
        description="How normal maps are baked",
        items=BACKEND_ITEMS,
        default='NUMPY',
    )
    output_dir: StringProperty(
        name="Output Folder",
        description="Where baked maps go; empty uses the add-on preference",
        subtype='DIR_PATH',
        default="",
    )
    technique: EnumProperty(
        name="Technique",
        description="How the height map reaches the surface",
        items=TECHNIQUE_ITEMS,
        default='BUMP',
    )
    steps: IntProperty(
        name="Steps",
        description="Parallax occlusion: linear ray-march steps (all are taken; shaders cannot stop early)",
        default=32, min=1, max=256,
    )
    refine: IntProperty(
        name="Refinements",
        description="Parallax occlusion: binary-search steps after the linear march",
        default=5, min=0, max=16,
    )
    subdivision: IntProperty(
        name="Subdivision",
        description="Displacement: Simple subdivision levels; 0 picks the level from the height map's texel size",
        default=0, min=0, max=8,
    )
    displacement_mode: EnumProperty(
        name="Displacement",
        description="Where true displacement happens",
        items=DISPLACEMENT_MODE_ITEMS,
        default='MODIFIER',
    )
    midlevel: FloatProperty(
        name="Midlevel",
        description="Displacement: the height value that stays on the surface",
        default=0.0, soft_min=0.0, soft_max=1.0,
    )
    plan_budget: FloatProperty(
        name="Budget",
        description="Plan: the largest error allowed, in pixels of parallax shift or silhouette displacement",
        default=0.5, min=0.01, soft_max=4.0, subtype='PIXEL',
    )
    plan: CollectionProperty(type=BumpLabPlanEntry, name="Plan",
                             description="Per object, the technique the last plan chose and why")


classes = (BumpLabPlanEntry, BumpLabSettings)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    _register_classes()
    bpy.types.Scene.bumplab = PointerProperty(type=BumpLabSettings, name="BumpLab")


def unregister():
    del bpy.types.Scene.bumplab
    _unregister_classes()
