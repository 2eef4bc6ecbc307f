"""`bumplab demo`: the main job on an embedded default scene.

Generates the brick-and-rivet height map, builds the demo scene and renders a Cycles preview, then runs the
quick comparison of every technique against true displacement (`bumplab compare --quick`) into OUT/compare.
"""

import time
from pathlib import Path


def add_arguments(parser):
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default: out/demo)")
    parser.add_argument("--samples", type=int, default=16, help="Cycles samples per pixel (default: 16)")
    parser.add_argument("--resolution", type=int, nargs=2, default=(480, 270), metavar=("W", "H"))
    parser.add_argument("--map-size", type=int, default=1024, help="height map size in pixels (default: 1024)")
    parser.add_argument("--no-compare", action="store_true", help="only the preview, skip the comparison")


def run(args) -> int:
    import sys

    import bpy

    from ..errors import BumpLabError
    from ..scenes import demo

    started = time.perf_counter()
    out = args.out.resolve()
    try:
        height_path = demo.write_height(out / "height.exr", args.map_size)  # makes `out` too
    except BumpLabError as error:
        print(f"bumplab demo: {error}", file=sys.stderr)
        return 1
    scene = demo.build(height_path, resolution=tuple(args.resolution), samples=args.samples)
    preview = demo.render_still(scene, out / "preview.png")
    blend_path = out / "demo.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend_path), check_existing=False, copy=True)
    print(f"height map: {height_path}")
    print(f"scene:      {blend_path}")
    print(f"preview:    {preview}  ({time.perf_counter() - started:.1f} s)")
    if args.no_compare:
        return 0
    from . import compare

    compare_args = compare.parse_defaults(out=out / "compare")
    return compare.run(compare_args)
