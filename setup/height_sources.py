"""The height images BumpLab's setups in the open blend file use, with the bake options each use implies.

`bumplab bake --blend FILE` turns these into batch items: each height image baked at the height scale its
setup uses and the texel size of the first object (by name) that shows it, so the map on disk matches what
*Set Up Material* would bake inside Blender.
"""

import json
import os
from dataclasses import dataclass, field

import bpy

from ..blender.mesh import object_scale, resolve_uv_map
from ..blender.texel_density import texel_density
from ..errors import ImageDataError, SetupError, SourceError
from ..shading.material_setup import has_setup
from ..shading.nodes import MARK, PREFIX, is_bumplab
from .modifiers import DISPLACE
from .normal_maps import BAKE_KEY
from .techniques import check_heights_finite


@dataclass
class HeightUse:
    image: object
    scale: float | None  # None: the setup does not say (the command line's scale applies)
    uv_map: str = ""
    wrap: bool = True
    objects: list = field(default_factory=list)
    users: list = field(default_factory=list)  # "material 'X'" / "modifier on 'Y'", for messages


def _trees(tree, seen=None):
    """`tree` and the BumpLab node groups inside it, each once."""
    seen = set() if seen is None else seen
    if tree is None or tree.name_full in seen:
        return
    seen.add(tree.name_full)
    yield tree
    for node in tree.nodes:
        group = getattr(node, "node_tree", None)
        if node.bl_idname == "ShaderNodeGroup" and group is not None and group.name.startswith(PREFIX):
            yield from _trees(group, seen)


def _is_baked_normal(image):
    return image.get(BAKE_KEY) is not None or bool(image.get(MARK))


def _record(image):
    try:
        return json.loads(image[BAKE_KEY])
    except (KeyError, TypeError, ValueError):
        return None


def _material_uses(material):
    """[(height image, scale or None, uv map, wrap)] of one material's BumpLab setup."""
    tree = material.node_tree
    uv_map = next((n.uv_map for n in tree.nodes if is_bumplab(n) and n.bl_idname == "ShaderNodeUVMap"), "")
    scales = [n.inputs["Distance"].default_value for n in tree.nodes
              if is_bumplab(n) and n.bl_idname == "ShaderNodeBump"]
    scales += [n.inputs["Scale"].default_value for n in tree.nodes
               if is_bumplab(n) and n.bl_idname == "ShaderNodeDisplacement"]
    uses = {}
    for sub in _trees(tree):
        for node in sub.nodes:
            image = getattr(node, "image", None)
            if node.bl_idname != "ShaderNodeTexImage" or image is None or not (is_bumplab(node) or sub is not tree):
                continue
            if _is_baked_normal(image):  # it names its height and the scale it was baked at
                record = _record(image)
                height = bpy.data.images.get(record.get("height", "")) if record else None
                if height is not None:
                    uses[height.name_full] = (height, float(record["scale"]), uv_map, bool(record.get("wrap", True)))
            elif image.name_full not in uses:
                uses[image.name_full] = (image, scales[0] if scales else None, uv_map, node.extension != 'EXTEND')
    return list(uses.values())


def height_uses():
    """Every height image of a BumpLab setup in the open file, one `HeightUse` per (image, scale, wrap)."""
    found = {}

    def add(image, scale, uv_map, wrap, obj, user):
        if scale is not None:
            scale = float(f"{scale:.7g}")  # Blender keeps floats in single precision: 0.05, not 0.0500000007
        key = (image.name_full, None if scale is None else round(scale, 9), wrap)
        use = found.setdefault(key, HeightUse(image, scale, uv_map, wrap))
        if obj is not None and obj not in use.objects:
            use.objects.append(obj)
        if user not in use.users:
            use.users.append(user)

    users_of = {}
    for obj in sorted(bpy.data.objects, key=lambda o: o.name):
        if obj.type != 'MESH':
            continue
        for slot in obj.material_slots:
            if slot.material is not None:
                users_of.setdefault(slot.material.name_full, []).append(obj)
        for modifier in obj.modifiers:
            texture = getattr(modifier, "texture", None)
            if modifier.name.startswith(DISPLACE) and texture is not None and getattr(texture, "image", None):
                scale = modifier.strength * object_scale(obj)  # the setup divided metres by the object's scale
                add(texture.image, scale, modifier.uv_layer, texture.extension == 'REPEAT', obj,
                    f"modifier '{modifier.name}' on '{obj.name}'")
    for material in sorted(bpy.data.materials, key=lambda m: m.name):
        if material.node_tree is None or not has_setup(material):
            continue
        objects = users_of.get(material.name_full, [])
        for image, scale, uv_map, wrap in _material_uses(material):
            for obj in objects or [None]:
                add(image, scale, uv_map, wrap, obj, f"material '{material.name}'")
    return sorted(found.values(), key=lambda use: (use.image.name, use.scale or 0.0))


def texel_size(use):
    """(sx, sy) in metres of one texel on the first object showing `use`, or None (no object, no UVs)."""
    for obj in use.objects:
        try:
            uv_map = resolve_uv_map(obj.data, use.uv_map if use.uv_map in obj.data.uv_layers else "")
            return tuple(texel_density(obj, uv_map, tuple(use.image.size)).texel_size)
        except SetupError:
            continue
    return None


def _check_packed_heights(image):
    """SourceError when the packed copy gives no finite heights as Blender reads it (it does not decode, or has
    NaN or infinite pixels): checked here, so the failure names the image and its users in the blend file
    rather than the scratch file the bake would read, which is gone by the time anyone looks for it."""
    try:
        check_heights_finite(image)
    except (ImageDataError, SetupError) as error:
        raise SourceError(f"its packed data: {error}") from None


def source_file(image, scratch):
    """A path to the image's own bytes: its file, or its packed data written into `scratch` (SourceError when
    those give no finite heights, see `_check_packed_heights`)."""
    path = bpy.path.abspath(image.filepath, library=image.library) if image.filepath else ""
    if path and os.path.isfile(path):
        return os.path.normpath(path)
    packed = image.packed_file
    if packed is not None:
        _check_packed_heights(image)
        name = os.path.basename(image.filepath) or image.name
        if not os.path.splitext(name)[1]:
            name += {"OPEN_EXR": ".exr", "TIFF": ".tif"}.get(image.file_format, ".png")
        folder = os.path.join(scratch, str(len(os.listdir(scratch))))
        os.makedirs(folder)
        target = os.path.join(folder, name)
        with open(target, "wb") as handle:
            handle.write(packed.data)
        return target
    if image.source == 'GENERATED' or not image.filepath:
        raise SourceError("a generated image with no file: save it to a file or pack it first")
    raise SourceError(f"file {path} is missing and the image is not packed")


def _safe(name):
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def blend_job(scratch, *, scale=None, texel=None):
    """A batch job (the dict `bake.batch.read_job_file` returns) for every height use in the open file, and
    [(image name, reason)] for the images that cannot be read. `scale`/`texel`: the command line's, which win
    over the setup's."""
    inputs, failures, entries_of = [], [], {}
    for use in height_uses():
        try:
            path = source_file(use.image, scratch)
        except SourceError as error:
            failures.append((use.image.name, f"{error} (used by {', '.join(use.users)})"))
            continue
        entry = {"path": path, "wrap": use.wrap}
        if scale is None and use.scale is not None:
            entry["scale"] = use.scale
        if texel is None:
            size = texel_size(use)
            if size is not None:
                entry["texel_size"] = list(size)
        entries_of.setdefault(use.image.name_full, []).append((entry, use))
        inputs.append(entry)
    for entries in entries_of.values():
        if len(entries) > 1:  # one image at several scales: one map per use, named after its first user
            for entry, use in entries:
                user = use.objects[0].name if use.objects else use.users[0]
                entry["name"] = "{stem}_" + _safe(user) + "_normal{ext}"
    return {"inputs": inputs}, failures
