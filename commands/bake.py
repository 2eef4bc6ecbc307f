"""`bumplab bake INPUT... -o OUT`: height maps to tangent-space normal maps, without Blender.

Imports only numpy and OpenImageIO (through `bake/`), so it starts fast; only ``--blend FILE``
needs bpy: it opens the file and adds a job for the height images BumpLab's setups there use
(`shading.height_sources`), each at its setup's scale and its object's texel size.
INPUTs are image files, folders (searched recursively, ``--pattern`` filters, the layout
mirrored under OUT) and job files (``.toml``/``.json``, see `bake.batch.read_job_file`).
Each input is read as a height (luminance, or ``--channel``), turned into normals with
`bake.normals.height_to_normal` and written atomically with the bake parameters, the
source's SHA-256 and every option in its metadata; an output whose record matches is
skipped (``--force`` rebuilds). ``--jobs N`` bakes in N processes, byte-identical to one.
``--slice K/N`` bakes slice K of N of the planned batch (see `bake.batch.take_slice`).

Output: failures on stderr as ``bumplab bake: PATH: REASON``; progress (a bar on a
terminal, else one line per item) on stdout, or on stderr with ``--json``, none with
``--quiet``. The last line on stdout is ``N baked, N skipped, N failed``. With ``--json``
stdout holds one JSON object per item (``source``, ``target``, ``status`` = baked /
skipped / failed, ``reason`` when failed, ``size`` [w, h] and ``texel_size`` [sx, sy] in metres
when baked, ``seconds``) in
completion order, then ``{"summary": {"baked": N, "skipped": N, "failed": N}}``, and the
plain summary line goes last on stderr. Exit status: 0, 1 if any input failed (the
others are still written), 2 for bad arguments, refused in one line before anything is
written (a value outside its `bake.options` range, an output that would overwrite an input
or fall outside its folder, an output folder under a file or not writable), 130 when
interrupted (Ctrl+C, SIGTERM; nothing partial is left, a re-run completes the batch).
"""

import json
import os
import sys
import tempfile
from contextlib import contextmanager

from ..bake import batch, options
from ..progress import TerminalProgress

DEFAULT_SCALE = options.SCALE.default


def add_arguments(parser):
    parser.add_argument(
        "heights", nargs="*", metavar="INPUT",
        help="height map image(s) (PNG, TIFF, EXR), folders (searched recursively) or job files (.toml, .json)",
    )
    parser.add_argument(
        "-o", "--output", metavar="OUT",
        help="output file for one input image, or a folder (created if missing) for any number of inputs; "
             "in a folder each map is named by --name; required unless job files set 'output'",
    )
    parser.add_argument(
        "--name", metavar="PATTERN",
        help="output name pattern in a folder: {stem}, {name} (source file name), {ext} (.png for 8/16-bit, "
             ".exr for half/float) (default: {stem}_normal{ext})",
    )
    parser.add_argument(
        "--pattern", action="append", metavar="GLOB",
        help="only files matching this glob in folders (on the name, or the relative path if it has a /); "
             "repeatable (default: *.png *.tif *.tiff *.exr)",
    )
    parser.add_argument("--filter", default=options.FILTER.default, choices=options.FILTER.choices,
                        help=f"derivative filter (default: {options.FILTER.default})")
    parser.add_argument(
        "--scale", type=float,
        help=f"height in metres of a height value of 1, {options.SCALE.valid}; negative: a value of 1 is "
             f"that deep, 0 bakes a flat map (default: {DEFAULT_SCALE}; with --blend, each setup's own)",
    )
    parser.add_argument(
        "--texel-size", type=float, nargs="+", metavar=("SX", "SY"),
        help=f"world size of one texel in metres along u and v (SY defaults to SX), each "
             f"{options.TEXEL_SIZE.valid}; default: the map covers 1 m x 1 m, i.e. 1/width by 1/height",
    )
    parser.add_argument(
        "--convention", default="opengl", type=str.lower, choices=batch.CONVENTIONS,
        help="green channel: opengl (Y+, Blender) or directx (Y-) (default: opengl)",
    )
    parser.add_argument("--no-wrap", action="store_true", help="clamp at the border instead of tiling")
    parser.add_argument(
        "--depth", type=str.lower, choices=batch.DEPTHS,
        help="8/16-bit integer (PNG/TIFF, n*0.5+0.5) or half/float EXR (raw normals); "
             "default: half for .exr outputs, else 16",
    )
    parser.add_argument("--channel", metavar="NAME", help="use this channel as the height instead of luminance")
    parser.add_argument(
        "--blend", metavar="FILE.blend",
        help="also bake every height image a BumpLab material or modifier in this file uses, at that setup's "
             "height scale and its object's texel size, beside the blend file (or into -o); needs bpy",
    )
    parser.add_argument("--force", action="store_true", help="rebuild outputs that are up to date")
    parser.add_argument(
        "-j", "--jobs", type=int, default=min(os.cpu_count() or 1, options.JOBS.maximum), metavar="N",
        help=f"parallel worker processes, {options.JOBS.valid} (default: the number of cores, "
             f"{os.cpu_count() or 1})",
    )
    parser.add_argument(
        "--slice", metavar="K/N",
        help="bake only slice K of N (K from 1 to N) of the whole batch; the N slices are disjoint, cover "
             "the batch and are the same on every machine (for a render farm: one slice per task)",
    )
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress; only failures and the summary")
    parser.add_argument("--json", action="store_true", help="one JSON object per item on stdout, then a summary object")


def run(args) -> int:
    if not args.heights and not args.blend:
        print("bumplab bake: give at least one INPUT or --blend FILE.blend", file=sys.stderr)
        return 2
    scale = DEFAULT_SCALE if args.scale is None else args.scale
    defaults = {"filter": args.filter, "scale": scale, "texel_size": args.texel_size,
                "convention": args.convention, "wrap": not args.no_wrap, "depth": args.depth,
                "channel": args.channel}
    try:
        # Validated first: a bad --slice, --jobs or -o is a usage error even when the inputs are bad too.
        part = batch.parse_slice(args.slice) if args.slice is not None else None
        batch.checked(options.JOBS, args.jobs)
        if args.output is not None:
            batch.checked(options.OUTPUT, args.output)
        batch.canonical_options(defaults)  # before a blend file is opened or a folder searched
        with _blend_inputs(args) as (inputs, output, unreadable):
            # Inside the context: packed images are sources in its scratch folder until the bake ends.
            items = batch.plan(inputs, output, defaults, names=args.name, patterns=args.pattern) if inputs else []
            if part:
                items = batch.take_slice(items, *part)
            return _bake(args, items, unreadable)
    except batch.BatchError as exc:
        print(f"bumplab bake: {exc}", file=sys.stderr)
        return 2


def _bake(args, items, unreadable):
    progress = TerminalProgress(len(items), stream=sys.stderr if args.json else sys.stdout, quiet=args.quiet)
    counts = {"baked": 0, "skipped": 0, "failed": len(unreadable)}
    for name, reason in unreadable:
        sys.stderr.write(f"bumplab bake: {args.blend}: image '{name}': {reason}\n")

    def on_result(result):
        counts[result["status"]] += 1
        if result["status"] == "failed":
            if progress.is_tty and not progress.quiet:
                progress.stream.write("\r\x1b[2K")
            # One write per line: an interrupt between two writes must not leave half a line.
            sys.stderr.write(f"bumplab bake: {result['source']}: {result['reason']}\n")
            sys.stderr.flush()
        if args.json:
            sys.stdout.write(json.dumps(result, sort_keys=True) + "\n")
            sys.stdout.flush()
        progress.advance(_label(result, items_by_target[result["target"]]))

    items_by_target = {item["target"]: item for item in items}
    interrupted = False
    try:
        batch.run(items, jobs=args.jobs, force=args.force, on_result=on_result)
    except KeyboardInterrupt:
        interrupted = True
        if progress.is_tty and not progress.quiet:
            progress.stream.write("\n")
        print("bumplab bake: interrupted; outputs written so far are complete, a re-run bakes the rest",
              file=sys.stderr)
    summary = f"{counts['baked']} baked, {counts['skipped']} skipped, {counts['failed']} failed"
    if args.json:
        print(json.dumps({"summary": counts}), flush=True)
        print(summary, file=sys.stderr, flush=True)
    else:
        print(summary, flush=True)
    if interrupted:
        return 130
    return 1 if counts["failed"] else 0


@contextmanager
def _blend_inputs(args):
    """(inputs, output folder, [(image, reason)] that cannot be baked): the command line's, plus with --blend a
    job file for the blend's height images in a scratch folder that lives as long as the context."""
    if not args.blend:
        yield args.heights, args.output, []
        return
    from .blend_file import open_blend

    blend = os.path.abspath(args.blend)
    if not os.path.isfile(blend):
        raise batch.BatchError(f"{args.blend}: no such blend file")
    try:
        _, error = open_blend(blend)
    except ImportError:
        raise batch.BatchError("--blend needs Blender: run `blender -b --command bumplab bake --blend ...` "
                               "or use a Python with the bpy module") from None
    if error:
        raise batch.BatchError(error)
    from ..setup.height_sources import blend_job

    with tempfile.TemporaryDirectory(prefix=".bumplab-blend-") as scratch:
        job, unreadable = blend_job(scratch, scale=args.scale, texel=args.texel_size)
        job["output"] = os.path.abspath(args.output) if args.output else os.path.dirname(blend)
        inputs = list(args.heights)
        if job["inputs"]:
            job_path = os.path.join(scratch, "blend_job.json")
            with open(job_path, "w", encoding="utf-8") as handle:
                json.dump(job, handle)
            inputs.append(job_path)
        elif not inputs and not unreadable:
            raise batch.BatchError(f"{args.blend}: no BumpLab material or modifier uses a height image")
        yield inputs, args.output or (job["output"] if args.heights else None), unreadable


def _label(result, item):
    status = result["status"]
    if status != "baked":
        return f"{result['target']}: {status}"
    options = item["options"]
    cols, rows = result["size"]
    texel = result["texel_size"]
    return (f"{result['target']}: {cols}x{rows} {options['filter']}, scale {options['scale']:g} m, "
            f"texel {texel[0]:.4g} x {texel[1]:.4g} m, {options['depth']}")
