"""Ctrl-C deferred to a loop's safe point."""

from __future__ import annotations

import os
import signal
import threading

import pytest

from msk.core.interrupt import DeferredInterrupt


def test_ctrl_c_is_raised_at_check_not_where_it_lands():
    before = signal.getsignal(signal.SIGINT)
    with DeferredInterrupt() as ctrl_c:
        ctrl_c.check()                          # nothing pressed yet
        os.kill(os.getpid(), signal.SIGINT)     # lands "inside a write": nothing happens there
        assert ctrl_c.requested
        with pytest.raises(KeyboardInterrupt):
            ctrl_c.check()
    assert signal.getsignal(signal.SIGINT) is before


def test_a_second_ctrl_c_raises_at_once():
    with DeferredInterrupt():
        os.kill(os.getpid(), signal.SIGINT)
        with pytest.raises(KeyboardInterrupt):  # the handler runs as soon as os.kill returns
            os.kill(os.getpid(), signal.SIGINT)


def test_outside_the_main_thread_it_does_nothing():
    result = {}

    def work():
        with DeferredInterrupt() as ctrl_c:
            result["installed"] = ctrl_c._installed

    t = threading.Thread(target=work)
    t.start()
    t.join()
    assert result == {"installed": False}


def test_sigterm_is_deferred_like_ctrl_c():
    before = signal.getsignal(signal.SIGTERM)
    with DeferredInterrupt() as stop:
        os.kill(os.getpid(), signal.SIGTERM)    # a service manager's stop: noted, not fatal here
        assert stop.requested and stop.signal == signal.SIGTERM
        with pytest.raises(KeyboardInterrupt):  # the loop ends at its safe point, the shutdown runs
            stop.check()
    assert signal.getsignal(signal.SIGTERM) is before


def test_sigterm_gives_exit_143_and_sigint_130():
    from msk.core.interrupt import exit_code, last_signal

    before = signal.getsignal(signal.SIGTERM)
    with DeferredInterrupt() as stop:
        os.kill(os.getpid(), signal.SIGTERM)    # lands mid-write: noted only
        assert stop.requested and stop.signal == signal.SIGTERM
        with pytest.raises(KeyboardInterrupt):
            stop.check()
    assert signal.getsignal(signal.SIGTERM) is before
    assert last_signal() == signal.SIGTERM and exit_code() == 143
    with DeferredInterrupt() as stop:
        os.kill(os.getpid(), signal.SIGINT)
        with pytest.raises(KeyboardInterrupt):
            stop.check()
    assert exit_code() == 130


def test_outside_the_loops_sigterm_raises_at_once():
    from msk.core.interrupt import TerminateAsInterrupt, exit_code

    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt):
        with TerminateAsInterrupt():
            os.kill(os.getpid(), signal.SIGTERM)
    assert signal.getsignal(signal.SIGTERM) is before and exit_code() == 143
