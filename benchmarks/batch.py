"""`bumplab bench batch`: a batch of N generated height maps, serial against --jobs 2, first run and re-run.

Generates N maps (16-bit PNG, default 50 at 1024²) in a temporary folder, then for each job count bakes the
whole folder into an empty output folder (first run) and again into the same folder (re-run: every output up
to date, so only hashing and metadata reads remain), each through `bake.batch` exactly as `bumplab bake`
does. The job counts alternate over the repeats so machine noise hits both alike; the table gives medians
and the ratios that matter: parallel over serial, re-run over first run. The outputs of every job count are
compared byte for byte.
"""

import os
import shutil
import statistics
import tempfile
import time

import numpy as np

from ..bake import batch
from ..bake.images import write_image
from . import at_least


def add_arguments(parser):
    parser.add_argument("--maps", type=at_least(1), default=50, metavar="N", help="number of maps (default: 50)")
    parser.add_argument("--size", type=at_least(8), default=1024, metavar="PX", help="map size PX x PX (default: 1024)")
    parser.add_argument("--jobs", type=at_least(1), nargs="+", default=[1, 2], metavar="N",
                        help="job counts to compare (default: 1 2)")
    parser.add_argument("--repeats", type=at_least(1), default=3, metavar="N", help="runs per job count (default: 3)")


def _generate(folder, count, size):
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:size, 0:size] / size
    for k in range(count):
        field = 0.5 + 0.25 * np.sin(2 * np.pi * (k % 7 + 1) * xx) * np.cos(2 * np.pi * (k % 5 + 1) * yy)
        field = field + 0.05 * rng.random((size, size))
        write_image(os.path.join(folder, f"h{k:03d}.png"), field[:, :, None].astype(np.float32), depth="16")


def _timed_run(items, jobs):
    counts = {"baked": 0, "skipped": 0, "failed": 0}

    def count(result):
        counts[result["status"]] += 1

    start = time.perf_counter()
    batch.run(items, jobs=jobs, on_result=count)
    return time.perf_counter() - start, counts


def _snapshot(folder):
    return {name: open(os.path.join(folder, name), "rb").read() for name in sorted(os.listdir(folder))}


def run(args) -> int:
    if args.maps < 1 or args.size < 8 or args.repeats < 1 or min(args.jobs) < 1:
        print("bumplab bench batch: --maps, --repeats and --jobs must be at least 1, --size at least 8")
        return 2
    with tempfile.TemporaryDirectory(prefix="bumplab-bench-batch-") as root:
        source = os.path.join(root, "in")
        os.makedirs(source)
        print(f"generating {args.maps} height maps of {args.size}x{args.size} (16-bit PNG) ...", flush=True)
        _generate(source, args.maps, args.size)
        first = {jobs: [] for jobs in args.jobs}
        again = {jobs: [] for jobs in args.jobs}
        outputs = {}
        for repeat in range(args.repeats):
            for jobs in args.jobs if repeat % 2 == 0 else args.jobs[::-1]:
                out = os.path.join(root, f"out{jobs}")
                shutil.rmtree(out, ignore_errors=True)
                items = batch.plan([source], out, {"filter": "sobel", "scale": 0.02})
                seconds, counts = _timed_run(items, jobs)
                assert counts == {"baked": args.maps, "skipped": 0, "failed": 0}, counts
                first[jobs].append(seconds)
                seconds, counts = _timed_run(items, jobs)
                assert counts == {"baked": 0, "skipped": args.maps, "failed": 0}, counts
                again[jobs].append(seconds)
                print(f"  run {repeat + 1}, --jobs {jobs}: first {first[jobs][-1]:.2f} s, "
                      f"re-run {again[jobs][-1]:.3f} s", flush=True)
                if jobs not in outputs:
                    outputs[jobs] = _snapshot(out)
        reference = outputs[args.jobs[0]]
        identical = all(snapshot == reference for snapshot in outputs.values())

    serial = statistics.median(first[args.jobs[0]])
    print(f"\n{args.maps} maps of {args.size}x{args.size}, sobel, 16-bit PNG in and out, median of {args.repeats} "
          f"on {os.cpu_count()} cores:")
    print("| --jobs | first run | re-run | re-run / first | first / serial first |")
    print("| --- | --- | --- | --- | --- |")
    for jobs in args.jobs:
        a, b = statistics.median(first[jobs]), statistics.median(again[jobs])
        print(f"| {jobs} | {a:.2f} s | {b:.3f} s | {100 * b / a:.1f} % | {a / serial:.2f}× |")
    print(f"outputs byte-identical across job counts: {'yes' if identical else 'NO'}")
    return 0 if identical else 1
