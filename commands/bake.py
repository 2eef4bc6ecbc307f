"""`bumplab bake HEIGHT... -o OUT`: height maps to tangent-space normal maps, without Blender.

Imports only numpy and OpenImageIO (through `bake/`), never bpy, so it starts fast.
Each input is read as a height (luminance, or ``--channel``), turned into normals with
`bake.normals.height_to_normal` and written atomically with the bake parameters in its
metadata. Failures name the file and the reason; the exit status is 1 if any input
failed (the others are still written), 2 for bad arguments.
"""

import os
import sys

from ..bake.images import ImageError, read_height, write_normal_map
from ..bake.normals import FILTERS, NormalMapError, height_to_normal

DEFAULT_SCALE = 0.02
INTEGER_EXTENSIONS = (".png", ".tif", ".tiff")
FLOAT_EXTENSIONS = (".exr",)
DEPTH_CHOICES = ("8", "16", "half", "float")


def add_arguments(parser):
    parser.add_argument("heights", nargs="+", metavar="HEIGHT", help="height map image(s): PNG, TIFF, EXR")
    parser.add_argument(
        "-o", "--output", required=True, metavar="OUT",
        help="output file for one input, or a folder (created if missing) for any number of inputs; "
             "in a folder each map is written as <name>_normal.png (8/16-bit) or .exr (half/float)",
    )
    parser.add_argument("--filter", default="sobel", choices=FILTERS, help="derivative filter (default: sobel)")
    parser.add_argument(
        "--scale", type=float, default=DEFAULT_SCALE,
        help=f"height in metres of a height value of 1 (default: {DEFAULT_SCALE})",
    )
    parser.add_argument(
        "--texel-size", type=float, nargs="+", metavar=("SX", "SY"),
        help="world size of one texel in metres along u and v (SY defaults to SX); "
             "default: the map covers 1 m x 1 m, i.e. 1/width by 1/height",
    )
    parser.add_argument(
        "--convention", default="opengl", type=str.lower, choices=("opengl", "directx"),
        help="green channel: opengl (Y+, Blender) or directx (Y-) (default: opengl)",
    )
    parser.add_argument("--no-wrap", action="store_true", help="clamp at the border instead of tiling")
    parser.add_argument(
        "--depth", type=str.lower, choices=DEPTH_CHOICES,
        help="8/16-bit integer (PNG/TIFF, n*0.5+0.5) or half/float EXR (raw normals); "
             "default: half for .exr outputs, else 16",
    )
    parser.add_argument("--channel", metavar="NAME", help="use this channel as the height instead of luminance")


class _UsageError(Exception):
    pass


def run(args) -> int:
    try:
        jobs = _plan(args)
    except _UsageError as exc:
        print(f"bumplab bake: {exc}", file=sys.stderr)
        return 2
    failures = 0
    for source, target, depth in jobs:
        try:
            _bake_one(args, source, target, depth)
        except (ImageError, NormalMapError) as exc:
            failures += 1
            text = str(exc) if isinstance(exc, ImageError) else f"{source}: {exc}"
            print(f"bumplab bake: {text}", file=sys.stderr)
    if failures:
        print(f"bumplab bake: {failures} of {len(jobs)} failed", file=sys.stderr)
        return 1
    return 0


def _texel_size(args, width, height):
    if not args.texel_size:
        return (1.0 / width, 1.0 / height)
    return (args.texel_size[0], args.texel_size[-1])


def _plan(args):
    if args.texel_size is not None:
        if len(args.texel_size) > 2:
            raise _UsageError("--texel-size takes one or two values (SX [SY])")
        if any(not value > 0 for value in args.texel_size):
            raise _UsageError(f"--texel-size must be positive, got {args.texel_size}")
    if args.filter == "spectral" and args.no_wrap:
        raise _UsageError("--filter spectral needs a tiling map; drop --no-wrap or choose another filter")
    output = args.output
    to_folder = (
        len(args.heights) > 1
        or os.path.isdir(output)
        or output.endswith(("/", os.sep))
        or not os.path.splitext(output)[1]
    )
    jobs = []
    if to_folder:
        if os.path.exists(output) and not os.path.isdir(output):
            raise _UsageError(f"{output}: -o must be a folder when baking {len(args.heights)} maps")
        depth = args.depth or "16"
        extension = ".exr" if depth in ("half", "float") else ".png"
        for source in args.heights:
            stem = os.path.splitext(os.path.basename(source))[0]
            jobs.append((source, os.path.join(output, f"{stem}_normal{extension}"), depth))
        targets = [target for _, target, _ in jobs]
        duplicates = sorted({t for t in targets if targets.count(t) > 1})
        if duplicates:
            raise _UsageError(f"inputs with the same name would overwrite {', '.join(duplicates)}")
    else:
        extension = os.path.splitext(output)[1].lower()
        depth = args.depth or ("half" if extension in FLOAT_EXTENSIONS else "16")
        jobs.append((args.heights[0], output, depth))
    for source, target, depth in jobs:
        extension = os.path.splitext(target)[1].lower()
        if depth in ("8", "16") and extension not in INTEGER_EXTENSIONS:
            raise _UsageError(f"{target}: {depth}-bit needs a .png or .tif output")
        if depth in ("half", "float") and extension not in FLOAT_EXTENSIONS:
            raise _UsageError(f"{target}: {depth} needs an .exr output")
        if os.path.abspath(source) == os.path.abspath(target):
            raise _UsageError(f"{target}: the output would overwrite its input")
    if to_folder:
        os.makedirs(output, exist_ok=True)
    return jobs


def _bake_one(args, source, target, depth):
    height = read_height(source, channel=args.channel)
    rows, cols = height.shape
    texel = _texel_size(args, cols, rows)
    normals = height_to_normal(
        height, texel_size=texel, scale=args.scale, filter=args.filter,
        wrap=not args.no_wrap, convention=args.convention.upper(),
    )
    metadata = {
        "source": os.path.basename(source),
        "channel": args.channel or "luminance",
        "filter": args.filter,
        "scale": args.scale,
        "texel_size": list(texel),
        "convention": args.convention.upper(),
        "wrap": not args.no_wrap,
        "encoding": "n*0.5+0.5" if depth in ("8", "16") else "raw",
    }
    write_normal_map(target, normals, depth=depth, metadata=metadata)
    print(f"{target}: {cols}x{rows} {args.filter}, scale {args.scale:g} m, "
          f"texel {texel[0]:.4g} x {texel[1]:.4g} m, {depth}")
