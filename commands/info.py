"""`bumplab info`: which Blender, numpy, OpenImageIO and BumpLab are in use."""

import json
import platform


def add_arguments(parser):
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def collect() -> dict:
    import bpy
    import numpy
    import OpenImageIO

    from ..manifest import read_manifest

    return {
        "bumplab": read_manifest()["version"],
        "blender": bpy.app.version_string,
        "numpy": numpy.__version__,
        "openimageio": OpenImageIO.VERSION_STRING,
        "python": platform.python_version(),
    }


def run(args) -> int:
    versions = collect()
    if args.json:
        print(json.dumps(versions))
    else:
        for name, version in versions.items():
            print(f"{name:12s} {version}")
    return 0
