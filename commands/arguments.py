"""What every subcommand but `bake` does with what it is given: the exit status, and the checks shared by them.

Exit status: 0 done; 1 the work failed (a file that does not open or cannot be written, a setup or plan
refused); 2 a bad argument (a value outside its valid range in `props.RANGES`, an unknown choice, an input file
that does not exist, an output folder that is a file or under one); 130 interrupted (Ctrl+C, SIGTERM). Every
failure is one line on stderr, `bumplab COMMAND: message`.
"""

import sys
from pathlib import Path

DONE, FAILED, BAD_ARGUMENT, INTERRUPTED = 0, 1, 2, 130


def fail(command, message, status=FAILED) -> int:
    """Print `bumplab COMMAND: message` on stderr; returns `status`."""
    print(f"bumplab {command}: {message}", file=sys.stderr, flush=True)
    return status


def output_folder_problem(folder, option="--out"):
    """Why `folder` cannot be an output folder (it, or a folder above it, is a file; it is empty), or None.
    A folder that cannot be created for lack of permission is not a bad argument: `make_output_folder` says so."""
    if str(folder) == "":
        return f"{option} must name a folder, got ''"
    path = Path(folder)
    for candidate in (path, *path.parents):
        if candidate.exists():
            if not candidate.is_dir():
                return f"{option} {folder}: {candidate} is a file, not a folder"
            return None
    return None


def make_output_folder(folder):
    """Create `folder` (and its parents); OutputError naming it when it cannot be created or written."""
    import os

    from ..errors import OutputError

    path = Path(folder).resolve()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise OutputError(f"cannot create the folder {path}: {error.strerror}") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write into the folder {path}: permission denied")
    return path
