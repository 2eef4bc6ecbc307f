"""The .blend file a command works on: the same checks and messages for every command that opens or saves one.

`missing_blend` is the bad-argument check (exit status 2), `open_blend` opens it (an error there is a failure,
exit status 1), `check_writable` and `save_blend` make saving it back either work or fail in one line before
anything is changed (a read-only file, a folder that cannot be written).
"""

import os
from pathlib import Path

from ..blender.stdout import log_unless_it_fails
from ..blender.stdout import to_stderr as stdout_to_stderr
from .arguments import BAD_ARGUMENT, FAILED, fail


def missing_blend(file):
    """Why `file` cannot be opened at all (it does not exist, or is a folder), or None."""
    path = Path(file)
    if not path.exists():
        return f"{path}: no such file"
    if not path.is_file():
        return f"{path}: not a file"
    return None


def open_blend(file):
    """Open `file` in Blender, in object mode; returns (path, None) or (path, error message). Raises
    ImportError without the bpy module."""
    path = Path(file)
    missing = missing_blend(path)
    if missing:
        return path, missing
    with stdout_to_stderr():
        import bpy

        try:
            with log_unless_it_fails():  # Blender's own report of a failure is the error below
                bpy.ops.wm.open_mainfile(filepath=str(path.resolve()), load_ui=False)
        except RuntimeError as error:
            return path, f"{path}: cannot open: {str(error).strip()}"
        if bpy.context.object is not None and bpy.context.object.mode != 'OBJECT':
            # A file saved in edit mode reopens in it; the mesh data is only current in object mode.
            bpy.ops.object.mode_set(mode='OBJECT')
    return path, None


def open_argument(command, file, saving=False):
    """Open the command's blend-file argument: (path, None), or (path, exit status) once the one line is
    printed: 2 when it does not exist, 1 when it could not be saved back (`saving`: checked before anything
    is done) or does not open."""
    from ..errors import BumpLabError

    if missing_blend(file):
        return Path(file), fail(command, missing_blend(file), BAD_ARGUMENT)
    try:
        if saving:
            check_writable(file)
    except BumpLabError as error:
        return Path(file), fail(command, str(error), FAILED)
    path, error = open_blend(file)
    return path, (fail(command, error, FAILED) if error else None)


def check_writable(path):
    """OutputError when saving `path` would fail: the file or its folder is read-only. Blender saves into a
    temporary file beside it and renames that over it, so the folder must be writable too."""
    from ..errors import OutputError

    path = Path(path).resolve()
    for what, target in (("file", path), ("folder", path.parent)):
        if not os.access(target, os.W_OK):
            raise OutputError(f"{path}: the {what} is read-only, so it cannot be saved; nothing was changed")


def save_blend(path):
    """Save the open file back to `path`; OutputError in one line when Blender cannot write it."""
    import bpy

    from ..errors import OutputError

    with stdout_to_stderr():  # Blender reports the save on stdout
        try:
            bpy.ops.wm.save_mainfile()
        except RuntimeError as error:
            raise OutputError(f"{path}: cannot save: {str(error).strip()}") from None
