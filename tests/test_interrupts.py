"""`interrupts.deferred`: a signal is only noted inside, raised at the next check or on leaving, and the previous
handlers come back (pure Python, no bpy)."""

import os
import signal

import pytest

from bumplab import interrupts


def _signal_self(number):
    os.kill(os.getpid(), number)


@pytest.mark.parametrize("number", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_inside_is_noted_and_raised_at_the_next_check(number):
    said = []
    with pytest.raises(KeyboardInterrupt):
        with interrupts.deferred(on_signal=said.append):
            _signal_self(number)  # Python runs the handler before the next line
            reached = True  # nothing was raised here: the work between checks finishes
            interrupts.check()
            pytest.fail("check() did not raise")
    assert reached and said == [number]


def test_a_signal_noted_after_the_last_check_is_raised_on_leaving():
    with pytest.raises(KeyboardInterrupt):
        with interrupts.deferred():
            interrupts.check()  # nothing yet
            _signal_self(signal.SIGINT)


def test_the_previous_handlers_are_back_afterwards_and_check_is_quiet_outside():
    def mine(_number, _frame):
        pass

    previous = signal.signal(signal.SIGTERM, mine)
    try:
        with interrupts.deferred():
            assert signal.getsignal(signal.SIGTERM) is not mine
        assert signal.getsignal(signal.SIGTERM) is mine
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        interrupts.check()  # no deferred() active: never raises
    finally:
        signal.signal(signal.SIGTERM, previous)


def test_nested_runs_stop_once_and_restore_in_order():
    outer_handler = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt):
        with interrupts.deferred():
            with pytest.raises(KeyboardInterrupt):
                with interrupts.deferred():
                    _signal_self(signal.SIGINT)
                    interrupts.check()
            interrupts.check()  # already acted on: the outer run is not stopped twice
            raise KeyboardInterrupt  # how the inner interrupt reaches the outer run in practice
    assert signal.getsignal(signal.SIGINT) is outer_handler
