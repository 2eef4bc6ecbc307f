"""Blender's own log on the C-level stdout, kept off the command's stdout (and its stderr while a file opens).

Blender writes to file descriptor 1 from C: a "Fra:" progress line per render tile and sample, "Read blend:"
when a file opens, and on import in 5.3 the colour configuration. `sys.stdout` redirection does not reach it,
so this redirects the descriptor itself for the duration. Every render goes through `quiet()` (see
`blender.render`), every file a command opens through `to_stderr()` (where a command may print JSON on
stdout). No bpy import: commands use it before bpy is loaded.
"""

import os
import sys
from contextlib import contextmanager


@contextmanager
def _redirected(target_fd, fd=1):
    (sys.stdout if fd == 1 else sys.stderr).flush()
    saved = os.dup(fd)
    try:
        os.dup2(target_fd, fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


@contextmanager
def to_stderr():
    """Blender's stdout log goes to stderr for the duration."""
    with _redirected(2):
        yield


@contextmanager
def quiet():
    """Blender's stdout log goes nowhere for the duration: a render's progress lines, hundreds in a sweep."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        with _redirected(devnull):
            yield
    finally:
        os.close(devnull)


@contextmanager
def log_unless_it_fails():
    """Blender's C-level log (stdout and stderr) held back for the duration: passed on to stderr when the block
    succeeds, dropped when it raises, whose exception already carries Blender's message (a file that does not
    open), so a refusal is the one line the command prints."""
    import tempfile

    with tempfile.TemporaryFile() as held:
        with _redirected(held.fileno(), fd=1), _redirected(held.fileno(), fd=2):
            yield
        held.seek(0)
        text = held.read()
    if text:
        sys.stderr.flush()
        os.write(2, text)
