"""Progress output: a redrawn bar on a terminal, one line per item in logs, nothing when quiet."""

import io

from bumplab.progress import BlenderProgress, TerminalProgress


class FakeClock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


class TTY(io.StringIO):
    def isatty(self):
        return True


def test_plain_output_is_one_line_per_item():
    stream, clock = io.StringIO(), FakeClock()
    progress = TerminalProgress(3, stream=stream, clock=clock)
    for name in ("a.png", "b.png", "c.png"):
        clock.now += 1.0
        progress.advance(name)
    assert stream.getvalue().splitlines() == ["1/3 a.png", "2/3 b.png", "3/3 c.png"]


def test_terminal_bar_shows_count_rate_and_eta_and_ends_with_a_newline():
    stream, clock = TTY(), FakeClock()
    progress = TerminalProgress(4, stream=stream, clock=clock, width=8)
    clock.now = 2.0
    progress.advance("a")
    assert progress.line("a") == "[##------] 1/4 0.5/s ETA 0:06 a"
    for _ in range(3):
        progress.advance()
    assert stream.getvalue().endswith("\n") and stream.getvalue().count("\n") == 1
    assert stream.getvalue().count("\r") == 4


def test_quiet_prints_nothing():
    stream = io.StringIO()
    progress = TerminalProgress(2, stream=stream, quiet=True)
    progress.advance("x")
    progress.advance("y")
    assert stream.getvalue() == "" and progress.done == 2


def test_blender_progress_begins_updates_and_always_ends():
    calls = []

    class WindowManager:
        def progress_begin(self, lo, hi): calls.append(("begin", lo, hi))
        def progress_update(self, value): calls.append(("update", value))
        def progress_end(self): calls.append(("end",))

    try:
        with BlenderProgress(WindowManager(), 2) as progress:
            progress.advance()
            raise RuntimeError("fails midway")
    except RuntimeError:
        pass
    assert calls == [("begin", 0, 2), ("update", 1), ("end",)]
