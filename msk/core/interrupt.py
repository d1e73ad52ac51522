"""Ctrl-C in the loops that write data (``msk collect``, ``msk run``): the interrupt is noted and raised as
:class:`KeyboardInterrupt` at the loop's next safe point, between two periods, never in the middle of a
row-group write or a bus exchange, so that an interrupted file holds every row written before it, once.

    with DeferredInterrupt() as ctrl_c:
        for k in range(n):
            ctrl_c.check()          # raises KeyboardInterrupt here if Ctrl-C was pressed
            ...

A second Ctrl-C raises at once (the way out of a loop that no longer reaches its safe point).  SIGTERM (a
service manager's stop, ``kill PID``) is handled the same way, so that it, too, ends the loop at a safe point
and the shutdown (motors off) runs; :attr:`signal` says which signal it was.  Outside the main thread (where
Python delivers signals) it does nothing.
"""

from __future__ import annotations

import signal
import threading
from types import FrameType
from typing import Any


class DeferredInterrupt:
    """SIGINT deferred to :meth:`check` (see module docstring)."""

    def __init__(self) -> None:
        self.requested = False
        self.signal: int | None = None
        self._old: dict[int, Any] = {}
        self._installed = False

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        self.signal = signum

    def check(self) -> None:
        """Raise KeyboardInterrupt if Ctrl-C was pressed since the loop began."""
        if self.requested:
            raise KeyboardInterrupt

    def __enter__(self) -> DeferredInterrupt:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handler)
            self._installed = True
        return self

    def __exit__(self, *exc: object) -> None:
        if self._installed:
            for sig, old in self._old.items():
                signal.signal(sig, old)
            self._old.clear()
            self._installed = False
