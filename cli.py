"""The `bumplab` command line, the same in a venv (`.venv/bin/bumplab ...`) and inside Blender
(`blender -b --command bumplab ...`).

Each subcommand is a module in `commands/` with `add_arguments(parser)` and `run(args) -> int`.
Only the chosen one is imported, so `bumplab bake` never pays for `bpy`.
"""

import argparse
import importlib
import sys
from contextlib import contextmanager

COMMANDS = {
    "info": "versions of Blender, numpy, OpenImageIO and BumpLab",
    "demo": "build the demo scene and render a Cycles preview into out/demo/",
    "compare": "every technique against a true-displacement reference: report.md, contact sheet, plot",
    "bake": "height maps to tangent-space normal maps",
    "tangents": "compute MikkTSpace tangents into mesh attributes of a blend file",
    "plan": "the cheapest technique per object under a pixel budget; --apply sets them up",
    "convert": "a normal-map file between tangent and object space for a mesh of a blend file",
    "bench": "benchmarks: `bench tangents`, `bench tangent_bases`, `bench bake`, `bench batch`, `bench pom`, "
             "`bench bump`, `bench shadows`, `bench deformation`",
}


def _chosen(argv):
    return next((arg for arg in argv if not arg.startswith("-")), None)


def build_parser(argv) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="bumplab", description="BumpLab: exact, comparable surface detail.")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    chosen = _chosen(argv)
    for name, help_text in COMMANDS.items():
        sub = subparsers.add_parser(name, help=help_text, description=help_text)
        if name == chosen:
            module = importlib.import_module(f".commands.{name}", __package__)
            module.add_arguments(sub)
            sub.set_defaults(run=module.run)
    return parser


@contextmanager
def extension_registered():
    """BumpLab registered for the duration: already so inside Blender; from a venv, registered here and
    unregistered again (the bpy module crashes at exit when an add-on is left registered)."""
    import bpy

    if hasattr(bpy.types.Scene, "bumplab"):
        yield
        return
    from . import register, unregister

    register()
    try:
        yield
    finally:
        unregister()


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if getattr(args, "run", None) is None:
        parser.print_help()
        return 2
    try:
        return int(args.run(args) or 0)
    except KeyboardInterrupt:
        print("bumplab: interrupted", file=sys.stderr)
        return 130
