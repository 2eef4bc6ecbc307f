"""Registers the `bumplab` command with Blender, so `blender -b --command bumplab ...` runs the CLI."""

import bpy

from . import cli

_handle = None


def execute(argv) -> int:
    return cli.main(list(argv))


def register():
    global _handle
    _handle = bpy.utils.register_cli_command("bumplab", execute)


def unregister():
    global _handle
    if _handle is not None:
        bpy.utils.unregister_cli_command(_handle)
        _handle = None


def is_registered() -> bool:
    return _handle is not None
