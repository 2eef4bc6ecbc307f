"""`bumplab bench tangents`: BumpLab's tangents end to end versus Blender's `calc_tangents()`, one process.

Both sides start from the same mesh and end with tangents and signs in memory or on the mesh:

- BumpLab: `compute_tangents_for_object` (read arrays, MikkTSpace in numpy, write the two corner attributes);
- Blender: `Mesh.calc_tangents()` plus reading `tangent` and `bitangent_sign` out with `foreach_get`.

Prints the median of N runs of each, their ratio, and peak memory: numpy's peak from tracemalloc during one
BumpLab run, and the process's peak resident set.
"""

import resource
import statistics
import time
import tracemalloc

import numpy as np

from . import at_least

TARGET_RATIO = 1.5
LIMIT_RATIO = 3.0


def add_arguments(parser):
    parser.add_argument("--segments", type=at_least(3), default=512, help="UV sphere segments (default 512)")
    parser.add_argument("--rings", type=at_least(3), default=256, help="UV sphere rings (default 256: ~523k corners)")
    parser.add_argument("--repeat", type=at_least(1), default=5, help="runs of each side; the median is reported")


def _sphere(segments, rings):
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_uv_sphere_add(segments=segments, ring_count=rings, calc_uvs=True)
    obj = bpy.context.view_layer.objects.active
    obj.data.polygons.foreach_set("use_smooth", [True] * len(obj.data.polygons))
    obj.data.update()
    return obj


def _blender_side(mesh, uv_name):
    mesh.calc_tangents(uvmap=uv_name)
    n = len(mesh.loops)
    tangents = np.empty(n * 3, np.float32)
    signs = np.empty(n, np.float32)
    mesh.loops.foreach_get("tangent", tangents)
    mesh.loops.foreach_get("bitangent_sign", signs)
    mesh.free_tangents()
    return tangents, signs


def _seconds(func):
    start = time.perf_counter()
    func()
    return time.perf_counter() - start


def run(args) -> int:
    from ..blender.tangents import compute_tangents_for_object

    obj = _sphere(args.segments, args.rings)
    mesh = obj.data
    uv_name = mesh.uv_layers[0].name
    print(f"mesh: UV sphere {args.segments}x{args.rings}, {len(mesh.vertices)} vertices, "
          f"{len(mesh.polygons)} faces, {len(mesh.loops)} corners")

    # Warm both paths once (normals cache, first-touch allocations) before timing.
    _blender_side(mesh, uv_name)
    compute_tangents_for_object(obj)

    # Alternate the sides so drifting machine load hits both alike.
    ours, theirs = [], []
    for _ in range(args.repeat):
        ours.append(_seconds(lambda: compute_tangents_for_object(obj)))
        theirs.append(_seconds(lambda: _blender_side(mesh, uv_name)))
    ours_s, theirs_s = statistics.median(ours), statistics.median(theirs)

    tracemalloc.start()
    compute_tangents_for_object(obj)
    _, numpy_peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss_peak_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss

    ratio = ours_s / theirs_s
    print(f"bumplab compute_tangents : median {ours_s * 1e3:8.1f} ms  runs " +
          " ".join(f"{t * 1e3:.0f}" for t in ours))
    print(f"blender calc_tangents+get: median {theirs_s * 1e3:8.1f} ms  runs " +
          " ".join(f"{t * 1e3:.0f}" for t in theirs))
    print(f"ratio {ratio:.2f}x (target <= {TARGET_RATIO}x, limit {LIMIT_RATIO}x)")
    print(f"peak memory: numpy {numpy_peak / 2**20:.0f} MiB during one BumpLab run (tracemalloc), "
          f"process {rss_peak_kib / 1024:.0f} MiB resident")
    return 0 if ratio <= LIMIT_RATIO else 1
