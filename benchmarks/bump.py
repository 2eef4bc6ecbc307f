"""`bumplab bench bump`: Blinn's 1978 perturbation (`bake.bump`) against Cycles' Bump node, and what it costs.

On a 1 m plane, a 2 m x 0.5 m plane under the same unit UV square and a UV sphere, the height (two sinusoids,
``--size``², times the height scale in metres) is

- baked by Cycles through a Bump node (Strength 1, Distance 1: heights in metres), tangent space, 1 sample, Cubic
  (`blender.cycles_bake.bake_tangent_normals`): the oracle;
- perturbed by Blinn's formula per texel in object space (`bake.bump.bump_normals`) and put in the bake's tangent
  space (`bake.spaces.object_to_tangent` on MikkTSpace frames, as Blender's bake converts);
- and, for contrast, turned into a normal with slopes per UV unit, (-dh/du, -dh/dv, 1), as if the UV square were
  1 m x 1 m ("texture units": what a texture-space bump does).

Errors in degrees against the Bump node over the texels inside UV islands; the bump's own size is the "flat"
column (the unperturbed normal against the bake). Time: the numpy reference (frames and perturbation, median of
``--repeat``) beside the Cycles bake (one run each: a bake is seconds).
"""

import statistics
import time

import numpy as np


def add_arguments(parser):
    parser.add_argument("--size", type=int, default=256, help="height map size in texels (default 256)")
    parser.add_argument("--repeat", type=int, default=5, help="timed runs of the numpy reference (median)")


def height_map(size):
    """0..1, tiling, slopes in every direction: two sinusoids (row 0 the top)."""
    i, j = np.mgrid[0:size, 0:size] / size
    return (0.5 + 0.25 * np.sin(2 * np.pi * 3 * j) * np.cos(2 * np.pi * 2 * i)
            + 0.2 * np.sin(2 * np.pi * (i + 2 * j))).astype(np.float32)


def _plane(bpy, size_x, size_y):
    bpy.ops.mesh.primitive_plane_add(size=1.0, calc_uvs=True)
    obj = bpy.context.view_layer.objects.active
    for vertex in obj.data.vertices:
        vertex.co.x *= size_x
        vertex.co.y *= size_y
    obj.data.update()
    return obj


def _sphere(bpy):
    bpy.ops.mesh.primitive_uv_sphere_add(segments=64, ring_count=32, radius=1.0, calc_uvs=True)
    obj = bpy.context.view_layer.objects.active
    obj.data.polygons.foreach_set("use_smooth", [True] * len(obj.data.polygons))
    obj.data.update()
    return obj


# name: (builder, height scale in metres)
CASES = {
    "plane 1 m x 1 m": (lambda bpy: _plane(bpy, 1.0, 1.0), 0.03),
    "plane 2 m x 0.5 m": (lambda bpy: _plane(bpy, 2.0, 0.5), 0.03),
    "UV sphere, r = 1 m": (_sphere, 0.02),
}


def _stats(angles):
    return f"{angles.mean():.3f} / {np.percentile(angles, 95):.3f} / {angles.max():.2f}"


def run(args) -> int:
    import bpy

    from ..bake.bump import bump_normals
    from ..bake.metrics import angle_between_deg
    from ..bake.normals import height_to_normal
    from ..bake.spaces import object_to_tangent, rasterize_uv, texel_frames
    from ..bake.tangents import mikktspace
    from ..blender.cycles_bake import bake_tangent_normals
    from ..blender.tangents import mesh_arrays

    size = args.size
    height = height_map(size)
    print(f"# Blinn's bump against Cycles' Bump node ({size}², Blender {bpy.app.version_string})\n")
    print("| surface | Blinn: mean / p95 / max ° | texture units: mean / p95 / max ° | flat: mean ° "
          "| Blinn, numpy ms | Cycles bake s |")
    print("|---|---|---|---:|---:|---:|")
    for name, (build, scale) in CASES.items():
        bpy.ops.wm.read_factory_settings(use_empty=True)
        obj = build(bpy)

        def reference():
            arrays = mesh_arrays(obj.data)
            tangents, signs = mikktspace(**arrays)
            raster = rasterize_uv(arrays["positions"], arrays["corner_verts"], arrays["face_offsets"],
                                  arrays["corner_uvs"], (size, size), corner_tris=arrays["corner_tris"])
            frames = texel_frames(raster, arrays["corner_normals"], tangents, signs)
            return frames, object_to_tangent(bump_normals(height, frames, scale=scale), frames)

        times = []
        for _ in range(max(1, args.repeat)):
            started = time.perf_counter()
            frames, blinn = reference()
            times.append(time.perf_counter() - started)
        started = time.perf_counter()
        cycles = bake_tangent_normals(obj, height, scale)
        bake_seconds = time.perf_counter() - started
        inside = frames.inside
        texture_units = height_to_normal(height, texel_size=(1.0 / size, 1.0 / size), scale=scale)
        flat = np.broadcast_to(np.float32([0.0, 0.0, 1.0]), cycles.shape)
        print(f"| {name} | {_stats(angle_between_deg(blinn, cycles)[inside])} | "
              f"{_stats(angle_between_deg(texture_units, cycles)[inside])} | "
              f"{angle_between_deg(flat, cycles)[inside].mean():.2f} | {statistics.median(times) * 1e3:.1f} | "
              f"{bake_seconds:.2f} |")
    return 0
