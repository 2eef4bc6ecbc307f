"""What deformation does to a normal map: the same detail as an object-space and as a tangent-space map on a
mesh a modifier bends, each against the correctly bent detail.

`measure(obj, bend, image, scale, angles)`:

1. At rest (the modifier off), BumpLab's NORMAL setup is built twice on copies of the object's material: in
   tangent space, and in object space (the baked tangent-space map converted for the rest mesh,
   `setup.normal_spaces`), so both maps carry the same detail and render alike at rest.
2. For each bend angle the modifier bends the mesh, and Cycles bakes, in object space, the shading normal each
   material gives the bent mesh (`blender.cycles_bake.bake_shading_normals`): the object-space map stays as it
   was authored, the tangent-space map is decoded in the bent mesh's own tangent frames, as at render time.
3. The reference is the rest object-space map bent correctly: normals transform with the inverse transpose of
   the deformation's gradient J, so per texel n' = normalize(J^-T n) with J = F' F^-1, F = [P_u P_v n] the rest
   frame (the covering triangle's derivatives along u and v, the interpolated shading normal) and F' the bent one.
   That is also Blinn's bump of the same height on the bent surface: a stretch of the surface by s along u
   divides the height's slope along u by s. At 0 degrees it is the rest map itself (checked: `self_check_deg`).
4. Errors in degrees over the texels inside UV islands that both bakes cover: mean, p95, max; beside them how
   far the bend turned the shading normal there (`frame_turn_mean_deg`: what an object-space map cannot follow)
   and how far it stretched the surface along v (`stretch_max`: what a tangent-space map cannot follow, since
   its frame is unit length).

`write_report(out_dir, result)` writes `deformation.json` and `deformation.md` (atomically).
"""

import json
import math
import os
import time

import numpy as np

from ..atomic import write_text
from ..bake.metrics import angle_between_deg
from ..blender.cycles_bake import bake_shading_normals
from ..blender.images import read_pixels
from ..blender.mesh import resolve_uv_map
from ..blender.texel_frames import cycles_texel_frames
from ..setup import techniques
from ..setup.normal_spaces import DEFAULT_PADDING
from ..shading import material_setup

SPACES = ("TANGENT", "OBJECT")


def _unit(v):
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-20)


def _frame_matrices(frames):
    """(H, W, 3, 3) float64 [P_u P_v n] per texel (columns), n the unit interpolated shading normal."""
    raster = frames.raster
    triangle = np.maximum(raster.triangle, 0)
    return np.stack([raster.dp_du[triangle], raster.dp_dv[triangle], _unit(frames.normal.astype(np.float64))],
                    axis=-1)


def bent_reference(rest_normals, rest_frames, bent_frames):
    """normalize(J^-T n) per texel, J = F' F^-1 (see the module docstring): (H, W, 3) float64."""
    rest, bent = _frame_matrices(rest_frames), _frame_matrices(bent_frames)
    # J^-T n = F'^-T F^T n: solve F'^T x = F^T n.
    rhs = np.einsum("...ji,...j->...i", rest, rest_normals.astype(np.float64))
    singular = np.abs(np.linalg.det(bent)) < 1e-12
    bent[singular] = np.eye(3)
    return _unit(np.linalg.solve(np.swapaxes(bent, -1, -2), rhs[..., None])[..., 0])


def _stats(angles):
    if angles.size == 0:
        return {"mean": None, "p95": None, "max": None}
    return {"mean": float(angles.mean()), "p95": float(np.percentile(angles, 95)), "max": float(angles.max())}


def _set_bend(bend, degrees):
    bend.angle = math.radians(degrees)
    bend.show_viewport = bend.show_render = True


def _materials(obj, image, scale, uv_map):
    """{space: a copy of the object's material with BumpLab's NORMAL setup in that space}, built at rest."""
    original = obj.active_material
    made = {}
    for space in SPACES:
        material = original.copy()
        material.name = f"{original.name} ({space.lower()} space)"
        obj.material_slots[obj.active_material_index].material = material
        techniques.set_up([obj], 'NORMAL', image, techniques.SetupOptions(height_scale=scale, uv_map=uv_map,
                                                                          space=space))
        made[space] = material
    obj.material_slots[obj.active_material_index].material = original
    return made


def _remove(materials):
    import bpy

    for material in materials.values():
        images = {n.image for n in material.node_tree.nodes if getattr(n, "image", None) is not None}
        material_setup.clear(material)
        bpy.data.materials.remove(material)
        for image in images:
            if image.users == 0:
                bpy.data.images.remove(image)


def measure(obj, bend, image, scale, angles=(0.0, 30.0, 60.0, 90.0), log=None):
    """The comparison (see the module docstring) on `obj`, whose modifier `bend` (a Simple Deform, or any
    modifier with an `angle`) bends it; `image` the height (its size is the maps'), `scale` metres. Returns a
    JSON-ready dict. The object's material and the modifier are put back as they were."""
    import bpy

    uv_map = resolve_uv_map(obj.data, "")
    shape = (image.size[1], image.size[0])
    saved = (bend.angle, bend.show_viewport, bend.show_render)
    slot = obj.material_slots[obj.active_material_index]
    original = slot.material
    materials = {}
    rows = []
    started = time.perf_counter()
    try:
        bend.show_viewport = bend.show_render = False
        rest_frames, _ = cycles_texel_frames(obj, uv_map, shape)
        materials = _materials(obj, image, scale, uv_map)
        object_map = materials['OBJECT'].node_tree.nodes["bumplab_normal_map"].image
        rest_normals = read_pixels(object_map)[..., :3].astype(np.float64) * 2.0 - 1.0
        rest_unit = _unit(rest_frames.normal.astype(np.float64))
        tilt = angle_between_deg(rest_normals, rest_unit)[rest_frames.inside]
        for degrees in angles:
            _set_bend(bend, degrees)
            bent_frames, _ = cycles_texel_frames(obj, uv_map, shape)
            reference = bent_reference(rest_normals, rest_frames, bent_frames)
            baked, covered = {}, rest_frames.inside.copy()
            for space, material in materials.items():
                slot.material = material
                baked[space], done = bake_shading_normals(obj, shape)
                covered &= done
            slot.material = original
            triangle = np.maximum(rest_frames.raster.triangle, 0)
            stretch = (np.linalg.norm(bent_frames.raster.dp_dv[triangle], axis=-1)
                       / np.maximum(np.linalg.norm(rest_frames.raster.dp_dv[triangle], axis=-1), 1e-20))
            row = {"bend_deg": float(degrees), "texels": int(covered.sum()),
                   "frame_turn_mean_deg": float(angle_between_deg(rest_unit, bent_frames.normal)[covered].mean()),
                   "stretch_max": float(stretch[covered].max()),
                   **{space.lower(): _stats(angle_between_deg(baked[space], reference)[covered])
                      for space in SPACES}}
            if degrees == 0.0:
                row["self_check_deg"] = float(angle_between_deg(reference, rest_normals)[covered].max())
            rows.append(row)
            if log is not None:
                log(f"bend {degrees:g}°: tangent space {row['tangent']['mean']:.3f}° mean, object space "
                    f"{row['object']['mean']:.3f}° mean")
    finally:
        slot.material = original
        bend.angle, bend.show_viewport, bend.show_render = saved
        _remove(materials)
    return {"object": obj.name, "modifier": bend.name, "modifier_type": bend.type, "map_px": list(image.size),
            "height_scale_m": float(scale), "padding_texels": DEFAULT_PADDING, "rows": rows,
            "detail_tilt_deg": {"mean": float(tilt.mean()), "p95": float(np.percentile(tilt, 95))},
            "seconds": time.perf_counter() - started, "blender": bpy.app.version_string}


def _cell(stats):
    return "–" if stats["mean"] is None else f"{stats['mean']:.3f} / {stats['p95']:.3f} / {stats['max']:.2f}"


def markdown(result):
    """The report section as Markdown."""
    lines = [
        "## Deformation: object-space against tangent-space normal maps",
        "",
        f"`{result['object']}` bent by its {result['modifier_type'].replace('_', ' ').title()} modifier; one "
        f"detail map ({result['map_px'][0]} x {result['map_px'][1]} px, height scale {result['height_scale_m']:g} m) set up in tangent and in "
        "object space at rest, then baked by Cycles (shading normal, object space) on the bent mesh and compared "
        "with the rest object-space map bent correctly (J^-T per texel). Degrees over the texels inside UV islands; "
        f"the detail tilts the normal {result['detail_tilt_deg']['mean']:.1f}° on average "
        f"({result['detail_tilt_deg']['p95']:.1f}° p95); Blender {result['blender']}.",
        "",
        "| bend | texels | frame turn, mean ° | stretch along v, max | tangent-space map: mean / p95 / max ° "
        "| object-space map: mean / p95 / max ° |",
        "|---:|---:|---:|---:|---|---|",
    ]
    for row in result["rows"]:
        lines.append(f"| {row['bend_deg']:g}° | {row['texels']} | {row['frame_turn_mean_deg']:.2f} | "
                     f"{row['stretch_max']:.3f} | {_cell(row['tangent'])} | {_cell(row['object'])} |")
    checks = [row["self_check_deg"] for row in result["rows"] if "self_check_deg" in row]
    if checks:
        lines += ["", f"Self-check: at 0° the bent reference is the rest map to {max(checks):.1e}°."]
    return "\n".join(lines) + "\n"


def write_report(out_dir, result):
    """`deformation.json` and `deformation.md` in `out_dir` (made if missing); returns their paths."""
    os.makedirs(out_dir, exist_ok=True)
    json_path, md_path = os.path.join(out_dir, "deformation.json"), os.path.join(out_dir, "deformation.md")
    write_text(json_path, json.dumps(result, indent=2, sort_keys=True) + "\n")
    write_text(md_path, markdown(result))
    return json_path, md_path
