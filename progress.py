"""Progress for long work: a bar on a terminal, one plain line per item otherwise, or Blender's cursor
progress (`window_manager.progress_*`). No bpy import: Blender's window manager is passed in.
"""

import sys
import time


def _format_seconds(seconds):
    seconds = int(round(seconds))
    return f"{seconds // 60}:{seconds % 60:02d}"


class TerminalProgress:
    """`advance(label)` after each item. On a TTY it redraws one bar line (count, rate, ETA);
    otherwise it prints one line per item; `quiet` prints nothing."""

    def __init__(self, total, *, stream=None, quiet=False, width=30, clock=time.monotonic):
        self.total = max(int(total), 0)
        self.done = 0
        self.stream = stream if stream is not None else sys.stderr
        self.quiet = quiet
        self.width = width
        self.clock = clock
        self.started = clock()
        self.is_tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def rate(self):
        elapsed = self.clock() - self.started
        return self.done / elapsed if elapsed > 0 else 0.0

    def eta_seconds(self):
        rate = self.rate()
        return (self.total - self.done) / rate if rate > 0 else None

    def line(self, label=""):
        eta = self.eta_seconds()
        eta_text = _format_seconds(eta) if eta is not None else "?"
        if self.is_tty:
            filled = self.width * self.done // self.total if self.total else self.width
            bar = "#" * filled + "-" * (self.width - filled)
            return f"[{bar}] {self.done}/{self.total} {self.rate():.1f}/s ETA {eta_text} {label}"
        return f"{self.done}/{self.total} {label}".rstrip()

    def advance(self, label=""):
        self.done += 1
        if self.quiet:
            return
        if self.is_tty:
            self.stream.write("\r\x1b[2K" + self.line(label))
            if self.done >= self.total:
                self.stream.write("\n")
        else:
            self.stream.write(self.line(label) + "\n")
        self.stream.flush()


class BlenderProgress:
    """Context manager around `window_manager.progress_begin/update/end` (the cursor's progress)."""

    def __init__(self, window_manager, total):
        self.window_manager = window_manager
        self.total = total
        self.done = 0

    def __enter__(self):
        self.window_manager.progress_begin(0, max(self.total, 1))
        return self

    def advance(self, label=""):
        self.done += 1
        self.window_manager.progress_update(self.done)

    def __exit__(self, *exc):
        self.window_manager.progress_end()
        return False
