"""Registers the `bumplab` command with Blender, so `blender -b --command bumplab ...` runs the CLI."""

import bpy

from . import cli

_handle = None


def execute(argv) -> int:
    try:
        return cli.main(list(argv))
    except SystemExit as exc:
        # argparse exits for a usage error (2) or --help (0). Blender wants the status returned: the
        # exception would otherwise leave through its C code (Blender's own commands do the same).
        return exc.code if isinstance(exc.code, int) else 2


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
