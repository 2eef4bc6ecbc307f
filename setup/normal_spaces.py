"""Normal maps converted between tangent and object space on a mesh: the service behind
`bumplab.convert_normal_map`, `bumplab convert` and the object-space NORMAL setup.

The conversion (`bake.spaces.tangent_to_object` / `object_to_tangent`) uses the frames Cycles' Normal Map node
decodes with on this Blender (`blender.texel_frames`), so a tangent-space map and its object-space twin render
alike, and converting there and back gives the map again. Texels outside every UV island are (0, 0, 1), except
`padding` texels dilated from the islands (for mipmaps and filtering across seams).

Never overwrites its source: a converted datablock is a new one (`<source>_object`, `<source>_tangent`; a
datablock of that name that this service did not make from this source is left alone and Blender numbers the
new one), packed into the blend file; a file is written atomically, and refused when it is the source's own file
or the blend file (compared by identity, `os.path.samefile`, so links and other spellings are caught too).
"""

import json
import os
import time
from dataclasses import dataclass, field

import numpy as np

from ..blender.images import new_data_image, read_pixels, write_normals
from ..blender.mesh import resolve_uv_map
from ..blender.texel_frames import cycles_texel_frames, frames_key
from ..errors import BumpLabError, SetupError
from ..shading.nodes import MARK, PREFIX
from .normal_maps import BAKE_KEY

SPACES = ("OBJECT", "TANGENT")
ENCODINGS = ("AUTO", "COLOUR", "RAW")
CONVERTED_KEY = "bumplab_converted"  # on a converted datablock: what it was made from (JSON)
DEFAULT_PADDING = 16  # texels, as Blender's bake margin


@dataclass
class Converted:
    image: object  # the new datablock, or None (files)
    path: str  # the file written, or ""
    size: tuple  # (width, height)
    inside: float  # share of the texels inside UV islands
    seconds: float
    record: dict  # what was converted how (also in the datablock or the file's metadata)
    warnings: list = field(default_factory=list)


def check_options(to, padding, convention):
    if to not in SPACES:
        raise SetupError(f"convert to OBJECT or TANGENT, not {to!r}")
    if int(padding) != padding or not 0 <= padding <= 4096:
        raise SetupError(f"padding must be a whole number of texels from 0 to 4096, got {padding}")
    if str(convention).upper() not in ("OPENGL", "DIRECTX"):
        raise SetupError(f"convention must be OPENGL or DIRECTX, got {convention!r}")


def convert_normals(obj, normals, to, *, uv_map="", padding=DEFAULT_PADDING, convention="OPENGL",
                    use_modifiers=True):
    """(unit vectors (H, W, 3) in `to` space, record) from decoded vectors (H, W, 3) in the other space, row 0
    the top, on `obj`'s UV map `uv_map` (empty: the active render one). `convention` is the tangent-space side's
    (the input's for OBJECT, the output's for TANGENT)."""
    from ..bake.spaces import object_to_tangent, tangent_to_object

    check_options(to, padding, convention)
    normals = np.asarray(normals, dtype=np.float32)
    if normals.ndim != 3 or normals.shape[2] < 3:
        raise SetupError(f"a normal map needs three channels, got shape {normals.shape}")
    if not np.isfinite(normals).all():
        raise SetupError("the normal map has NaN or infinite pixels")
    uv_map = resolve_uv_map(obj.data, uv_map)
    frames, key = cycles_texel_frames(obj, uv_map, normals.shape[:2], use_modifiers)
    convert = tangent_to_object if to == 'OBJECT' else object_to_tangent
    try:
        converted = convert(normals[..., :3], frames, padding=int(padding), convention=str(convention).upper())
    except BumpLabError as error:
        raise SetupError(f"object '{obj.name}': {error}") from None
    record = {"to": to, "object": obj.name, "uv_map": uv_map, "padding": int(padding),
              "convention": str(convention).upper(), "modifiers": bool(use_modifiers), "frames": key,
              "inside": float(frames.inside.mean())}
    return converted, record


# -- datablocks ---------------------------------------------------------------------------------------------------

def _image_path(image):
    import bpy

    return bpy.path.abspath(image.filepath) if image.filepath else ""


def _same_file(a, b):
    try:
        return bool(a) and bool(b) and os.path.exists(a) and os.path.exists(b) and os.path.samefile(a, b)
    except OSError:
        return False


def _made_from(image, source, to):
    try:
        record = json.loads(image.get(CONVERTED_KEY, "{}"))
    except (TypeError, ValueError):
        return False
    return record.get("source") == source.name and record.get("to") == to


def _target_image(name, source, to, size):
    """The datablock to write: the one this service made from `source` into `to` under `name` (or Blender's
    numbered `name.001`, when the artist has an image called `name`), else a new one."""
    import bpy

    for image in bpy.data.images:
        base, dot, number = image.name.rpartition(".")
        if (image.name == name or (dot and base == name and number.isdigit())) and image != source \
                and _made_from(image, source, to) and tuple(image.size) == size and image.library is None:
            return image
    return new_data_image(name, *size)


def convert_image(obj, image, to, *, uv_map="", padding=DEFAULT_PADDING, convention="OPENGL", use_modifiers=True,
                  filepath="", depth="16", name=None):
    """Convert the image datablock `image` (n * 0.5 + 0.5, what the Normal Map node reads) on `obj` into a new
    datablock `name` (default `<image>_<to>`) and, with `filepath`, a file; returns Converted. The source is
    never written. Raises a BumpLabError and leaves everything as it was."""
    started = time.perf_counter()
    warnings = []
    if not image.is_float and not image.colorspace_settings.is_data:
        warnings.append(f"image '{image.name}' is not Non-Color: read as stored (set it to Non-Color for the "
                        "Normal Map node to read it as this conversion did)")
    pixels = read_pixels(image)
    normals, record = convert_normals(obj, pixels[..., :3] * 2.0 - 1.0 if pixels.shape[2] >= 3 else pixels, to,
                                      uv_map=uv_map, padding=padding, convention=convention,
                                      use_modifiers=use_modifiers)
    record["source"] = image.name
    path = ""
    if filepath:
        import bpy

        path = bpy.path.abspath(filepath)
        for other, what in ((_image_path(image), f"the file of image '{image.name}'"),
                            (bpy.data.filepath, "the blend file")):
            if _same_file(path, other):
                raise SetupError(f"{filepath}: is {what}; choose another file (a conversion never overwrites "
                                 "its source)")
        write_converted_file(path, normals, record, depth)
    stem = os.path.splitext(image.name)[0]
    target = _target_image(name or f"{stem}_{to.lower()}", image, to, tuple(image.size))
    write_normals(target, normals)
    target.pack()  # a generated image is not saved with the file; packed, it is
    target[CONVERTED_KEY] = json.dumps(record, sort_keys=True)
    return Converted(target, path, tuple(image.size), record["inside"], time.perf_counter() - started, record,
                     warnings)


# -- files ------------------------------------------------------------------------------------------------------

def _file_depth(path, depth):
    """The depth to write `path` with: EXR holds raw vectors (half or float), other formats n * 0.5 + 0.5."""
    extension = os.path.splitext(path)[1].lower()
    depth = str(depth or "").lower()
    if extension == ".exr":
        if depth in ("", "float", "half"):
            return depth or "float"
    elif extension in (".png", ".tif", ".tiff"):
        if depth in ("", "8", "16"):
            return depth or "16"
    else:
        raise SetupError(f"{path}: write a .png, .tif or .exr normal map")
    raise SetupError(f"{path}: depth {depth} does not fit a {extension} file (EXR: half or float; PNG, TIFF: 8 "
                     "or 16)")


def write_converted_file(path, normals, record, depth=None):
    """Write unit vectors atomically, with `record` in the file's metadata."""
    from ..bake.images import ImageError, write_normal_map

    depth = _file_depth(path, depth)
    metadata = {**record, "encoding": "raw" if depth in ("half", "float") else "n*0.5+0.5"}
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise SetupError(f"{path}: no folder {folder}")
    try:
        write_normal_map(path, normals, depth=depth, metadata=metadata)
    except (OSError, ImageError) as error:
        raise SetupError(f"cannot write the converted map: {error}") from None


def decode_file(path, encoding="AUTO"):
    """(decoded vectors (H, W, 3), the encoding used) of a normal-map file: COLOUR is n * 0.5 + 0.5 (8/16-bit files,
    Blender's bakes), RAW the vectors themselves (BumpLab's EXR). AUTO: the file's BumpLab metadata, else RAW when
    a value is negative (colour never is), else COLOUR."""
    from ..bake.images import ImageError, read_image, read_metadata

    encoding = str(encoding).upper()
    if encoding not in ENCODINGS:
        raise SetupError(f"encoding must be one of {', '.join(ENCODINGS)}, got {encoding!r}")
    try:
        pixels = read_image(path)
        stored = read_metadata(path).get("encoding")
    except ImageError as error:
        raise SetupError(str(error)) from None
    if pixels.shape[2] < 3:
        raise SetupError(f"{path}: a normal map needs three channels, the file has {pixels.shape[2]}")
    pixels = pixels[..., :3]
    if encoding == "AUTO":
        encoding = {"raw": "RAW", "n*0.5+0.5": "COLOUR"}.get(stored) or ("RAW" if pixels.min() < 0.0 else "COLOUR")
    return (pixels if encoding == "RAW" else pixels * 2.0 - 1.0), encoding


def convert_file(obj, source, target, to, *, uv_map="", padding=DEFAULT_PADDING, convention="OPENGL",
                 use_modifiers=True, depth=None, encoding="AUTO", blend_path=""):
    """Convert the normal-map file `source` on `obj` into the file `target` (atomically); returns Converted. Refused
    (SetupError, nothing written) when `target` is `source` or the blend file, by identity."""
    started = time.perf_counter()
    for other, what in ((source, "the input map"), (blend_path, "the blend file")):
        if _same_file(target, other):
            raise SetupError(f"{target}: is {what}; choose another output (a conversion never overwrites its "
                             "input)")
    _file_depth(target, depth)  # before the work: a wrong extension or depth is known now
    normals, used = decode_file(source, encoding)
    converted, record = convert_normals(obj, normals, to, uv_map=uv_map, padding=padding, convention=convention,
                                        use_modifiers=use_modifiers)
    record.update(source=os.path.basename(source), source_encoding=used)
    write_converted_file(target, converted, record, depth)
    rows, cols = converted.shape[:2]
    return Converted(None, os.path.abspath(target), (cols, rows), record["inside"], time.perf_counter() - started,
                     record)


# -- the object-space NORMAL setup ------------------------------------------------------------------------------

def object_space_image(obj, material, tangent_image, uv_map):
    """(image, converted): the object-space twin of a setup's baked tangent-space map on `obj`, converted again
    only when the map or the mesh changed (its record holds both)."""
    import bpy

    key = {"from": tangent_image.name, "bake": tangent_image.get(BAKE_KEY, ""),
           "frames": frames_key(obj, uv_map), "size": list(tangent_image.size)}
    name = f"{PREFIX}normal {material.name} object"
    image = bpy.data.images.get(name)
    if image is not None and image.get(CONVERTED_KEY + "_key") == json.dumps(key, sort_keys=True):
        return image, False
    if image is not None:
        bpy.data.images.remove(image)
    converted = convert_image(obj, tangent_image, 'OBJECT', uv_map=uv_map, name=name)
    converted.image[MARK] = 1
    converted.image[CONVERTED_KEY + "_key"] = json.dumps(key, sort_keys=True)
    return converted.image, True
