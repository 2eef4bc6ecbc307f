"""Normal maps from the height: the per-material map a setup reads, and the *Bake Normal Map* file.

`material_normal_image` bakes the tangent-space map a NORMAL, PARALLAX or POM setup reads, at the object's
texel size, into the packed datablock `bumplab_normal <material>`; it bakes again only when its record
(`bumplab_bake`: height content, scale, texel size, filter, wrap) changed. `bake_normal_map` is the service
behind `bumplab.bake_normal_map`: a height from a datablock or a file, baked with BumpLab's filters or Cycles,
written atomically to a file with the parameters in its metadata and loaded as the datablock
`<height>_normal`.
"""

import json
import os
import time
import zlib
from dataclasses import dataclass, field

import bpy

from ..blender.images import image_height, new_data_image, write_normals
from ..blender.mesh import resolve_uv_map
from ..blender.texel_density import texel_density
from ..errors import BakeError, BumpLabError, SetupError
from ..shading.nodes import MARK, PREFIX

BAKE_KEY = "bumplab_bake"  # on a setup's normal image: what it was baked from (JSON)
PARAMS_KEY = "bumplab_params"  # on a Bake Normal Map result: the parameters written into the file (JSON)


# -- the map a setup reads ---------------------------------------------------------------------------------------

def material_normal_image(obj, material, image, scale, uv_map, filter_name, wrap):
    """(image, baked): the tangent-space normal map of `image` at this object's texel size, baked again only
    when stale (`baked` says whether it was).

    One map per material: materials on objects of different texel density need different maps."""
    from ..bake.normals import height_to_normal

    width, height = image.size
    texel_size = texel_density(obj, uv_map, (width, height)).texel_size
    heights = image_height(image)
    params = {"height": image.name, "crc": zlib.crc32(heights.tobytes()), "scale": float(scale),
              "texel_size": [round(t, 12) for t in texel_size], "filter": filter_name.lower(), "wrap": bool(wrap)}
    name = f"{PREFIX}normal {material.name}"
    normal_image = bpy.data.images.get(name)
    if normal_image is not None and normal_image.get(BAKE_KEY) == json.dumps(params, sort_keys=True) \
            and tuple(normal_image.size) == (width, height):
        return normal_image, False
    normals = height_to_normal(heights, texel_size=texel_size, scale=scale, filter=filter_name.lower(), wrap=wrap,
                               convention='OPENGL')
    if normal_image is None or tuple(normal_image.size) != (width, height):
        if normal_image is not None:
            bpy.data.images.remove(normal_image)
        normal_image = new_data_image(name, width, height)
        normal_image[MARK] = 1
    write_normals(normal_image, normals)
    normal_image.pack()  # a generated image is not saved with the file; packed, it is (as EXR)
    normal_image[BAKE_KEY] = json.dumps(params, sort_keys=True)
    return normal_image, True


# -- Bake Normal Map ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class BakeOptions:
    """The options of one bake, as `bumplab.bake_normal_map` has them (enum ids in upper case)."""
    height_scale: float = 0.02
    filter: str = 'SOBEL'
    convention: str = 'OPENGL'
    depth: str = '16'
    wrap: bool = True
    backend: str = 'NUMPY'
    channel: str = ""
    texel_size: tuple = (0.0, 0.0)  # 0: measured on the object's UVs
    uv_map: str = ""


@dataclass
class BakedMap:
    image: object  # the datablock '<height>_normal'
    path: str
    size: tuple  # (width, height)
    texel_size: tuple
    params: dict  # what went into the file's metadata
    seconds: float
    warnings: list = field(default_factory=list)


def _height(height_image, height_path, channel):
    """(height array, base name for the result) from a file path or an image datablock name."""
    from ..bake.images import ImageError, read_height

    if height_path:
        path = bpy.path.abspath(height_path)
        try:
            height = read_height(path, channel=channel or None)
        except ImageError as exc:
            raise BakeError(str(exc)) from None
        return height, os.path.splitext(os.path.basename(path))[0]
    if not height_image:
        raise BakeError("No height map: set a height image in the BumpLab panel, or height_image/height_path")
    image = bpy.data.images.get(height_image)
    if image is None:
        raise BakeError(f"No image named '{height_image}'")
    return image_height(image, channel), os.path.splitext(image.name)[0]


def _texel_size(obj, explicit, uv_map, resolution):
    """(texel size, warning or None) from the explicit value or the object's UVs."""
    width, height = resolution
    if explicit[0] > 0 and explicit[1] > 0:
        return (float(explicit[0]), float(explicit[1])), None
    if obj is None or obj.type != 'MESH' or not obj.data.uv_layers:
        return (1.0 / width, 1.0 / height), (
            "no active UV-mapped mesh to measure the texel size on: assuming the map covers 1 m x 1 m")
    try:
        density = texel_density(obj, resolve_uv_map(obj.data, uv_map), (width, height))
    except SetupError as error:
        raise BakeError(f"object '{obj.name}': {error}") from None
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
            image = new_data_image(name, cols, rows)
        elif tuple(image.size) != (cols, rows):
            image.scale(cols, rows)
        write_normals(image, normals)
        image.pack()
    if old is not None:
        old.user_remap(image)
        bpy.data.images.remove(old)
    image.name = name
    image["bumplab_file"] = path
    return image


def bake_normal_map(context, folder, options, *, height_image="", height_path=""):
    """Bake `height_path` (a file) or the datablock named `height_image` into `folder` as
    `<height>_normal.png` (8/16-bit) or `.exr` (half/float), and load it as the datablock `<height>_normal`.

    The texel size is `options.texel_size`, else measured on the active object's UVs; the Cycles backend
    bakes on the active object. Returns a BakedMap; raises a BumpLabError (BakeError for what the bake itself
    refuses) and writes nothing then."""
    from ..bake.images import ImageError, write_normal_map
    from ..bake.normals import height_to_normal
    from ..blender.cycles_bake import bake_tangent_normals

    started = time.perf_counter()
    obj = context.active_object
    height, base = _height(height_image, height_path, options.channel)
    rows, cols = height.shape
    texel, warning = _texel_size(obj, options.texel_size, options.uv_map, (cols, rows))
    filter_name = options.filter.lower()
    if options.backend == 'CYCLES' and (obj is None or obj.type != 'MESH'):
        raise BakeError("The Cycles backend bakes on the active object: select a UV-mapped mesh")
    try:
        if options.backend == 'CYCLES':
            normals = bake_tangent_normals(obj, height, options.height_scale, wrap=options.wrap,
                                           convention=options.convention, uv_map=options.uv_map or None,
                                           context=context)
        else:
            normals = height_to_normal(height, texel_size=texel, scale=options.height_scale, filter=filter_name,
                                       wrap=options.wrap, convention=options.convention)
    except BumpLabError as exc:
        raise BakeError(f"Cannot bake '{base}': {exc}") from None

    depth = options.depth.lower()
    extension = ".exr" if depth in ("half", "float") else ".png"
    path = os.path.join(folder, f"{base}_normal{extension}")
    params = {
        "source": height_path or height_image, "channel": options.channel or "luminance",
        "backend": options.backend, "filter": filter_name if options.backend == 'NUMPY' else "cycles-bump",
        "scale": options.height_scale, "texel_size": list(texel), "convention": options.convention,
        "wrap": options.wrap, "encoding": "raw" if extension == ".exr" else "n*0.5+0.5",
    }
    try:
        os.makedirs(folder, exist_ok=True)
        write_normal_map(path, normals, depth=depth, metadata=params)
    except (OSError, ImageError) as exc:
        raise BakeError(f"Cannot save the normal map: {exc}") from None
    image = _result_image(f"{base}_normal", path, normals, from_file=extension == ".png")
    image[PARAMS_KEY] = json.dumps(params, sort_keys=True)
    return BakedMap(image, path, (cols, rows), tuple(texel), params, time.perf_counter() - started,
                    [warning] if warning else [])
