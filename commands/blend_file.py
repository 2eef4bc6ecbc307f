"""Opening the .blend file a command works on: the same checks and messages for every command."""

from pathlib import Path

from ..blender.stdout import to_stderr as stdout_to_stderr


def open_blend(file):
    """Open `file` in Blender, in object mode; returns (path, None) or (path, error message). Raises
    ImportError without the bpy module."""
    path = Path(file)
    if not path.is_file():
        return path, f"{path}: no such file"
    with stdout_to_stderr():
        import bpy

        try:
            bpy.ops.wm.open_mainfile(filepath=str(path.resolve()), load_ui=False)
        except RuntimeError as error:
            return path, f"{path}: cannot open: {str(error).strip()}"
        if bpy.context.object is not None and bpy.context.object.mode != 'OBJECT':
            # A file saved in edit mode reopens in it; the mesh data is only current in object mode.
            bpy.ops.object.mode_set(mode='OBJECT')
    return path, None
