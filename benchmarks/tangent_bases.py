"""`bumplab bench tangent_bases`: what a mismatched tangent basis costs, and what each basis takes to compute.

A tangent-space normal map is made for one basis. Here the map is the brick-and-rivet detail map
(`bake.heightfields`, slopes per UV unit, ``--height-scale``), taken as made for MikkTSpace
(`calc_tangents`, `bake.tangents.mikktspace`). On every mesh of the tangent corpus (tests/tangent_corpus.py,
so a source checkout is needed) it is decoded per texel (`bake.spaces.tangent_to_object`, ``--size``²) with

- `lengyel`: the classic per-triangle method;
- `render`: MikkTSpace on the render triangles (`bake.spaces.render_tangents`), the basis Cycles' Normal Map
  node decodes with, where Blender's `calc_tangents` and bake use the quads;

and compared with its MikkTSpace decode: the shading error in degrees over the texels inside islands (mean,
p95, max), pooled over the corpus and per mesh, and by where it concentrates. A texel's triangle counts as

- `seam`: a corner on a UV seam (a vertex whose corners have more than one UV);
- `mirrored`: a corner whose MikkTSpace sign is -1;
- `pole`: a corner at a vertex where the triangles' own tangents (dP/du) turn around: their mean resultant
  length is below 0.5, as at the poles of a UV sphere and at vertices shared by mirrored islands;
- `elsewhere`: none of these (a texel can be in several of the others).

The probe checks itself first: the MikkTSpace decode against itself, and a flat map (0, 0, 1) decoded with
every basis, must give 0 degrees exactly (only the map's tilt can expose a basis); the map's own tilt is
printed, since the error scales with it.

Time: `mikktspace`, `lengyel` and `render_tangents` on a UV sphere (``--segments`` x ``--rings``), from the
same arrays, alternating, median of ``--repeat``; Blender's `calc_tangents` (+ reading the result) beside.
"""

import importlib.util
import statistics
import time
from pathlib import Path

import numpy as np

from ..bake.heightfields import bricks_and_rivets
from ..bake.metrics import angle_between_deg
from ..bake.normals import height_to_normal
from ..bake.spaces import rasterize_uv, render_tangents, tangent_to_object, texel_frames
from ..bake.tangents import lengyel, mikktspace

CORPUS_PATH = Path(__file__).resolve().parent.parent / "tests" / "tangent_corpus.py"
BASES = ("lengyel", "render")
CATEGORIES = ("seam", "mirrored", "pole", "elsewhere")
POLE_RESULTANT = 0.5


def add_arguments(parser):
    parser.add_argument("--size", type=int, default=256, help="texels per side of the map (default 256)")
    parser.add_argument("--height-scale", type=float, default=0.02,
                        help="height of the brick map in UV units (default 0.02: bevels tilt ~60 degrees)")
    parser.add_argument("--segments", type=int, default=256, help="timing sphere segments (default 256)")
    parser.add_argument("--rings", type=int, default=128, help="timing sphere rings (default 128: ~130k corners)")
    parser.add_argument("--repeat", type=int, default=5, help="timed runs of each method; the median is reported")
    parser.add_argument("--per-mesh", action="store_true", help="also print one row per corpus mesh")


def _corpus():
    if not CORPUS_PATH.is_file():
        raise SystemExit(f"bumplab bench tangent_bases: the tangent corpus {CORPUS_PATH} is missing "
                         "(it ships with the source checkout, not the extension)")
    spec = importlib.util.spec_from_file_location("bumplab_tangent_corpus", CORPUS_PATH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _bases(arrays, tris):
    mikk = mikktspace(**arrays)
    return {
        "mikktspace": mikk,
        "lengyel": lengyel(**arrays),
        "render": render_tangents(arrays["positions"], arrays["corner_verts"], arrays["corner_normals"],
                                  arrays["corner_uvs"], tris),
    }


def triangle_categories(arrays, raster, mikk_signs):
    """(T,) bool per category for the raster's triangles; see the module docstring."""
    corner_verts, uvs = arrays["corner_verts"], arrays["corner_uvs"]
    n_verts = len(arrays["positions"])
    # A vertex is on a seam when its corners carry more than one distinct UV.
    pairs = np.unique(np.column_stack([corner_verts, uvs.view(np.uint32)]), axis=0)
    seam_vertex = np.bincount(pairs[:, 0].astype(np.int64), minlength=n_verts) > 1
    tris = raster.triangles
    tri_verts = corner_verts[tris]
    seam = seam_vertex[tri_verts].any(axis=1)
    mirrored = (mikk_signs[tris] < 0).any(axis=1)
    # Mean resultant length of the unit per-triangle tangents around each vertex.
    length = np.linalg.norm(raster.dp_du, axis=1, keepdims=True)
    unit = np.divide(raster.dp_du, length, out=np.zeros_like(raster.dp_du), where=length > 0)
    usable = (length[:, 0] > 0)
    sums = np.zeros((n_verts, 3))
    counts = np.zeros(n_verts)
    for k in range(3):
        np.add.at(sums, tri_verts[usable, k], unit[usable])
        np.add.at(counts, tri_verts[usable, k], 1.0)
    resultant = np.linalg.norm(sums, axis=1) / np.maximum(counts, 1.0)
    pole = (resultant[tri_verts] < POLE_RESULTANT).any(axis=1)
    return {"seam": seam, "mirrored": mirrored, "pole": pole, "elsewhere": ~(seam | mirrored | pole)}


def measure_mesh(obj, ts_map):
    """Per basis the texel errors (degrees) against the MikkTSpace decode, with each texel's categories."""
    from ..blender.mesh import loop_triangles
    from ..blender.tangents import mesh_arrays

    arrays = mesh_arrays(obj.data)
    tris = loop_triangles(obj.data)
    size = ts_map.shape[0]
    raster = rasterize_uv(arrays["positions"], arrays["corner_verts"], arrays["face_offsets"],
                          arrays["corner_uvs"], (size, size), corner_tris=tris)
    inside = raster.inside
    bases = _bases(arrays, tris)
    frames = {name: texel_frames(raster, arrays["corner_normals"], t, s) for name, (t, s) in bases.items()}
    reference = tangent_to_object(ts_map, frames["mikktspace"])
    flat = np.broadcast_to(np.float32([0.0, 0.0, 1.0]), ts_map.shape)
    flat_reference = tangent_to_object(flat, frames["mikktspace"])
    checks = [angle_between_deg(tangent_to_object(ts_map, frames["mikktspace"]), reference)]
    errors = {}
    for name in BASES:
        checks.append(angle_between_deg(tangent_to_object(flat, frames[name]), flat_reference))
        errors[name] = angle_between_deg(tangent_to_object(ts_map, frames[name]), reference)[inside]
    self_check = max(float(check[inside].max(initial=0.0)) for check in checks)
    categories = triangle_categories(arrays, raster, bases["mikktspace"][1])
    texel_triangle = raster.triangle[inside]
    return errors, {name: mask[texel_triangle] for name, mask in categories.items()}, self_check


def _row(label, angles):
    if angles.size == 0:
        return f"| {label} | 0 | - | - | - |"
    return (f"| {label} | {angles.size} | {angles.mean():.3f} | {np.percentile(angles, 95):.3f} "
            f"| {angles.max():.2f} |")


def _median_times(functions, repeat):
    for function in functions.values():
        function()  # warm-up
    times = {name: [] for name in functions}
    for _ in range(repeat):
        for name, function in functions.items():  # alternating, so drifting load hits all alike
            start = time.perf_counter()
            function()
            times[name].append(time.perf_counter() - start)
    return {name: statistics.median(t) for name, t in times.items()}


def timing(args):
    import bpy

    from ..blender.mesh import loop_triangles
    from ..blender.tangents import mesh_arrays

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_uv_sphere_add(segments=args.segments, ring_count=args.rings, calc_uvs=True)
    mesh = bpy.context.view_layer.objects.active.data
    mesh.polygons.foreach_set("use_smooth", [True] * len(mesh.polygons))
    mesh.update()
    arrays = mesh_arrays(mesh)
    tris = loop_triangles(mesh)
    uv_name = mesh.uv_layers[0].name
    corners = len(mesh.loops)

    def calc_tangents():
        mesh.calc_tangents(uvmap=uv_name)
        out = np.empty(corners * 3, np.float32)
        mesh.loops.foreach_get("tangent", out)
        mesh.free_tangents()

    functions = {
        "mikktspace": lambda: mikktspace(**arrays),
        "lengyel": lambda: lengyel(**arrays),
        "render_tangents": lambda: render_tangents(arrays["positions"], arrays["corner_verts"],
                                                   arrays["corner_normals"], arrays["corner_uvs"], tris),
        "calc_tangents (Blender)": calc_tangents,
    }
    return corners, _median_times(functions, args.repeat)


def run(args) -> int:
    import bpy

    corpus = _corpus()
    size = args.size
    height = bricks_and_rivets(size)
    ts_map = height_to_normal(height, texel_size=(1.0 / size, 1.0 / size), scale=args.height_scale)
    tilt = np.degrees(np.arccos(np.clip(ts_map[..., 2], -1, 1)))
    print(f"# Mismatched tangent bases: a MikkTSpace map decoded with another basis ({size}², "
          f"Blender {bpy.app.version_string})\n")
    print(f"map: bricks_and_rivets, height scale {args.height_scale:g} UV units: tilt mean {tilt.mean():.1f}°, "
          f"p95 {np.percentile(tilt, 95):.1f}°, max {tilt.max():.1f}°\n")

    builders = {**corpus.TRI_QUAD_CORPUS, **corpus.NGON_CORPUS}
    pooled = {name: [] for name in BASES}
    pooled_categories = {name: [] for name in CATEGORIES}
    per_mesh = []
    worst_self_check = 0.0
    for mesh_name, build in builders.items():
        bpy.ops.wm.read_factory_settings(use_empty=True)
        errors, categories, self_check = measure_mesh(build(), ts_map)
        worst_self_check = max(worst_self_check, self_check)
        for name in BASES:
            pooled[name].append(errors[name])
        for name in CATEGORIES:
            pooled_categories[name].append(categories[name])
        per_mesh.append((mesh_name, errors))
    print(f"self-check (MikkTSpace against itself, flat map with every basis): max {worst_self_check:.2e}° "
          f"({'ok' if worst_self_check == 0 else 'FAILED'})\n")

    categories = {name: np.concatenate(masks) for name, masks in pooled_categories.items()}
    for name in BASES:
        angles = np.concatenate(pooled[name])
        print(f"## decoded with `{name}` instead of MikkTSpace (all {len(builders)} corpus meshes pooled)\n")
        print("| texels | count | mean ° | p95 ° | max ° |")
        print("|---|---:|---:|---:|---:|")
        print(_row("all inside islands", angles))
        for category in CATEGORIES:
            print(_row(category, angles[categories[category]]))
        print()
    if args.per_mesh:
        print("## per mesh: mean / p95 / max degrees\n")
        print("| mesh | " + " | ".join(BASES) + " |")
        print("|---|" + "---:|" * len(BASES))
        for mesh_name, errors in per_mesh:
            cells = [f"{e.mean():.3f} / {np.percentile(e, 95):.3f} / {e.max():.2f}" if e.size else "-"
                     for e in (errors[name] for name in BASES)]
            print(f"| {mesh_name} | " + " | ".join(cells) + " |")
        print()

    corners, times = timing(args)
    print(f"## time on a UV sphere {args.segments}x{args.rings} ({corners} corners), median of {args.repeat}\n")
    print("| method | ms | / mikktspace |")
    print("|---|---:|---:|")
    for name, seconds in times.items():
        print(f"| {name} | {seconds * 1e3:.1f} | {seconds / times['mikktspace']:.2f} |")
    return 0 if worst_self_check == 0 else 1
