"""BumpLab: exact, comparable and cheap bump, normal, parallax and displacement mapping.

Only registration lives here. Submodules are imported when Blender registers the extension, so the
pure-numpy core (`bumplab.bake`) imports without `bpy`.

In the `bpy` module (a Python that imports bpy, not the Blender program) of Blender 4.5, what is left
registered at interpreter exit ends the process badly: a CLI command segfaults it (status 139), a class
makes it hang. So in the module a script that calls `register()` and exits without `unregister()` is
unregistered at exit, and ends with status 0. The Blender program cleans up on its own.
"""

import atexit
import importlib

# Registered in this order, unregistered in reverse.
_PARTS = ("preferences", "properties", "operators", "panels", "cli_command")


def _modules():
    return [importlib.import_module(f".{name}", __package__) for name in _PARTS]


def register():
    for module in _modules():
        module.register()
    if _is_bpy_module():
        atexit.register(unregister)


def unregister():
    atexit.unregister(unregister)
    for module in reversed(_modules()):
        module.unregister()


def _is_bpy_module():
    import bpy

    return not bpy.app.binary_path  # the Blender program knows its executable; the module has none
