"""Set a plan up with BumpLab's own setup code, doing only the work that changed.

Each object remembers the setup it was given (`bumplab_plan` on the object: technique, parameters, height
image content, scale, UV map, material and a hash of the mesh). An object whose key is unchanged and whose
setup is still in place is left alone: no node rebuilt, no bake, no tangents. Every other entry is checked
with `setup.techniques.validate` before anything changes (one SetupError and the scene is as it was), then
`setup.techniques.apply` builds it, which computes tangents only for parallax and POM and only when stale, and
bakes normal maps only when their parameters changed; the counts add up what each `apply` returns. NONE clears
BumpLab's setup: the object's modifiers, and its material's nodes unless another entry of the plan sets that
material up.
"""

import json
import zlib

import bpy

from ..blender.images import image_height
from ..blender.mesh import content_hash, resolve_uv_map
from ..errors import SetupError
from ..setup import modifiers, techniques
from ..shading import material_setup
from .scene import PLAN_KEY


def _key(obj, entry, image, image_crc, scale, uv_map, settings):
    return json.dumps({"technique": entry["technique"], "params": entry["params"], "image": image.name,
                       "crc": image_crc, "scale": float(scale), "uv_map": uv_map, "filter": settings.filter,
                       "wrap": bool(settings.wrap), "midlevel": float(settings.midlevel),
                       "material": entry["material"], "mesh": content_hash(obj)},
                      sort_keys=True)


def _in_place(obj, technique, material_kept=False):
    """Is the object's BumpLab setup still the one `technique` builds? `material_kept`: for NONE, the material
    is another entry's to set up, so only the object's modifiers count."""
    material = obj.active_material
    has_modifiers = modifiers.has_modifiers(obj)
    if technique == "NONE":
        return not has_modifiers and (material_kept or material is None or not material_setup.has_setup(material))
    if technique == "DISPLACEMENT":
        return has_modifiers
    return not has_modifiers and material is not None and \
        material.get(material_setup.TECHNIQUE_KEY) == technique


def _options(entry, settings, uv_map):
    return techniques.options_for(entry["params"], height_scale=settings.height_scale, uv_map=uv_map,
                                  displacement_mode='MODIFIER', midlevel=settings.midlevel,
                                  filter=settings.filter, wrap=settings.wrap)


def apply_plan(scene, entries):
    """Set up every entry of `plan_scene`; returns counts: set_up, cleared, unchanged, bakes, tangents, warnings.

    Every entry to set up is validated first, so a SetupError leaves the scene unchanged. Objects sharing a
    mesh compute its tangents once (the first entry's plan writes them)."""
    settings = scene.bumplab
    image = settings.height_image
    if image is None:
        raise SetupError("no height image: pick one in the BumpLab panel")
    scale = settings.height_scale
    heights = image_height(image)
    techniques.check_heights_finite(image, heights)
    crc = zlib.crc32(heights.tobytes())
    counts = {"set_up": 0, "cleared": 0, "unchanged": 0, "bakes": 0, "tangents": 0, "warnings": []}
    set_up_materials = {e["material"] for e in entries if e["technique"] != "NONE" and e["material"] is not None}
    work, computing = [], set()
    for entry in entries:
        obj = bpy.data.objects.get(entry["object"])
        if obj is None:
            continue
        try:
            uv_map = resolve_uv_map(obj.data, settings.uv_map)
        except SetupError:
            uv_map = ""
        key = _key(obj, entry, image, crc, scale, uv_map, settings)
        technique = entry["technique"]
        material_kept = technique == "NONE" and entry["material"] in set_up_materials
        if obj.get(PLAN_KEY) == key and _in_place(obj, technique, material_kept):
            counts["unchanged"] += 1
            continue
        plan = None if technique == "NONE" else \
            techniques.validate([obj], technique, image, _options(entry, settings, uv_map), computing,
                                heights_checked=True)
        work.append((obj, key, plan, material_kept))
    for obj, key, plan, material_kept in work:
        if plan is None:
            material = obj.active_material
            changed = modifiers.clear_object(obj)
            if not material_kept and material is not None and material.library is None \
                    and material.node_tree is not None:
                changed = material_setup.clear(material) or changed
            counts["cleared"] += bool(changed)
        else:
            done = techniques.apply(plan)
            counts["bakes"] += done.bakes
            counts["tangents"] += done.tangents
            counts["warnings"] += done.warnings
            counts["set_up"] += 1
        obj[PLAN_KEY] = key
    return counts
