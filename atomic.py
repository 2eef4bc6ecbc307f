"""Atomic file writes: the one way BumpLab replaces a file (reports, caches, generated maps).

`atomic_write(path, write)` calls `write(temporary)` on a new hidden file in the destination's folder
(`.<stem>.<12 hex>.tmp<ext>`, so tools that sniff the extension see the format and folder scans skip it) and
renames it over `path`. A reader sees the old file or the new one, never half of one; on any error, or an
interrupt, the temporary is removed and `path` is untouched. The file gets the modes any new file would get
(0o666 less the umask), not mkstemp's 0o600. No bpy, no numpy: every layer may use it.
"""

import os
import secrets


def temporary_path(path):
    """A fresh hidden name beside `path` for its temporary (nothing is created)."""
    folder, name = os.path.split(os.path.abspath(os.fspath(path)))
    stem, ext = os.path.splitext(name)
    return os.path.join(folder, f".{stem}.{secrets.token_hex(6)}.tmp{ext}")


def atomic_write(path, write):
    """Write `path` atomically: `write(temporary_path)` writes the whole file, then it replaces `path`."""
    path = os.fspath(path)
    # The name is chosen before anything exists, so an interrupt at any point finds what it must remove.
    tmp = temporary_path(path)
    # 0o666 and the umask: the modes any new file gets. O_EXCL: a name that exists is another writer's.
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_text(path, text):
    """`text` as UTF-8 into `path`, atomically."""
    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as handle:
            handle.write(text)
    atomic_write(path, write)
