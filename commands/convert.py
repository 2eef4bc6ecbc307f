"""`bumplab convert FILE.blend --object NAME MAP -o OUT --to object|tangent`: a normal-map file converted between
tangent and object space for a mesh of a blend file (`setup.normal_spaces.convert_file`), headless."""

import sys


def add_arguments(parser):
    parser.add_argument("blend", metavar="FILE.blend", help="the blend file holding the mesh (not changed)")
    parser.add_argument("map", metavar="MAP", help="the normal map to convert (PNG, TIFF, EXR)")
    parser.add_argument("-o", "--output", required=True, metavar="OUT",
                        help="the converted map (.png, .tif: n * 0.5 + 0.5; .exr: raw vectors); never MAP itself")
    parser.add_argument("--object", required=True, metavar="NAME", help="the mesh object whose UV layout MAP uses")
    parser.add_argument("--to", required=True, type=str.upper, choices=("OBJECT", "TANGENT"),
                        help="the space to convert into")
    parser.add_argument("--uv-map", default="", metavar="NAME",
                        help="UV map of MAP; default: the mesh's active render UV map")
    parser.add_argument("--padding", type=int, default=16, metavar="TEXELS",
                        help="texels dilated out of every UV island (default 16)")
    parser.add_argument("--convention", type=str.upper, default="OPENGL", choices=("OPENGL", "DIRECTX"),
                        help="green channel of the tangent-space side (default OPENGL)")
    parser.add_argument("--depth", type=str.lower, choices=("8", "16", "half", "float"),
                        help="default: 16 for PNG and TIFF, float for EXR")
    parser.add_argument("--encoding", type=str.upper, default="AUTO", choices=("AUTO", "COLOUR", "RAW"),
                        help="how MAP stores vectors: COLOUR n * 0.5 + 0.5, RAW the vectors; AUTO (default): "
                             "BumpLab's metadata, else RAW when a value is negative, else COLOUR")
    parser.add_argument("--no-modifiers", action="store_true",
                        help="convert on the base mesh (its rest shape) instead of the mesh its modifiers make")


def _error(message, status=1) -> int:
    print(f"bumplab convert: {message}", file=sys.stderr)
    return status


def run(args) -> int:
    import os

    if not os.path.isfile(args.map):
        return _error(f"{args.map}: no such file", 2)
    if os.path.exists(args.output) and os.path.samefile(args.output, args.map):
        return _error(f"{args.output}: is the input map; choose another output (a conversion never overwrites "
                      "its input)", 2)
    if os.path.exists(args.output) and os.path.exists(args.blend) and os.path.samefile(args.output, args.blend):
        return _error(f"{args.output}: is the blend file; choose another output", 2)

    from ..blender.stdout import to_stderr
    from .blend_file import open_blend

    with to_stderr():  # Blender's start-up log is not this command's output
        import bpy

    from ..errors import BumpLabError
    from ..setup.normal_spaces import convert_file

    path, error = open_blend(args.blend)
    if error:
        return _error(error)
    obj = bpy.data.objects.get(args.object)
    if obj is None or obj.type != 'MESH':
        return _error(f"{path}: no mesh object named {args.object!r}")
    try:
        converted = convert_file(obj, args.map, args.output, args.to, uv_map=args.uv_map, padding=args.padding,
                                 convention=args.convention, use_modifiers=not args.no_modifiers,
                                 depth=args.depth, encoding=args.encoding, blend_path=str(path))
    except BumpLabError as failure:
        return _error(failure)
    record = converted.record
    width, height = converted.size
    print(f"{converted.path}: {width}x{height}, {args.to.lower()} space on '{obj.name}' (UV map "
          f"'{record['uv_map']}', read as {record['source_encoding'].lower()}, {converted.inside:.1%} of the "
          f"texels in UV islands) in {converted.seconds:.2f} s")
    return 0
