"""`bumplab compare [SCENE.blend] --out DIR`: every technique against a true-displacement reference."""

from pathlib import Path

QUICK = {"samples": 16, "resolution": (192, 144), "start_level": 6}
FULL = {"samples": 32, "resolution": (320, 240), "start_level": 6}


def add_arguments(parser):
    parser.add_argument("blend", nargs="?", type=Path,
                        help="blend file to compare in (default: BumpLab's built-in comparison scene)")
    parser.add_argument("--out", type=Path, default=Path("out/compare"), help="report folder (default: out/compare)")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true", help="a short sweep at low resolution (default)")
    mode.add_argument("--full", action="store_true", help="the whole sweep: every normal-map size and filter, "
                                                          "POM steps 4-64 with and without refinement, every level")
    parser.add_argument("--techniques", nargs="+", metavar="T", help="limit to these techniques "
                        "(BUMP NORMAL PARALLAX POM DISPLACEMENT)")
    parser.add_argument("--samples", type=int, help="Cycles samples per pixel")
    parser.add_argument("--resolution", type=int, nargs=2, metavar=("W", "H"))
    parser.add_argument("--object", help="object to compare on (blend files; default: the active mesh)")
    parser.add_argument("--max-level", type=int, default=9, help="highest subdivision level tried for the reference")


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

    bpy.ops.wm.open_mainfile(filepath=str(path))
    scene = bpy.context.scene
    obj = bpy.data.objects.get(object_name) if object_name else bpy.context.view_layer.objects.active
    if obj is None or obj.type != 'MESH':
        raise CompareError(f"{path}: no mesh object {object_name!r}" if object_name else
                           f"{path}: no active mesh object (pass --object NAME)")
    image = scene.bumplab.height_image
    if image is None:
        raise CompareError(f"{path}: the scene has no BumpLab height image (set it in the BumpLab panel)")
    return scene, obj, image, scene.bumplab.height_scale, None


def run(args) -> int:
    import sys

    from ..cli import extension_registered
    from ..comparison.runner import TECHNIQUES

    settings = FULL if args.full else QUICK
    unknown = sorted({t.upper() for t in args.techniques or ()} - set(TECHNIQUES))
    if unknown:
        print(f"bumplab compare: unknown technique(s) {', '.join(unknown)}; choose from {' '.join(TECHNIQUES)}",
              file=sys.stderr)
        return 2
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    with extension_registered():
        return _compare(args, settings, out)


def _compare(args, settings, out) -> int:
    import sys

    from ..comparison.runner import compare
    from ..errors import BumpLabError, CompareError

    try:
        if args.blend is not None:
            if not args.blend.is_file():
                raise CompareError(f"{args.blend}: no such blend file")
            scene, obj, image, scale, cameras = _blend_scene(args.blend, args.object)
        else:
            scene, obj, image, scale, cameras = _builtin_scene(out)
        compared = compare(scene, obj, image, scale, str(out), samples=args.samples or settings["samples"],
                           resolution=tuple(args.resolution or settings["resolution"]), full=args.full,
                           techniques=args.techniques, start_level=settings["start_level"],
                           max_level=args.max_level, cameras=cameras)
    except BumpLabError as error:
        print(f"bumplab compare: {error}", file=sys.stderr)
        return 1
    print(f"rendered {compared.rendered} view(s); report: {compared.report_md}")
    return 0
