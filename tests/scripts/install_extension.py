"""Run in a fresh Python (HOME pointing at a temporary folder): install the BumpLab zip through Blender's
extension system, enable it, look at what it registered, disable it, look again. Prints one JSON line."""

import json
import sys

import bpy  # first: it puts Blender's script modules (addon_utils) on the path
import addon_utils

zip_path = sys.argv[1]
MODULE = "bl_ext.user_default.bumplab"


def snapshot():
    return {
        "classes": sorted(name for name in dir(bpy.types) if name.startswith("BUMPLAB_")),
        "scene_property": hasattr(bpy.types.Scene, "bumplab"),
        "handlers": sorted(
            f"{kind}:{fn.__module__}" for kind in dir(bpy.app.handlers) if not kind.startswith("_")
            for fn in (getattr(bpy.app.handlers, kind) if isinstance(getattr(bpy.app.handlers, kind), list) else [])
            if "bumplab" in getattr(fn, "__module__", "")),
        "enabled": MODULE in bpy.context.preferences.addons,
    }


before = snapshot()
result = bpy.ops.extensions.package_install_files(
    repo="user_default", filepath=zip_path, enable_on_install=True)
enabled = snapshot()
prefs = bpy.context.preferences.addons[MODULE].preferences if enabled["enabled"] else None
output_dir = getattr(prefs, "output_dir", None)  # read now: disabling frees the preferences
addon_utils.disable(MODULE, default_set=True)
disabled = snapshot()
addon_utils.enable(MODULE, default_set=True)
again = snapshot()
addon_utils.disable(MODULE, default_set=True)
print(json.dumps({
    "install": sorted(result),
    "before": before, "enabled": enabled, "disabled": disabled, "again": again,
    "preferences_output_dir": output_dir,
}))
