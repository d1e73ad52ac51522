"""msk's socketcand broker: python-can's stock client on both ends, frames fanned out without echo, stamped
on the broker's clock; 127.0.0.1 only; the broker's process ends with close()."""

from __future__ import annotations

import time

import can
import pytest

from msk.deploy.broker import HOST, Broker
from msk.deploy.bus import BusError, open_bus


@pytest.fixture()
def broker():
    b = Broker()
    yield b
    b.close()


def _recv(bus: can.BusABC, timeout: float = 5.0) -> can.Message | None:
    return bus.recv(timeout)


def test_frames_cross_between_clients_without_echo(broker):
    assert broker.channel().startswith(f"msk@{HOST}:")
    a = open_bus("socketcand", broker.channel())
    b = open_bus("socketcand", broker.channel())
    other = open_bus("socketcand", broker.channel("other"))
    try:
        t0 = time.time()
        a.send(can.Message(arbitration_id=0x285, data=bytes([1, 2, 0xFF, 0]), is_extended_id=False))
        a.send(can.Message(arbitration_id=0x000, data=b"", dlc=0, is_extended_id=False))
        m = _recv(b)
        assert m is not None and m.arbitration_id == 0x285 and bytes(m.data) == bytes([1, 2, 0xFF, 0])
        assert not m.is_extended_id and m.timestamp >= t0 - 1.0  # the broker's time.time()
        m2 = _recv(b)
        assert m2 is not None and m2.arbitration_id == 0 and m2.dlc == 0
        assert a.recv(0.2) is None       # no echo of one's own frames
        assert other.recv(0.2) is None   # another channel hears nothing
        b.send(can.Message(arbitration_id=0x100, data=b"\xa5", is_extended_id=False))
        m3 = _recv(a)
        assert m3 is not None and bytes(m3.data) == b"\xa5"
    finally:
        for bus in (a, b, other):
            bus.shutdown()


def test_close_ends_the_broker_process():
    b = Broker()
    p = b.process
    assert p.is_alive()
    b.close()
    b.close()  # safe twice
    assert not p.is_alive()


def test_a_socketcand_channel_needs_host_and_port():
    with pytest.raises(BusError, match="CHANNEL@HOST:PORT"):
        open_bus("socketcand", "can0")


def test_a_client_that_never_reads_does_not_stall_the_bus(broker):
    """The bus-garbage drill's handle only sends: once its backlog is full its frames are dropped, for it
    alone, and the others keep hearing every frame (a blocking broker stalled the whole bus after ~2 MB)."""
    from msk.deploy.broker import CLIENT_BACKLOG

    deaf = open_bus("socketcand", broker.channel())
    a = open_bus("socketcand", broker.channel())
    b = open_bus("socketcand", broker.channel())
    try:
        frame = can.Message(arbitration_id=0x285, data=bytes(8), is_extended_id=False)
        n = 4 * CLIENT_BACKLOG // 30 + 1000  # > 4 backlogs of ~37-byte frames
        got = 0
        for _ in range(n):
            a.send(frame)
            while b.recv(0.0) is not None:
                got += 1
        deadline = time.time() + 30.0
        while got < n and time.time() < deadline:
            if b.recv(0.5) is not None:
                got += 1
        assert got == n
    finally:
        for bus in (deaf, a, b):
            bus.shutdown()
