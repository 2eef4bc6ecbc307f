"""Set a plan up with BumpLab's own setup code, doing only the work that changed.

Each object remembers the setup it was given (`bumplab_plan` on the object: technique, parameters, height
image content, scale, UV map, material and a hash of the mesh). An object whose key is unchanged and whose
setup is still in place is left alone: no node rebuilt, no bake, no tangents. Every other entry is checked
with `setup_material.validate` before anything changes (one SetupError and the scene is as it was), then
`setup_material.apply` builds it, which computes tangents only for parallax and POM and only when stale, and bakes
normal maps only when their parameters changed. NONE clears BumpLab's setup: the object's modifiers, and its
material's nodes unless another entry of the plan sets that material up.
"""

import hashlib
import json
import zlib

import bpy
import numpy as np

from ..operators import setup_material, tangents
from ..shading import material_setup
from ..shading.material_setup import SetupError
from .scene import PLAN_KEY


def _mesh_hash(obj):
    mesh = obj.data
    positions = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", positions)
    corners = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", corners)
    hasher = hashlib.sha256(positions.tobytes())
    hasher.update(corners.tobytes())
    for layer in mesh.uv_layers:
        uvs = np.empty(len(mesh.loops) * 2, np.float32)
        layer.data.foreach_get("uv", uvs)
        hasher.update(layer.name.encode() + uvs.tobytes())
    hasher.update(np.array(obj.matrix_world, np.float64).tobytes())  # texel size and Displace strength
    return hasher.hexdigest()[:24]


def _key(obj, entry, image, image_crc, scale, uv_map, settings):
    return json.dumps({"technique": entry["technique"], "params": entry["params"], "image": image.name,
                       "crc": image_crc, "scale": float(scale), "uv_map": uv_map, "filter": settings.filter,
                       "wrap": bool(settings.wrap), "midlevel": float(settings.midlevel),
                       "material": entry["material"], "mesh": _mesh_hash(obj)},
                      sort_keys=True)


def _in_place(obj, technique, material_kept=False):
    """Is the object's BumpLab setup still the one `technique` builds? `material_kept`: for NONE, the material
    is another entry's to set up, so only the object's modifiers count."""
    material = obj.active_material
    has_modifiers = any(m.name.startswith(setup_material.PREFIX) for m in obj.modifiers)
    if technique == "NONE":
        return not has_modifiers and (material_kept or material is None or not material_setup.has_setup(material))
    if technique == "DISPLACEMENT":
        return has_modifiers
    return not has_modifiers and material is not None and \
        material.get(material_setup.TECHNIQUE_KEY) == technique


def _validate(obj, entry, image, scale, uv_map, tangents_pending):
    """setup_material.validate for one entry. A mesh shared with an earlier entry of the same pass that computes
    its tangents is checked without computing them again (the first entry writes them)."""
    technique, params = entry["technique"], entry["params"]
    check = technique
    if technique in ("PARALLAX", "POM"):
        mesh = (obj.data.as_pointer(), uv_map)
        if mesh in tangents_pending:
            check = "BUMP"  # the same checks of material, UV map and texel density, without tangents
        else:
            tangents_pending.add(mesh)
    plan = setup_material.validate([obj], check, image, scale, uv_map, 'MODIFIER', params.get("steps", 32),
                                   params.get("refine", 5))
    return plan


def apply_plan(scene, entries):
    """Set up every entry of `plan_scene`; returns counts: set_up, cleared, unchanged, bakes, tangents, warnings.

    Every entry to set up is validated first, so a SetupError leaves the scene unchanged."""
    settings = scene.bumplab
    image = settings.height_image
    if image is None:
        raise SetupError("no height image: pick one in the BumpLab panel")
    scale = settings.height_scale
    crc = zlib.crc32(setup_material.image_height(image).tobytes())
    bakes_before, tangents_before = setup_material.baked["images"], tangents.computed["meshes"]
    counts = {"set_up": 0, "cleared": 0, "unchanged": 0, "warnings": []}
    set_up_materials = {e["material"] for e in entries if e["technique"] != "NONE" and e["material"] is not None}
    work, tangents_pending = [], set()
    for entry in entries:
        obj = bpy.data.objects.get(entry["object"])
        if obj is None:
            continue
        try:
            uv_map = setup_material.resolve_uv_map(obj.data, settings.uv_map)
        except SetupError:
            uv_map = ""
        key = _key(obj, entry, image, crc, scale, uv_map, settings)
        technique = entry["technique"]
        material_kept = technique == "NONE" and entry["material"] in set_up_materials
        if obj.get(PLAN_KEY) == key and _in_place(obj, technique, material_kept):
            counts["unchanged"] += 1
            continue
        plan = None if technique == "NONE" else _validate(obj, entry, image, scale, uv_map, tangents_pending)
        work.append((obj, entry, key, plan, material_kept))
    for obj, entry, key, plan, material_kept in work:
        technique = entry["technique"]
        if technique == "NONE":
            material = obj.active_material
            changed = setup_material.clear_object(obj)
            if not material_kept and material is not None and material.library is None \
                    and material.node_tree is not None:
                changed = material_setup.clear(material) or changed
            counts["cleared"] += bool(changed)
        else:
            params = entry["params"]
            counts["warnings"] += setup_material.apply(
                plan, technique, image, scale, steps=params.get("steps", 32), refine=params.get("refine", 5),
                subdivision=params.get("subdivision", 0), displacement_mode='MODIFIER', midlevel=settings.midlevel,
                filter_name=settings.filter, wrap=settings.wrap)
            counts["set_up"] += 1
        obj[PLAN_KEY] = key
    counts["bakes"] = setup_material.baked["images"] - bakes_before
    counts["tangents"] = tangents.computed["meshes"] - tangents_before
    return counts
