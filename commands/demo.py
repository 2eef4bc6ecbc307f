"""`bumplab demo`: the main job on an embedded default scene.

Generates the brick-and-rivet height map, builds the demo scene and renders a Cycles preview, then runs the
quick comparison of every technique against true displacement (`bumplab compare --quick`) into OUT/compare.
Exit status as for every command (`commands.arguments`); Ctrl+C stops before the next render (130).
"""

import time

from .arguments import BAD_ARGUMENT, FAILED, INTERRUPTED, fail, make_output_folder, output_folder_problem


def add_arguments(parser):
    parser.add_argument("--out", default="out/demo", help="output folder (default: out/demo)")
    parser.add_argument("--samples", type=int, default=16, help="Cycles samples per pixel (default: 16)")
    parser.add_argument("--resolution", type=int, nargs=2, default=(480, 270), metavar=("W", "H"))
    parser.add_argument("--map-size", type=int, default=1024, help="height map size in pixels (default: 1024)")
    parser.add_argument("--no-compare", action="store_true", help="only the preview, skip the comparison")


def _bad_argument(args):
    from ..bake.options import OptionError
    from ..props import check

    try:
        check("samples", args.samples, "--samples")
        check("resolution", args.resolution, "--resolution")
        check("map_size", args.map_size, "--map-size")
    except OptionError as error:
        return str(error)
    return output_folder_problem(args.out)


def run(args) -> int:
    from .. import interrupts

    try:
        with interrupts.deferred():
            problem = _bad_argument(args)
            if problem:
                return fail("demo", problem, BAD_ARGUMENT)
            return _demo(args)
    except KeyboardInterrupt:
        return fail("demo", "interrupted", INTERRUPTED)


def _demo(args) -> int:
    import bpy

    from ..errors import BumpLabError
    from ..scenes import demo

    started = time.perf_counter()
    try:
        out = make_output_folder(args.out)
        height_path = demo.write_height(out / "height.exr", args.map_size)
    except BumpLabError as error:
        return fail("demo", str(error), FAILED)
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

    compare_args = compare.parse_defaults(out=str(out / "compare"))
    return compare.run(compare_args)
