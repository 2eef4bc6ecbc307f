"""Operator: bake a tangent-space normal map from a height map (numpy filters or Cycles).

Height from an image datablock (``height_image``, by name) or a file (``height_path``);
texel size given explicitly or measured on the active object's UV layout
(`bake.texel_density`); the result is written atomically to the output folder (with the
bake parameters in its metadata) and loaded as the image datablock ``<height>_normal``
(Non-Color; the same datablock is reused on every re-run). Every option the caller does
not set comes from the scene settings ``scene.bumplab`` when they exist, so the sidebar
button and ``bpy.ops.bumplab.bake_normal_map(height_image="...", filter='SOBEL',
scale=0.02)`` from Python both work.
"""

import json
import os
import time

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty, StringProperty

from ..choices import BACKEND_ITEMS, CONVENTION_ITEMS, DEPTH_ITEMS, FILTER_ITEMS
from ..preferences import output_folder

PARAMS_KEY = "bumplab_params"
# Operator property -> scene.bumplab property it defaults to (skipped when the scene lacks it).
SCENE_DEFAULTS = {
    "channel": "height_channel",
    "texel_size": "texel_size",
    "filter": "filter",
    "scale": "height_scale",
    "convention": "convention",
    "depth": "depth",
    "wrap": "wrap",
    "backend": "backend",
    "output_dir": "output_dir",
    "uv_map": "uv_map",
}


class BakeError(Exception):
    """A reason to cancel, already phrased for the user."""


def _image_height(image, channel=""):
    """(H, W) float32 height of an image datablock, row 0 at the top (bake/ convention)."""
    from ..bake.images import LUMA_WEIGHTS

    if not image.has_data:
        _load(image)
    width, height = image.size
    if width == 0 or height == 0 or not image.has_data:
        raise BakeError(f"height image '{image.name}' has no pixels (is its file missing?)")
    channels = image.channels
    pixels = np.empty(width * height * channels, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    pixels = pixels.reshape(height, width, channels)[::-1]  # Blender rows go bottom-up
    if channel:
        index = "RGBA".find(channel.upper()) if len(channel) == 1 else -1
        if not 0 <= index < channels:
            raise BakeError(f"height image '{image.name}' has no channel '{channel}' "
                            f"(it has {'RGBA'[:channels]})")
        return np.ascontiguousarray(pixels[..., index])
    if channels >= 3:
        r, g, b = LUMA_WEIGHTS
        return np.ascontiguousarray(pixels[..., 0] * r + pixels[..., 1] * g + pixels[..., 2] * b)
    return np.ascontiguousarray(pixels[..., 0])


def _load(image):
    # Images from files load lazily; headless nothing has drawn them yet.
    try:
        image.reload()
    except RuntimeError:
        pass

def _texel_size(context, explicit, uv_map, resolution):
    """(texel size, warning or None) from the explicit value or the active object's UVs."""
    width, height = resolution
    if explicit[0] > 0 and explicit[1] > 0:
        return (float(explicit[0]), float(explicit[1])), None
    obj = context.active_object
    if obj is None or obj.type != 'MESH' or not obj.data.uv_layers:
        return (1.0 / width, 1.0 / height), (
            "no active UV-mapped mesh to measure the texel size on: assuming the map covers 1 m x 1 m")
    from .setup_material import SetupError, resolve_uv_map, texel_density

    try:
        density = texel_density(obj, resolve_uv_map(obj.data, uv_map), (width, height))
    except SetupError as exc:
        raise BakeError(str(exc)) from None
    return density.texel_size, density.warning


def _result_image(name, path, normals, from_file):
    """The datablock `name` holding n * 0.5 + 0.5 (what the Normal Map node expects), Non-Color.

    8/16-bit files store exactly that, so the datablock loads the file. EXR files hold raw
    normals (by contract), so then the datablock is a float image with the encoded pixels,
    packed into the blend. An existing datablock of the other kind is replaced and its users
    remapped, so materials that use it keep working.
    """
    image = bpy.data.images.get(name)
    rows, cols = normals.shape[:2]
    # Packing turns a float datablock into source 'FILE' too; only an unpacked one reads the file.
    if image is not None and (image.source == 'FILE' and image.packed_file is None) != from_file:
        old, image = image, None
    else:
        old = None
    if from_file:
        if image is None:
            image = bpy.data.images.load(path, check_existing=False)
        else:
            image.filepath = path
        image.colorspace_settings.is_data = True
        image.reload()
    else:
        if image is None:
            image = bpy.data.images.new(name, cols, rows, alpha=False, float_buffer=True, is_data=True)
        elif tuple(image.size) != (cols, rows):
            image.scale(cols, rows)
        image.colorspace_settings.is_data = True  # before the pixels: 5.x regenerates them on this change
        rgba = np.ones((rows, cols, 4), dtype=np.float32)
        rgba[..., :3] = normals[::-1] * 0.5 + 0.5  # Blender rows go bottom-up
        image.pixels.foreach_set(rgba.ravel())
        image.update()
        image.pack()
    if old is not None:
        old.user_remap(image)
        bpy.data.images.remove(old)
    image.name = name
    image["bumplab_file"] = path
    return image


class BUMPLAB_OT_bake_normal_map(bpy.types.Operator):
    bl_idname = "bumplab.bake_normal_map"
    bl_label = "Bake Normal Map"
    bl_description = ("Bake a tangent-space normal map from the height map at the active object's texel size, "
                      "save it to the output folder and load it as '<height>_normal'")
    bl_options = {'REGISTER', 'UNDO'}

    height_image: StringProperty(
        name="Height Image",
        description="Name of the image datablock holding the height; empty uses the scene's BumpLab height image",
        default="",
    )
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
    filter: EnumProperty(
        name="Filter", description="Derivative filter used to turn height into normals",
        items=FILTER_ITEMS, default='SOBEL',
    )
    scale: FloatProperty(
        name="Height Scale",
        description="World height of a height value of 1, in metres",
        default=0.02, min=0.0, soft_max=1.0, unit='LENGTH', precision=4,
    )
    convention: EnumProperty(
        name="Convention", description="Normal map green-channel convention",
        items=CONVENTION_ITEMS, default='OPENGL',
    )
    depth: EnumProperty(
        name="Depth", description="Bit depth and format of the written normal map",
        items=DEPTH_ITEMS, default='16',
    )
    wrap: BoolProperty(
        name="Tiling", description="Treat the height map as tiling; off clamps derivatives at the border",
        default=True,
    )
    backend: EnumProperty(
        name="Backend", description="How the normal map is baked",
        items=BACKEND_ITEMS, default='NUMPY',
    )
    texel_size: FloatVectorProperty(
        name="Texel Size",
        description="World size of one texel along u and v in metres; 0 measures it on the active object's UVs",
        size=2, default=(0.0, 0.0), min=0.0, precision=6, unit='LENGTH',
    )
    uv_map: StringProperty(
        name="UV Map",
        description="UV map to measure the texel size on (and for Cycles); empty uses the active render UV map",
        default="",
    )
    output_dir: StringProperty(
        name="Output Folder",
        description="Folder for the baked map; empty uses the scene setting, then the add-on preference",
        default="", subtype='DIR_PATH',
    )

    @classmethod
    def poll(cls, context):
        if context.scene is None:
            cls.poll_message_set("Needs a scene")
            return False
        if context.mode != 'OBJECT':
            cls.poll_message_set("Switch to Object Mode to bake (mesh data is not up to date in Edit Mode)")
            return False
        return True

    def _apply_scene_defaults(self, context):
        settings = getattr(context.scene, "bumplab", None)
        if settings is None:
            return
        for name, scene_name in SCENE_DEFAULTS.items():
            if not self.properties.is_property_set(name) and hasattr(settings, scene_name):
                setattr(self, name, getattr(settings, scene_name))
        if not self.height_image and not self.height_path and settings.height_image is not None:
            self.height_image = settings.height_image.name

    def _height(self):
        """(height array, base name for the result)."""
        from ..bake.images import ImageError, read_height

        if self.height_path:
            path = bpy.path.abspath(self.height_path)
            try:
                height = read_height(path, channel=self.channel or None)
            except ImageError as exc:
                raise BakeError(str(exc)) from None
            return height, os.path.splitext(os.path.basename(path))[0]
        if not self.height_image:
            raise BakeError("No height map: set a height image in the BumpLab panel, or height_image/height_path")
        image = bpy.data.images.get(self.height_image)
        if image is None:
            raise BakeError(f"No image named '{self.height_image}'")
        return _image_height(image, self.channel), os.path.splitext(image.name)[0]

    def execute(self, context):
        self._apply_scene_defaults(context)
        try:
            return self._bake(context)
        except BakeError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}

    def _bake(self, context):
        from ..bake.images import ImageError, write_normal_map
        from ..bake.normals import NormalMapError, height_to_normal
        from .cycles_bake import CyclesBakeError, bake_tangent_normals

        started = time.perf_counter()
        height, base = self._height()
        rows, cols = height.shape
        texel, warning = _texel_size(context, self.texel_size, self.uv_map, (cols, rows))
        if warning:
            self.report({'WARNING'}, warning)
        filter_name = self.filter.lower()
        if self.backend == 'CYCLES' and (context.active_object is None or context.active_object.type != 'MESH'):
            raise BakeError("The Cycles backend bakes on the active object: select a UV-mapped mesh")
        try:
            if self.backend == 'CYCLES':
                normals = bake_tangent_normals(context.active_object, height, self.scale, wrap=self.wrap,
                                               convention=self.convention, uv_map=self.uv_map or None,
                                               context=context)
            else:
                normals = height_to_normal(height, texel_size=texel, scale=self.scale, filter=filter_name,
                                           wrap=self.wrap, convention=self.convention)
        except (NormalMapError, CyclesBakeError) as exc:
            raise BakeError(f"Cannot bake '{base}': {exc}") from None

        depth = self.depth.lower()
        extension = ".exr" if depth in ("half", "float") else ".png"
        folder = output_folder(context, self.output_dir)
        path = os.path.join(folder, f"{base}_normal{extension}")
        params = {
            "source": self.height_path or self.height_image, "channel": self.channel or "luminance",
            "backend": self.backend, "filter": filter_name if self.backend == 'NUMPY' else "cycles-bump",
            "scale": self.scale, "texel_size": list(texel), "convention": self.convention, "wrap": self.wrap,
            "encoding": "raw" if extension == ".exr" else "n*0.5+0.5",
        }
        try:
            os.makedirs(folder, exist_ok=True)
            write_normal_map(path, normals, depth=depth, metadata=params)
        except (OSError, ImageError) as exc:
            raise BakeError(f"Cannot save the normal map: {exc}") from None
        image = _result_image(f"{base}_normal", path, normals, from_file=extension == ".png")
        image[PARAMS_KEY] = json.dumps(params, sort_keys=True)
        seconds = time.perf_counter() - started
        self.report({'INFO'}, f"Baked '{image.name}' ({cols}x{rows}, {params['filter']}, "
                              f"texel {texel[0]:.4g} x {texel[1]:.4g} m) to {path} in {seconds:.2f} s")
        return {'FINISHED'}


classes = (BUMPLAB_OT_bake_normal_map,)
