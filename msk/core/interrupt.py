"""Ctrl-C in the loops that write data (``msk collect``, ``msk run``): the interrupt is noted and raised as
:class:`KeyboardInterrupt` at the loop's next safe point, between two periods, never in the middle of a
row-group write or a bus exchange, so that an interrupted file holds every row written before it, once.

    with DeferredInterrupt() as ctrl_c:
        for k in range(n):
            ctrl_c.check()          # raises KeyboardInterrupt here if Ctrl-C was pressed
            ...

A second Ctrl-C raises at once (the way out of a loop that no longer reaches its safe point).  Outside the
main thread (where Python delivers signals) it does nothing.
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
        self._old: Any = None
        self._installed = False

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def check(self) -> None:
        """Raise KeyboardInterrupt if Ctrl-C was pressed since the loop began."""
        if self.requested:
            raise KeyboardInterrupt

    def __enter__(self) -> DeferredInterrupt:
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handler)
            self._installed = True
        return self

    def __exit__(self, *exc: object) -> None:
        if self._installed:
            signal.signal(signal.SIGINT, self._old)
            self._installed = False
