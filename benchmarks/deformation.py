"""`bumplab bench deformation`: an object-space and a tangent-space normal map of the same detail on a cylinder a
Simple Deform modifier bends, against the correctly bent detail (`comparison.deformation`); writes
OUT/deformation.json and OUT/deformation.md and prints the Markdown."""

from pathlib import Path


def add_arguments(parser):
    parser.add_argument("--size", type=int, default=256, help="height and normal map size in texels (default 256)")
    parser.add_argument("--angles", type=float, nargs="+", default=[0.0, 30.0, 60.0, 90.0, 180.0],
                        help="bend angles in degrees (default 0 30 60 90 180)")
    parser.add_argument("--out", type=Path, default=Path("out/bench/deformation"),
                        help="report folder (default out/bench/deformation)")


def run(args) -> int:
    import bpy

    from ..comparison.deformation import markdown, measure, write_report
    from ..scenes import deformation as scene

    bpy.ops.wm.read_factory_settings(use_empty=True)
    obj, bend, image = scene.build(bpy.context.scene, height_size=args.size)
    result = measure(obj, bend, image, scene.HEIGHT_SCALE, angles=tuple(args.angles))
    json_path, md_path = write_report(str(args.out), result)
    print(markdown(result))
    print(f"written: {json_path}, {md_path} ({result['seconds']:.1f} s)")
    return 0
