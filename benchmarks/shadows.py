"""`bumplab bench shadows`: POM's self-shadow with 4, 8, 16 and 32 steps against the shadows true displacement
casts in the same sun, on the comparison's brick tile seen from above and at 45 degrees (`comparison.shadows`);
writes OUT/shadows.json and OUT/shadows.md and prints the Markdown."""

from pathlib import Path


def add_arguments(parser):
    parser.add_argument("--size", type=int, default=256, help="height map size in texels (default 256)")
    parser.add_argument("--steps", type=int, nargs="+", default=[0, 4, 8, 16, 32],
                        help="shadow step counts (default 0 4 8 16 32; 0: POM without self-shadowing)")
    parser.add_argument("--sun", type=float, nargs=2, default=None, metavar=("ANGLE", "AZIMUTH"),
                        help="the sun's angle from the normal in degrees and azimuth in radians (default 70 0.5)")
    parser.add_argument("--level", type=int, default=9,
                        help="subdivision level of the displaced reference (default 9: two vertices a texel at 256)")
    parser.add_argument("--samples", type=int, default=1, help="Cycles samples per pixel (default 1)")
    parser.add_argument("--repeat", type=int, default=3, help="renders per setup; the median time is reported")
    parser.add_argument("--out", type=Path, default=Path("out/bench/shadows"),
                        help="report folder (default out/bench/shadows)")


def run(args) -> int:
    import bpy

    from ..comparison.shadows import markdown, measure, write_report
    from ..scenes import shadows as scene

    bpy.ops.wm.read_factory_settings(use_empty=True)
    obj, sun, cameras, image = scene.build(bpy.context.scene, height_size=args.size,
                                           sun=tuple(args.sun) if args.sun else scene.SUN)
    result = measure(bpy.context.scene, obj, sun, cameras, image, scene.HEIGHT_SCALE, tuple(args.steps),
                     level=args.level, samples=args.samples, repeats=args.repeat)
    json_path, md_path = write_report(str(args.out), result)
    print(markdown(result))
    print(f"written: {json_path}, {md_path} ({result['seconds']:.1f} s)")
    return 0
