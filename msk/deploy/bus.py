"""Opening a python-can bus with one clear error, recording its traffic, and the bus-garbage drill.

Interfaces and channels are python-can's (``socketcan``/``can0``, ``pcan``/``PCAN_USBBUS1``, ``kvaser``/``0``,
``virtual``/any name, ``socketcand``/``can0@HOST:PORT``, ...).  A bus that cannot be opened raises
:class:`BusError` (exit 2) naming the interface and channel.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from pathlib import Path

import can
import numpy as np

from msk.core.errors import InputError

#: Classic CAN at 1 Mbit/s (Section 3.5).
DEFAULT_BITRATE = 1_000_000
#: The virtual bus's default channel name.
VIRTUAL_CHANNEL = "msk"


class BusError(InputError):
    """A CAN bus that cannot be opened, or an ECU that does not answer the bring-up (exit 2)."""


def open_bus(interface: str, channel: str | None, bitrate: int = DEFAULT_BITRATE) -> can.BusABC:
    """A python-can bus on ``interface``/``channel`` (see module docstring)."""
    valid = sorted(can.interfaces.VALID_INTERFACES)
    if interface not in valid:
        raise BusError(f"--interface {interface!r}: not a python-can interface; valid: {', '.join(valid)}")
    if channel is None:
        if interface != "virtual":
            raise BusError(f"--interface {interface} needs --channel (e.g. can0 for socketcan)")
        channel = VIRTUAL_CHANNEL
    kwargs: dict[str, object] = {}
    if interface == "virtual":
        kwargs["receive_own_messages"] = False
    elif interface == "socketcand":  # a socketcand daemon (or msk's broker, msk.deploy.broker): CHANNEL@HOST:PORT
        name, _, where = channel.partition("@")
        host, _, port = where.rpartition(":")
        if not name or not host or not port.isdigit():
            raise BusError(f"--channel {channel!r}: socketcand needs CHANNEL@HOST:PORT (e.g. can0@127.0.0.1:29536)")
        channel = name
        kwargs.update(host=host, port=int(port), tcp_tune=True)
        # python-can's client warns on every TCP read that splits a frame (it then waits for the rest): normal
        logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.ERROR)
    else:
        kwargs["bitrate"] = int(bitrate)
    log = logging.getLogger("can")
    level = log.level
    log.setLevel(logging.ERROR)  # the interfaces' own notes about missing vendor libraries: the error says it
    try:
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except Exception as e:  # python-can's interfaces raise anything from CanError to NameError
        raise BusError(f"cannot open the CAN bus {interface}/{channel}: {type(e).__name__}: {e}") from e
    finally:
        log.setLevel(level)


class BusClock:
    """The bus's clock read on the host's: frame timestamps (any interface's epoch) against
    ``time.perf_counter()``.

    Each received frame gives ``perf_counter() - timestamp``: the clocks' offset plus the frame's delay on
    its way up.  The least of these over the last one to two windows (1 s each, a window closing only once it
    saw a frame) is the offset (the frames the host read at once; a host that was late reads old frames, whose
    larger figures are ignored), so :meth:`now` is the bus time now, and a drifting clock is followed within
    two windows."""

    WINDOW = 1.0

    def __init__(self) -> None:
        self._cur = np.inf
        self._prev = np.inf
        self._t_roll = time.perf_counter() + self.WINDOW

    def observe(self, stamp: float) -> None:
        now = time.perf_counter()
        if now > self._t_roll and np.isfinite(self._cur):  # (a window without frames keeps the last figure)
            self._prev, self._cur = self._cur, np.inf
            self._t_roll = now + self.WINDOW
        off = now - stamp
        if off < self._cur:
            self._cur = off

    @property
    def known(self) -> bool:
        return bool(np.isfinite(min(self._cur, self._prev)))

    def now(self) -> float:
        """The bus's time now [s] (-inf before the first frame)."""
        return time.perf_counter() - min(self._cur, self._prev)


class BusRecorder:
    """Every frame the host sends or receives, written to a python-can log file (``.blf`` or ``.asc``)
    with robot-time timestamps (offset by the wall-clock time the recording started).

    The file is written by a thread of its own, so that the log's compression never delays a control
    period; :meth:`close` writes every frame recorded before it and closes the file."""

    SUFFIXES = (".blf", ".asc")

    def __init__(self, path: str | Path, t_wall0: float) -> None:
        self.path = Path(path)
        if self.path.suffix.lower() not in self.SUFFIXES:
            raise InputError(f"--can-log {self.path}: the CAN log must be a .blf or .asc file")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = can.Logger(str(self.path))
        except OSError as e:
            raise InputError(f"--can-log {self.path}: cannot write: {e}") from e
        self.t_wall0 = float(t_wall0)
        self.frames = 0
        self._open = True
        self._queue: queue.SimpleQueue[can.Message | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._write_loop, name="msk-can-log", daemon=True)
        self._thread.start()

    def _write_loop(self) -> None:
        while True:
            frame = self._queue.get()
            if frame is None:
                return
            self._writer.on_message_received(frame)

    def record(self, frame: can.Message, t: float, rx: bool) -> None:
        if not self._open:
            return
        frame.timestamp = self.t_wall0 + t
        frame.is_rx = rx
        self._queue.put(frame)
        self.frames += 1

    def close(self) -> None:
        if self._open:
            self._open = False
            self._queue.put(None)
            self._thread.join()
            self._writer.stop()


class GarbageSource:
    """Malformed frames for the bus-garbage drill: unknown identifiers and known identifiers with the wrong
    length, from a bus participant of their own."""

    def __init__(self, bus: can.BusABC, rng: np.random.Generator, known: list[tuple[int, int]]) -> None:
        """``known``: (identifier, length) of the protocol's frames on this bus."""
        self.bus = bus
        self.rng = rng
        self.known = known
        self.sent = 0

    def burst(self, n: int = 4) -> None:
        for _ in range(n):
            if self.rng.random() < 0.5:
                arb = int(self.rng.integers(0x500, 0x800))           # no msk function
                dlc = int(self.rng.integers(0, 9))
            else:
                arb, length = self.known[int(self.rng.integers(len(self.known)))]
                dlc = int(self.rng.integers(0, 8))
                dlc = dlc if dlc < length else dlc + 1               # any length but the right one
            data = bytes(self.rng.integers(0, 256, dlc).astype(np.uint8))
            self.bus.send(can.Message(arbitration_id=arb, data=data, dlc=dlc, is_extended_id=False))
            self.sent += 1

    def close(self) -> None:
        self.bus.shutdown()
