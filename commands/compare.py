"""`bumplab compare [SCENE.blend] --out DIR`: every technique against a true-displacement reference.

Exit status (see `commands.arguments`): 0, 1 when the comparison fails, 2 for a bad argument, 130 when
interrupted: Ctrl+C or SIGTERM stops before the next render (`interrupts`), every entry in OUT/cache is
complete, and a re-run renders only what is not cached yet.
"""

from pathlib import Path

from .arguments import BAD_ARGUMENT, FAILED, INTERRUPTED, fail, make_output_folder, output_folder_problem

QUICK = {"samples": 16, "resolution": (192, 144), "start_level": 6}
FULL = {"samples": 32, "resolution": (320, 240), "start_level": 6}


def add_arguments(parser):
    parser.add_argument("blend", nargs="?", type=Path,
                        help="blend file to compare in (default: BumpLab's built-in comparison scene)")
    parser.add_argument("--out", default="out/compare", help="report folder (default: out/compare)")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true", help="a short sweep at low resolution (default)")
    mode.add_argument("--full", action="store_true", help="the whole sweep: every normal-map size and filter, "
                                                          "POM steps 4-64 with and without refinement, every level")
    parser.add_argument("--techniques", nargs="+", metavar="T", help="limit to these techniques "
                        "(BUMP NORMAL PARALLAX POM DISPLACEMENT)")
    parser.add_argument("--samples", type=int, help="Cycles samples per pixel (1 to 4096)")
    parser.add_argument("--resolution", type=int, nargs=2, metavar=("W", "H"), help="render size (16 to 4096 px)")
    parser.add_argument("--object", help="object to compare on (blend files; default: the active mesh)")
    parser.add_argument("--max-level", type=int, default=9,
                        help=f"highest subdivision level tried for the reference (above the start level, "
                             f"{QUICK['start_level']}; default 9)")


def parse_defaults(**overrides):
    """The arguments of a plain `bumplab compare` (quick, built-in scene), with `overrides`."""
    import argparse

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args([])
    for name, value in overrides.items():
        setattr(args, name, value)
    return args


def _builtin_scene(out):
    import bpy

    from ..bake.heightfields import bricks_and_rivets
    from ..bake.images import write_image
    from ..scenes import compare as compare_scene

    bpy.ops.wm.read_factory_settings(use_empty=True)
    height_path = out / "height.exr"
    write_image(height_path, bricks_and_rivets(256, rows=4, bricks_per_row=2)[..., None], depth="float")
    scene, tile, image = compare_scene.build(height_path)
    return scene, tile, image, compare_scene.HEIGHT_SCALE, compare_scene.cameras(scene)


def _blend_scene(path, object_name):
    import bpy

    from ..errors import CompareError
    from ..props import check
    from .blend_file import open_blend

    path, error = open_blend(path)
    if error:
        raise CompareError(error)
    scene = bpy.context.scene
    obj = bpy.data.objects.get(object_name) if object_name else bpy.context.view_layer.objects.active
    if obj is None or obj.type != 'MESH':
        raise CompareError(f"{path}: no mesh object {object_name!r}" if object_name else
                           f"{path}: no active mesh object (pass --object NAME)")
    image = scene.bumplab.height_image
    if image is None:
        raise CompareError(f"{path}: the scene has no BumpLab height image (set it in the BumpLab panel)")
    try:
        check("height_scale", scene.bumplab.height_scale, "the scene's height scale")
    except ValueError as error:
        raise CompareError(f"{path}: {error}") from None
    return scene, obj, image, scene.bumplab.height_scale, None


def _bad_argument(args, settings):
    """The first bad argument, as one line, or None."""
    from ..bake.options import OptionError
    from ..comparison.runner import TECHNIQUES
    from ..props import check
    from .blend_file import missing_blend

    unknown = sorted({t.upper() for t in args.techniques or ()} - set(TECHNIQUES))
    if unknown:
        return f"unknown technique(s) {', '.join(unknown)}; choose from {' '.join(TECHNIQUES)}"
    try:
        if args.samples is not None:
            check("samples", args.samples, "--samples")
        if args.resolution is not None:
            check("resolution", args.resolution, "--resolution")
    except OptionError as error:
        return str(error)
    if args.max_level <= settings["start_level"]:
        return (f"--max-level must be above the start level {settings['start_level']} (the reference search "
                f"compares each level with the one below it), got {args.max_level}")
    if args.blend is not None and missing_blend(args.blend):
        return missing_blend(args.blend)
    return output_folder_problem(args.out)


def run(args) -> int:
    import sys

    from .. import interrupts

    settings = FULL if args.full else QUICK
    try:
        with interrupts.deferred(on_signal=lambda _signum: print(
                "bumplab compare: interrupted; stopping before the next render", file=sys.stderr, flush=True)):
            problem = _bad_argument(args, settings)
            if problem:
                return fail("compare", problem, BAD_ARGUMENT)
            return _compare(args, settings)
    except KeyboardInterrupt:
        return fail("compare", f"interrupted; every render cached in {Path(args.out) / 'cache'} is complete, "
                               "a re-run resumes from them", INTERRUPTED)


def _compare(args, settings) -> int:
    from ..cli import extension_registered
    from ..comparison.runner import compare
    from ..errors import BumpLabError

    try:
        out = make_output_folder(args.out)
        with extension_registered():
            if args.blend is not None:
                scene, obj, image, scale, cameras = _blend_scene(args.blend, args.object)
            else:
                scene, obj, image, scale, cameras = _builtin_scene(out)
            compared = compare(scene, obj, image, scale, str(out),
                               samples=settings["samples"] if args.samples is None else args.samples,
                               resolution=tuple(args.resolution or settings["resolution"]), full=args.full,
                               techniques=args.techniques, start_level=settings["start_level"],
                               max_level=args.max_level, cameras=cameras)
    except BumpLabError as error:
        return fail("compare", str(error), FAILED)
    print(f"rendered {compared.rendered} view(s); report: {compared.report_md}")
    return 0
