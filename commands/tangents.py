"""`bumplab tangents FILE.blend`: store MikkTSpace tangents on meshes of a .blend file, headless.

Exit status (`commands.arguments`): 0; 1 when the file does not open, an object fails (then nothing is
saved) or, with --save, the file cannot be saved (checked before anything is computed); 2 for a file that
does not exist.
"""

import sys

from .arguments import FAILED, fail


def add_arguments(parser):
    parser.add_argument("file", metavar="FILE.blend", help="the .blend file to open")
    parser.add_argument(
        "--object", dest="objects", action="append", metavar="NAME", default=None,
        help="mesh object to process (repeatable); default: every mesh object in the file",
    )
    parser.add_argument("--uv-map", default="", metavar="NAME",
                        help="UV map the tangents follow; default: each mesh's active render UV map")
    parser.add_argument("--save", action="store_true", help="save the file afterwards (otherwise a dry run)")


def run(args) -> int:
    from ..blender.stdout import to_stderr
    from .blend_file import open_argument, save_blend

    with to_stderr():  # Blender's start-up log is not this command's output
        import bpy

    from ..errors import BumpLabError
    from ..setup.tangents import compute_tangents

    path, status = open_argument("tangents", args.file, saving=args.save)
    if status is not None:
        return status

    if args.objects:
        missing = [name for name in args.objects if name not in bpy.data.objects]
        if missing:
            return fail("tangents", f"{path}: no object named {', '.join(repr(n) for n in missing)}")
        names = list(dict.fromkeys(args.objects))
    else:
        names = [obj.name for obj in bpy.data.objects if obj.type == 'MESH']
        if not names:
            return fail("tangents", f"{path}: no mesh objects")

    failures = 0
    for name in names:
        try:
            corners = compute_tangents([name], args.uv_map).corners
        except BumpLabError as error:
            failures += 1
            print(f"bumplab tangents: {path}: {error}", file=sys.stderr)
            continue
        print(f"{name}: {corners} corners, tangents in bumplab_tangent / bumplab_tangent_sign")

    if failures:
        return fail("tangents", f"{path}: {failures} of {len(names)} object(s) failed; file not saved")
    if args.save:
        try:
            save_blend(path)
        except BumpLabError as error:
            return fail("tangents", str(error), FAILED)
        print(f"saved {path}")
    return 0
