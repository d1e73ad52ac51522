"""Ctrl-C (SIGINT) and SIGTERM in the loops that write data (``msk collect``, ``msk run``): the signal is noted
and raised as :class:`KeyboardInterrupt` at the loop's next safe point, between two periods, never in the
middle of a row-group write or a bus exchange, so that an interrupted file holds every row written before
it, once.

    with DeferredInterrupt() as ctrl_c:
        for k in range(n):
            ctrl_c.check()          # raises KeyboardInterrupt here if Ctrl-C was pressed
            ...

A second Ctrl-C raises at once (the way out of a loop that no longer reaches its safe point).  SIGTERM (a
service manager's stop, ``kill PID``) is handled the same way, so that it, too, ends the loop at a safe point
and the shutdown (motors off) runs; :attr:`DeferredInterrupt.signal` says which signal it was, and the CLI
exits 130 after SIGINT and 143 (128 + 15) after SIGTERM (:func:`exit_code`).  Outside the loops,
:class:`TerminateAsInterrupt` makes SIGTERM raise KeyboardInterrupt at once.  Outside the main thread (where
Python delivers signals) neither does anything.
"""

from __future__ import annotations

import signal
import threading
from types import FrameType
from typing import Any

#: The signals deferred to the loop's safe point.
SIGNALS = (signal.SIGINT, signal.SIGTERM)

#: The last signal a :class:`DeferredInterrupt` or :class:`TerminateAsInterrupt` received (None: none yet).
_last_signal: int | None = None


def last_signal() -> int | None:
    """The number of the last SIGINT/SIGTERM noted since the last loop began, or None."""
    return _last_signal


def exit_code() -> int:
    """The shell's exit code for the interruption that stopped the command: 143 after SIGTERM, else 130."""
    return 128 + int(signal.SIGTERM) if _last_signal == signal.SIGTERM else 128 + int(signal.SIGINT)


def _raise_terminated(signum: int, frame: FrameType | None) -> None:
    global _last_signal
    _last_signal = signum
    raise KeyboardInterrupt


class TerminateAsInterrupt:
    """Outside the recording loops, SIGTERM raises KeyboardInterrupt at once (as Ctrl-C does), so that
    ``finally`` blocks run (a CAN bus is closed) and the CLI exits 143.  Main thread only; the old handler
    is restored on exit."""

    def __init__(self) -> None:
        self._old: Any = None
        self._installed = False

    def __enter__(self) -> TerminateAsInterrupt:
        global _last_signal
        _last_signal = None
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGTERM, _raise_terminated)
            self._installed = True
        return self

    def __exit__(self, *exc: object) -> None:
        if self._installed:
            signal.signal(signal.SIGTERM, self._old)
            self._installed = False


class DeferredInterrupt:
    """SIGINT and SIGTERM deferred to :meth:`check` (see module docstring)."""

    def __init__(self) -> None:
        self.requested = False
        self.signal: int | None = None
        self._old: dict[int, Any] = {}
        self._installed = False

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        global _last_signal
        _last_signal = signum
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        self.signal = signum

    def check(self) -> None:
        """Raise KeyboardInterrupt if Ctrl-C was pressed (or SIGTERM arrived) since the loop began."""
        if self.requested:
            raise KeyboardInterrupt

    def __enter__(self) -> DeferredInterrupt:
        global _last_signal
        _last_signal = None
        if threading.current_thread() is threading.main_thread():
            for sig in SIGNALS:
                self._old[sig] = signal.signal(sig, self._handler)
            self._installed = True
        return self

    def __exit__(self, *exc: object) -> None:
        if self._installed:
            for sig, old in self._old.items():
                signal.signal(sig, old)
            self._old.clear()
            self._installed = False
