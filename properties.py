"""Per-scene settings: `scene.bumplab`, the values the sidebar shows and the operators start from."""

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, PointerProperty, StringProperty

from .choices import BACKEND_ITEMS, CONVENTION_ITEMS, DEPTH_ITEMS, FILTER_ITEMS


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


classes = (BumpLabSettings,)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    _register_classes()
    bpy.types.Scene.bumplab = PointerProperty(type=BumpLabSettings, name="BumpLab")


def unregister():
    del bpy.types.Scene.bumplab
    _unregister_classes()
