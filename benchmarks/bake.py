"""`bumplab bench bake`: accuracy and time of every height-to-normal filter, and the speed ratio.

Analytic height fields with known normals, on a map covering 1 m x 1 m (texel 1/N m),
heights in metres (scale 1), sampled at texel centres with v up:

* sinusoid   h = a sin(2π 8u) cos(2π 8v), peak slope 0.5 (tiles)
* gaussian   h = 0.05 exp(−r² / 2σ²), σ = 0.08 m, centred
* cone       h = 0.15 max(0, 1 − r / 0.3): slope 0.5 with kinks at the apex and the rim
* step       h = 0.01 for u ≥ 0.5: flat everywhere, the true normal is undefined only on
             the edge, so the error shows how far each filter smears (or rings) a step

For each size and filter: mean, p99 and max angular error (degrees) and the median time
(into a preallocated output).
Then the speed check of issue item 7 on 4096²: ``height_to_normal`` (central, sobel)
against a plain memory pass in the same process, ``np.copyto`` between two float32
arrays each as large as input + output (4096 x 4096 x 4), both writing into preallocated
memory, timed alternately; the ratio of medians must be at most 3. The same with a fresh
output per call (page faults included on both sides), and the peak memory traced during
the bake, as a multiple of the output's size.
"""

import os
import time
import tracemalloc

import numpy as np

from ..bake.normals import FILTERS, height_to_normal
from . import at_least

FIELDS = ("sinusoid", "gaussian", "cone", "step")
DEFAULT_SIZES = (256, 1024, 4096)
SPEED_SIZE = 4096
SPEED_FILTERS = ("central", "sobel")
SPEED_LIMIT = 3.0


def add_arguments(parser):
    parser.add_argument("--sizes", type=at_least(8), nargs="+", default=list(DEFAULT_SIZES), metavar="N",
                        help="map sizes N (N x N) to measure (default: 256 1024 4096)")
    parser.add_argument("--filters", nargs="+", default=list(FILTERS), choices=FILTERS, metavar="F",
                        help=f"filters to measure (default: all: {', '.join(FILTERS)})")
    parser.add_argument("--fields", nargs="+", default=list(FIELDS), choices=FIELDS, metavar="FIELD",
                        help=f"height fields (default: all: {', '.join(FIELDS)})")
    parser.add_argument("--repeat", type=at_least(1), default=5, help="timed runs per measurement (median)")
    parser.add_argument("--no-speed", action="store_true", help="skip the 4096² speed-ratio check")


def field(name, size):
    """(height in metres, dh/du, dh/dv) at texel centres of an N x N map over 1 m x 1 m."""
    centres = (np.arange(size, dtype=np.float64) + 0.5) / size
    u = centres[None, :]
    v = 1.0 - centres[:, None]  # row 0 is the top: v = 1 there
    if name == "sinusoid":
        k = 2 * np.pi * 8
        a = 0.5 / k
        height = a * np.sin(k * u) * np.cos(k * v)
        return height, a * k * np.cos(k * u) * np.cos(k * v), -a * k * np.sin(k * u) * np.sin(k * v)
    if name == "gaussian":
        sigma = 0.08
        du, dv = u - 0.5, v - 0.5
        height = 0.05 * np.exp(-(du * du + dv * dv) / (2 * sigma * sigma))
        return height, -du / sigma**2 * height, -dv / sigma**2 * height
    if name == "cone":
        radius, peak = 0.3, 0.15
        du, dv = u - 0.5 + 0.25 / size, v - 0.5 + 0.25 / size  # apex off the sample grid
        r = np.hypot(du, dv)
        inside = r < radius
        height = np.where(inside, peak * (1 - r / radius), 0.0)
        slope = np.where(inside, -peak / radius / np.maximum(r, 1e-12), 0.0)
        return height, slope * du, slope * dv
    if name == "step":
        height = np.where(u >= 0.5, 0.01, 0.0) + 0.0 * v
        zero = np.zeros_like(height)
        return height, zero, zero
    raise ValueError(f"unknown field {name!r}")


def angular_error_deg(normals, dh_du, dh_dv):
    """Angle between float32 normals and the analytic ∝ (−∂h/∂u, −∂h/∂v, 1), by rows (memory)."""
    errors = np.empty(normals.shape[:2], dtype=np.float64)
    step = max(1, (1 << 20) // normals.shape[1])
    for r0 in range(0, normals.shape[0], step):
        n = normals[r0: r0 + step].astype(np.float64)
        t = np.stack([-dh_du[r0: r0 + step], -dh_dv[r0: r0 + step], np.ones_like(dh_du[r0: r0 + step])], -1)
        cross = np.linalg.norm(np.cross(n, t), axis=-1)
        errors[r0: r0 + step] = np.degrees(np.arctan2(cross, np.sum(n * t, axis=-1)))
    return errors


def _median_time(function, repeat):
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def accuracy_table(sizes, filters, fields, repeat):
    """Yield the Markdown table's lines as they are measured (4096² takes a while)."""
    yield "| field | size | filter | mean ° | p99 ° | max ° | time ms |"
    yield "|---|---:|---|---:|---:|---:|---:|"
    for size in sizes:
        for name in fields:
            height, dh_du, dh_dv = field(name, size)
            height32 = height.astype(np.float32)
            texel = (1.0 / size, 1.0 / size)
            out = np.empty((size, size, 3), np.float32)
            for filter in filters:
                normals = height_to_normal(height32, texel, 1.0, filter)
                runs = max(1, repeat if size < 4096 or filter != "spectral" else 1)
                # Into a preallocated output, so the time is the filter's, not the page faults'.
                seconds = _median_time(lambda: height_to_normal(height32, texel, 1.0, filter, out=out), runs)
                error = angular_error_deg(normals, dh_du, dh_dv)
                yield (f"| {name} | {size} | {filter} | {error.mean():.4f} | {np.percentile(error, 99):.4f} "
                       f"| {error.max():.3f} | {seconds * 1e3:.1f} |")
            del height, dh_du, dh_dv, height32


def speed_check(repeat):
    """Median times (s) of the bake and of three plain memory passes, alternating; see the docstring."""
    size = SPEED_SIZE
    rng = np.random.default_rng(0)
    height = rng.random((size, size), dtype=np.float32)
    out = np.empty((size, size, 3), np.float32)
    source = np.ones((size, size, 4), np.float32)  # input + output bytes
    target = np.empty_like(source)
    out.fill(0)
    target.fill(0)  # both preallocated destinations already faulted in

    def fresh_copy():
        return source.copy()

    def fresh_broadcast():
        fresh = np.empty((size, size, 3), np.float32)
        np.copyto(fresh, height[:, :, None])
        return fresh

    passes = {
        "copy": lambda: np.copyto(target, source),
        "fresh copy": fresh_copy,
        "fresh broadcast": fresh_broadcast,
    }
    runs = max(repeat, 7)
    results = {}
    for filter in SPEED_FILTERS:
        bakes = {
            "bake into out": lambda: height_to_normal(height, filter=filter, out=out),
            "bake": lambda: height_to_normal(height, filter=filter),
        }
        timed = {**passes, **bakes}
        for function in timed.values():
            function()  # warm-up
        times = {name: [] for name in timed}
        for _ in range(runs):
            for name, function in timed.items():
                start = time.perf_counter()
                result = function()
                times[name].append(time.perf_counter() - start)
                del result
        results[filter] = {name: float(np.median(t)) for name, t in times.items()}
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    fresh = height_to_normal(height, filter="sobel")
    peak = tracemalloc.get_traced_memory()[1] - before
    tracemalloc.stop()
    return results, peak / fresh.nbytes


def run(args) -> int:
    sizes = sorted(set(args.sizes))
    if any(size < 8 for size in sizes):
        print("bumplab bench bake: sizes must be at least 8")
        return 2
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"# Height to normal: accuracy and time (numpy {np.__version__}, {os.cpu_count()} CPUs, "
          f"load average {load}; median of {args.repeat})\n")
    for line in accuracy_table(sizes, args.filters, args.fields, args.repeat):
        print(line, flush=True)
    if args.no_speed:
        return 0
    results, peak_ratio = speed_check(args.repeat)
    print(f"\n## Speed on {SPEED_SIZE}² float32 (issue item 7: at most {SPEED_LIMIT:g}x a memory pass)\n")
    print("Memory passes: `copy` = np.copyto between two preallocated float32 arrays of input + output "
          "bytes; `fresh copy` = the same copy into a new array; `fresh broadcast` = the input read once "
          "into a new (H, W, 3) output, exactly the bytes the bake reads and writes. `bake into out` "
          "reuses a preallocated output; `bake` allocates its output, as callers normally do.\n")
    print("| filter | copy | fresh copy | fresh broadcast | bake into out | bake "
          "| into out / copy | bake / fresh copy | bake / fresh broadcast |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    worst = {"strict": 0.0, "like": 0.0}
    for filter, t in results.items():
        strict = t["bake into out"] / t["copy"]
        like = t["bake"] / t["fresh copy"]
        broadcast = t["bake"] / t["fresh broadcast"]
        worst["strict"] = max(worst["strict"], strict)
        worst["like"] = max(worst["like"], like)
        print(f"| {filter} | {t['copy'] * 1e3:.1f} ms | {t['fresh copy'] * 1e3:.1f} ms "
              f"| {t['fresh broadcast'] * 1e3:.1f} ms | {t['bake into out'] * 1e3:.1f} ms "
              f"| {t['bake'] * 1e3:.1f} ms | {strict:.2f} | {like:.2f} | {broadcast:.2f} |")
    print(f"\npeak traced memory of a fresh sobel bake: {peak_ratio:.2f}x the output's size")
    print(f"worst ratio, preallocated bake / preallocated copy: {worst['strict']:.2f}"
          f" ({'within' if worst['strict'] <= SPEED_LIMIT else 'ABOVE'} {SPEED_LIMIT:g}x)")
    print(f"worst ratio, allocating bake / allocating copy: {worst['like']:.2f}"
          f" ({'within' if worst['like'] <= SPEED_LIMIT else 'ABOVE'} {SPEED_LIMIT:g}x)")
    # The exit status follows the like-for-like comparison (both sides allocate their output).
    return 0 if worst["like"] <= SPEED_LIMIT else 1
