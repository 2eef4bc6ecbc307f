"""`bumplab bench tangents`: BumpLab's tangents end to end against Blender's `calc_tangents()`; `--fuzz N`.

Speed. The meshes are UV spheres built from arrays (as Blender's primitive: quads, a triangle fan at each pole
with a UV per pole corner, one UV seam), about 10k to 8M corners, smooth, with their corner normals computed
before any timing. Both sides start from the mesh and end with tangents and signs:

- BumpLab: `compute_tangents_for_object` (read the arrays with foreach_get, MikkTSpace in numpy, write the two
  corner attributes);
- Blender: `Mesh.calc_tangents()` plus reading `tangent` and `bitangent_sign` out with `foreach_get`.

Per size, the ratio BumpLab / Blender of:

- first call: each side timed once in a fresh process (what a user pays for the first click), the two sides'
  processes alternating over the repeats; medians;
- warm: in one process, each side run once, then both alternately (so load drifting over the run hits both
  alike); medians;

each in wall time (what a user waits) and in CPU time of all threads (the work done: on a machine shared with
other work it moves far less than wall time does);

and memory: the peak tracemalloc sees during one `mikktspace()` call (its inputs already read) as a multiple
of the size of the arrays it returns, with its two chains one after the other and side by side (a call runs
them side by side on big meshes where a core is idle).

`--fuzz N`: `random_case(seed)` for N seeds (and `random_clean_case` for every fifth) against
`calc_tangents()`; every mismatch is shrunk to a minimal mesh and saved as a regression case
(`tests/data/tangent_regressions/` in a source checkout).
"""

import json
import os
import statistics
import subprocess
import sys
import time
import tracemalloc

import numpy as np

from . import at_least, tangent_fuzz

SPHERES = ((64, 40), (256, 128), (512, 256), (1024, 512), (2048, 1024))
WARM_TARGET = 1.0  # at the 512 x 256 sphere
TARGET = 1.5  # at every size, warm and first call
LIMIT = 3.0  # above this the command fails: a regression, not machine noise
REGRESSIONS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tests", "data",
                           "tangent_regressions")


def add_arguments(parser):
    parser.add_argument("--spheres", nargs="+", metavar="SxR", default=[f"{s}x{r}" for s, r in SPHERES],
                        help="UV spheres of S segments and R rings (default: "
                             + " ".join(f"{s}x{r}" for s, r in SPHERES) + ", ~10k to ~8M corners)")
    parser.add_argument("--repeat", type=at_least(1), default=5, metavar="N",
                        help="warm runs of each side (median; default 5, fewer above 2M corners)")
    parser.add_argument("--first-calls", type=at_least(0), default=3, metavar="N",
                        help="fresh processes per side for the first call (median; default 3, 0 to skip)")
    parser.add_argument("--shared-poles", action="store_true",
                        help="one UV for all corners of each pole: long welded fans around the poles")
    parser.add_argument("--fuzz", type=at_least(0), default=0, metavar="N",
                        help="instead: N random meshes against calc_tangents, mismatches shrunk and saved")
    parser.add_argument("--seed", type=int, default=0, help="first fuzz seed (default 0)")
    parser.add_argument("--save-dir", default=None, metavar="DIR",
                        help="where shrunk mismatches go (default: tests/data/tangent_regressions of a source "
                             "checkout, else nowhere)")


# --------------------------------------------------------------------------------------------------
# Meshes


def uv_sphere_case(segments, rings, shared_poles=False):
    """A UV sphere as a tangent_fuzz case: top pole, rings - 1 rings of `segments` vertices, bottom pole; a
    triangle fan, quads ring by ring, a triangle fan; u = segment / segments (a seam at u = 0 | 1), v from 1
    at the top to 0. Pole corners get u at the middle of their segment, or one shared u with shared_poles."""
    s, r = segments, rings
    theta = np.pi * np.arange(1, r) / r
    phi = 2 * np.pi * np.arange(s) / s
    ring = np.stack([np.outer(np.sin(theta), np.cos(phi)), np.outer(np.sin(theta), np.sin(phi)),
                     np.repeat(np.cos(theta)[:, None], s, axis=1)], axis=-1).reshape(-1, 3)
    positions = np.concatenate([[[0.0, 0.0, 1.0]], ring, [[0.0, 0.0, -1.0]]])
    bottom = 1 + (r - 1) * s

    def vert(k, j):
        return 1 + k * s + j % s

    j = np.arange(s)
    pole_u = np.full(s, 0.5) if shared_poles else (j + 0.5) / s
    top = np.stack([np.zeros(s, np.int64), vert(0, j), vert(0, j + 1)], axis=1)
    top_uv = np.stack([np.stack([pole_u, np.ones(s)], 1), np.stack([j / s, np.full(s, 1 - 1 / r)], 1),
                       np.stack([(j + 1) / s, np.full(s, 1 - 1 / r)], 1)], axis=1)
    k, jj = (a.ravel() for a in np.meshgrid(np.arange(r - 2), j, indexing="ij"))
    quads = np.stack([vert(k, jj), vert(k + 1, jj), vert(k + 1, jj + 1), vert(k, jj + 1)], axis=1)
    v0, v1 = 1 - (k + 1) / r, 1 - (k + 2) / r
    quad_uv = np.stack([np.stack([jj / s, v0], 1), np.stack([jj / s, v1], 1), np.stack([(jj + 1) / s, v1], 1),
                        np.stack([(jj + 1) / s, v0], 1)], axis=1)
    bot = np.stack([np.full(s, bottom), vert(r - 2, j + 1), vert(r - 2, j)], axis=1)
    bot_uv = np.stack([np.stack([pole_u, np.zeros(s)], 1), np.stack([(j + 1) / s, np.full(s, 1 / r)], 1),
                       np.stack([j / s, np.full(s, 1 / r)], 1)], axis=1)
    sizes = np.concatenate([np.full(s, 3), np.full(len(quads), 4), np.full(s, 3)])
    return {
        "positions": positions.astype(np.float32),
        "corner_verts": np.concatenate([top.ravel(), quads.ravel(), bot.ravel()]),
        "face_sizes": sizes,
        "corner_uvs": np.concatenate([top_uv.reshape(-1, 2), quad_uv.reshape(-1, 2),
                                      bot_uv.reshape(-1, 2)]).astype(np.float32),
        "smooth": np.ones(len(sizes), bool),
        "corner_normals": None,
    }


def _sphere_object(segments, rings, shared_poles):
    """A mesh object in the current scene holding the sphere, corner normals computed."""
    import bpy

    mesh = tangent_fuzz.blender_mesh(uv_sphere_case(segments, rings, shared_poles), "bench_sphere")
    _ = mesh.corner_normals[0].vector  # computed now, outside every timing: both sides need them
    obj = bpy.data.objects.new("bench_sphere", mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


# --------------------------------------------------------------------------------------------------
# The two sides


def _bumplab_side(obj):
    from ..blender.tangents import compute_tangents_for_object

    compute_tangents_for_object(obj)


def _blender_side(obj):
    tangent_fuzz.oracle_tangents(obj.data)


SIDES = {"bumplab": _bumplab_side, "blender": _blender_side}


def _seconds(func, *args):
    """(wall, CPU of all threads) seconds of one call."""
    start, cpu = time.perf_counter(), time.process_time()
    func(*args)
    return time.perf_counter() - start, time.process_time() - cpu


def first_call(side, segments, rings, shared_poles):
    """(wall, CPU) seconds of one call of `side` in this (fresh) process, after building the mesh; BumpLab's
    modules are imported first, as registering the extension does before any click."""
    import bpy

    from ..blender import tangents  # noqa: F401

    bpy.ops.wm.read_factory_settings(use_empty=True)
    obj = _sphere_object(segments, rings, shared_poles)
    return _seconds(SIDES[side], obj)


def _fresh_process_seconds(side, segments, rings, shared_poles):
    """first_call in a new Python process with bpy (the venv's interpreter, or Blender in the background)."""
    import bpy

    package = __package__.rsplit(".", 1)[0]
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    code = (f"import sys, importlib, json; sys.path.insert(0, {os.path.dirname(root)!r}); import bpy; "
            f"m = importlib.import_module({os.path.basename(root)!r} + '.benchmarks.tangents'); "
            f"print('BENCH', json.dumps(m.first_call({side!r}, {segments}, {rings}, {shared_poles})))")
    if bpy.app.binary_path:
        command = [bpy.app.binary_path, "-b", "--factory-startup", "--python-expr", code]
    else:
        command = [sys.executable, "-c", code]
    done = subprocess.run(command, capture_output=True, text=True, timeout=3600)
    lines = [line for line in done.stdout.splitlines() if line.startswith("BENCH ")]
    if done.returncode != 0 or not lines:
        raise RuntimeError(f"{package}: the fresh process for {side} failed: {done.stderr[-2000:]}")
    return json.loads(lines[-1][len("BENCH "):])


def _core_memory(obj):
    """Peak bytes tracemalloc sees during mikktspace() on the object's arrays, with the two chains one after
    the other and side by side (on two threads; which one a call takes depends on the mesh and on whether a
    core is idle), and the output arrays' bytes."""
    from ..bake import tangents
    from ..blender.tangents import mesh_arrays

    arrays = mesh_arrays(obj.data)
    peaks = []
    choose = tangents._second_thread
    try:
        for side_by_side in (False, True):
            tangents._second_thread = lambda n_corners, on=side_by_side: on
            tracemalloc.start()
            tangent, signs = tangents.mikktspace(**arrays)
            peaks.append(tracemalloc.get_traced_memory()[1])
            tracemalloc.stop()
    finally:
        tangents._second_thread = choose
    return peaks, tangent.nbytes + signs.nbytes


def _warm(obj, repeat):
    for side in SIDES.values():
        side(obj)
    times = {name: [] for name in SIDES}
    for k in range(repeat):
        for name in (SIDES if k % 2 == 0 else reversed(list(SIDES))):
            times[name].append(_seconds(SIDES[name], obj))
    return times


def _medians(runs):
    """(median wall, median CPU) of (wall, CPU) pairs."""
    return statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)


def _report(label, runs):
    """One line: both sides' medians and ratios, wall and CPU, and every run; returns the wall ratio."""
    (ours_wall, ours_cpu), (theirs_wall, theirs_cpu) = (_medians(runs[name]) for name in SIDES)
    print(f"{'':>10} {label:>6}: bumplab {ours_wall * 1e3:8.1f} ms  blender {theirs_wall * 1e3:8.1f} ms  ratio "
          f"{ours_wall / theirs_wall:5.2f}  | CPU {ours_cpu * 1e3:8.1f} / {theirs_cpu * 1e3:8.1f} ms  ratio "
          f"{ours_cpu / theirs_cpu:5.2f}  (wall runs " + " ".join(f"{r[0] * 1e3:.0f}" for r in runs["bumplab"])
          + " | " + " ".join(f"{r[0] * 1e3:.0f}" for r in runs["blender"]) + ")", flush=True)
    return ours_wall / theirs_wall


def _speed(args) -> int:
    import bpy

    worst = 0.0
    for spec in args.spheres:
        segments, rings = (int(n) for n in spec.lower().split("x"))
        bpy.ops.wm.read_factory_settings(use_empty=True)
        obj = _sphere_object(segments, rings, args.shared_poles)
        corners = len(obj.data.loops)
        print(f"{spec:>10} {corners:>10,} corners", flush=True)
        repeat = args.repeat if corners < 2_000_000 else max(1, min(args.repeat, 3))
        worst = max(worst, _report("warm", _warm(obj, repeat)))
        peak, out_bytes = _core_memory(obj)
        bpy.ops.wm.read_factory_settings(use_empty=True)
        if args.first_calls:
            first = {name: [] for name in SIDES}
            for k in range(args.first_calls):
                for name in (SIDES if k % 2 == 0 else reversed(list(SIDES))):
                    first[name].append(_fresh_process_seconds(name, segments, rings, args.shared_poles))
            worst = max(worst, _report("first", first))
        print(f"{'':>10} memory: peak {peak[0] / 2**20:.1f} MiB = {peak[0] / out_bytes:.2f}x the output arrays "
              f"with the chains one after the other, {peak[1] / 2**20:.1f} MiB = {peak[1] / out_bytes:.2f}x side "
              f"by side", flush=True)
    print(f"targets: warm <= {WARM_TARGET}x at 512x256, warm and first call <= {TARGET}x at every size; "
          f"the command fails above {LIMIT}x (wall)")
    return 0 if worst <= LIMIT else 1


# --------------------------------------------------------------------------------------------------
# Fuzzing


def _fuzz(args) -> int:
    import bpy

    save_dir = args.save_dir or (REGRESSIONS if os.path.isdir(REGRESSIONS) else None)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    start = time.perf_counter()
    found = []
    features = {}
    clean = 0
    for seed in range(args.seed, args.seed + args.fuzz):
        # Every seed draws a hard case; every fifth also a clean one (the face-corner stages).
        kinds = [("random_case", tangent_fuzz.random_case)]
        if seed % 5 == 0:
            kinds.append(("random_clean_case", tangent_fuzz.random_clean_case))
            clean += 1
        for kind, make in kinds:
            case = make(seed)
            if kind == "random_case":
                for name, count in tangent_fuzz.case_features(case).items():
                    features[name] = features.get(name, 0) + bool(count)
            summary = tangent_fuzz.mismatch(case)
            if summary is None:
                continue
            small = tangent_fuzz.shrink(case, lambda c: tangent_fuzz.mismatch(c) is not None)
            found.append((seed, summary, small))
            note = (f"{kind}({seed}): {summary}; shrunk from {len(case['face_sizes'])} to "
                    f"{len(small['face_sizes'])} faces: {tangent_fuzz.mismatch(small)}")
            if save_dir:
                path = os.path.join(save_dir, f"fuzz_{kind}_{seed}.json")
                tangent_fuzz.save_case(path, small, note)
                note += f"; saved as {path}"
            print(note, flush=True)
        if (seed - args.seed + 1) % 1000 == 0:
            print(f"  {seed - args.seed + 1} seeds, {len(found)} mismatches", flush=True)
    print(f"{args.fuzz} random meshes (seeds {args.seed}..{args.seed + args.fuzz - 1}) and {clean} clean ones "
          f"against calc_tangents in {time.perf_counter() - start:.1f} s: {len(found)} mismatches")
    print("cases holding: " + ", ".join(f"{name} {count}" for name, count in features.items()))
    return 1 if found else 0


def run(args) -> int:
    return _fuzz(args) if args.fuzz else _speed(args)
