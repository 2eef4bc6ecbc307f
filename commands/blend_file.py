"""Opening the .blend file a command works on: the same checks and messages for every command."""

from pathlib import Path


def open_blend(file):
    """Open `file` in Blender, in object mode; returns (path, None) or (path, error message)."""
    import bpy

    path = Path(file)
    if not path.is_file():
        return path, f"{path}: no such file"
    try:
        bpy.ops.wm.open_mainfile(filepath=str(path.resolve()))
    except RuntimeError as error:
        return path, f"{path}: cannot open: {error}"
    if bpy.context.object is not None and bpy.context.object.mode != 'OBJECT':
        # A file saved in edit mode reopens in it; the mesh data is only current in object mode.
        bpy.ops.object.mode_set(mode='OBJECT')
    return path, None
