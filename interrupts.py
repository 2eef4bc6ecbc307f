"""Ctrl+C (and SIGTERM) during work that spends its time inside Blender: noted at once, acted on between steps.

A KeyboardInterrupt that Python raises while Cycles' own Python code runs (its engine's `render()` and
`update()`, called from C during a render) is printed and swallowed by Blender, so the run goes on, or it
leaves the render session half made and Blender crashes later (a segmentation fault). `deferred()` replaces
the handlers of SIGINT and SIGTERM for its duration with one that only notes the signal; the work calls
`check()` between steps (every render does, before it starts), which raises KeyboardInterrupt in BumpLab's
own code, where it unwinds cleanly: caches written so far are complete (their writes are atomic), temporary
scene changes are undone by their `finally` blocks. A render under way is not cut short (the `bpy` module
gives Python no way to cancel one), so the wait is at most one render.

On leaving, the previous handlers are restored, and a signal noted but not yet acted on is raised then as
KeyboardInterrupt. Outside the main thread (where Python cannot install handlers) `deferred()` changes
nothing. No bpy: every layer may use it.
"""

import signal
import threading
from contextlib import contextmanager

SIGNALS = (signal.SIGINT, signal.SIGTERM)
_PYTHON_DEFAULT = {signal.SIGINT: signal.default_int_handler, signal.SIGTERM: signal.SIG_DFL}
_noted = []  # one list per active `deferred()`, innermost last; a signal appends its number to each


def check():
    """Raise KeyboardInterrupt when a signal was noted by an active `deferred()` (and forget it)."""
    for signals in _noted:
        if signals:
            signals.clear()
            raise KeyboardInterrupt


@contextmanager
def deferred(on_signal=None):
    """SIGINT and SIGTERM only noted for the duration (`on_signal(signum)` is called for the first one, to say
    that the run stops after the current step); raised as KeyboardInterrupt at the next `check()` or on leaving."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    signals = []

    def note(signum, _frame):
        if not signals and on_signal is not None:
            on_signal(signum)
        signals.append(signum)

    previous = {number: signal.signal(number, note) for number in SIGNALS}
    _noted.append(signals)
    try:
        yield
    finally:
        _noted.remove(signals)
        for number, handler in previous.items():
            # None: a handler installed from C (Blender's own), which Python cannot reinstall; its default then.
            signal.signal(number, handler if handler is not None else _PYTHON_DEFAULT[number])
    if signals:
        raise KeyboardInterrupt
