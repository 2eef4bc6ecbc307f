"""BumpLab: exact, comparable and cheap bump, normal, parallax and displacement mapping.

Only registration lives here. Submodules are imported when Blender registers the extension, so the
pure-numpy core (`bumplab.bake`) imports without `bpy`.
"""

import importlib

# Registered in this order, unregistered in reverse.
_PARTS = ("preferences", "properties", "operators", "panels", "cli_command")


def _modules():
    return [importlib.import_module(f".{name}", __package__) for name in _PARTS]


def register():
    for module in _modules():
        module.register()


def unregister():
    for module in reversed(_modules()):
        module.unregister()
