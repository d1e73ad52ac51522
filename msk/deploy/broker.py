"""A CAN bus between processes on this machine: a minimal socketcand-compatible broker on 127.0.0.1.

python-can's stock ``socketcand`` client connects to it (``can.Bus(interface="socketcand", channel="msk",
host="127.0.0.1", port=PORT)``, or ``--interface socketcand --channel msk@127.0.0.1:PORT``).  Every client
that opened a channel in raw mode receives every frame the *other* clients of that channel send (no echo,
as on a CAN controller), as ``< frame ID SEC.USEC HEX >`` stamped with the broker's ``time.time()`` when
the frame reached it: the bus's timestamp.  Only what python-can's client uses is implemented (``open``,
``rawmode``, ``send``); anything else is ignored.

The broker binds 127.0.0.1 only, on a port the kernel chooses (port 0).  :func:`serve` runs until its
``stop`` connection closes or receives anything, so a broker started by :func:`start_broker` ends with the
process that started it, whichever way that process ends.
"""

from __future__ import annotations

import multiprocessing as mp
import selectors
import socket
import time
from multiprocessing.connection import Connection
from typing import Any

#: The only address the broker listens on.
HOST = "127.0.0.1"


def _frame(msg: list[bytes]) -> bytes:
    """``< send ID DLC b0 b1 ... >`` (bytes in hex, unpadded) -> ``< frame ID SEC.USEC HEX >``."""
    data = bytes(int(x, 16) for x in msg[3:3 + int(msg[2], 16)])
    return b"< frame %s %.6f %s >" % (msg[1], time.time(), data.hex().upper().encode())


#: Frames queued for a client that is not reading, at most [bytes]; beyond it that client's frames are dropped
#: (a CAN controller whose receive buffer overflows), never the bus stalled for the others.
CLIENT_BACKLOG = 1 << 20


def serve(server: socket.socket, stop: Connection) -> None:
    """Broker the clients of ``server`` (a listening socket) until ``stop`` is readable (EOF or a message).

    Every socket is non-blocking: a frame is handed to each other client's queue and sent as far as its socket
    takes it; a client that stops reading (the bus-garbage drill's handle only sends) keeps at most
    :data:`CLIENT_BACKLOG` bytes queued, and the frames beyond that are dropped for it alone
    (``dropped`` in its state), so that one slow reader never stalls the bus."""
    sel = selectors.DefaultSelector()
    server.setblocking(False)
    sel.register(server, selectors.EVENT_READ)
    sel.register(stop.fileno(), selectors.EVENT_READ)
    clients: dict[socket.socket, dict[str, Any]] = {}

    def queue(c: socket.socket, data: bytes) -> None:
        st = clients[c]
        if len(st["out"]) + len(data) > CLIENT_BACKLOG:
            st["dropped"] += 1
            return
        had = bool(st["out"])
        st["out"] += data
        if not had:
            flush(c)

    def flush(c: socket.socket) -> None:
        st = clients[c]
        try:
            n = c.send(st["out"])
        except BlockingIOError:
            n = 0
        except OSError:
            return  # that client is gone: its EOF unregisters it
        del st["out"][:n]
        sel.modify(c, selectors.EVENT_READ | (selectors.EVENT_WRITE if st["out"] else 0))

    try:
        while True:
            for key, events in sel.select():
                s = key.fileobj
                if s == stop.fileno():
                    return
                if s is server:
                    try:
                        c, _ = server.accept()
                    except BlockingIOError:
                        continue
                    c.setblocking(False)
                    c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                    clients[c] = {"buf": b"", "ch": None, "raw": False, "out": bytearray(), "dropped": 0}
                    sel.register(c, selectors.EVENT_READ)
                    queue(c, b"< hi >")
                    continue
                assert isinstance(s, socket.socket)
                if s not in clients:
                    continue
                if events & selectors.EVENT_WRITE:
                    flush(s)
                if not events & selectors.EVENT_READ:
                    continue
                try:
                    data = s.recv(65536)
                except BlockingIOError:
                    continue
                except OSError:
                    data = b""
                if not data:
                    sel.unregister(s)
                    clients.pop(s, None)
                    s.close()
                    continue
                st = clients[s]
                st["buf"] += data
                while True:
                    a = st["buf"].find(b"<")
                    b = st["buf"].find(b">", a)
                    if a < 0 or b < 0:
                        break
                    msg = st["buf"][a + 1:b].split()
                    st["buf"] = st["buf"][b + 1:]
                    if not msg:
                        continue
                    if msg[0] == b"open" and len(msg) > 1:
                        st["ch"] = msg[1]
                        queue(s, b"< ok >")
                    elif msg[0] == b"rawmode":
                        st["raw"] = True
                        queue(s, b"< ok >")
                    elif msg[0] == b"send" and len(msg) >= 3 and st["raw"]:
                        try:
                            out = _frame(msg)
                        except ValueError:
                            continue
                        for o, ost in list(clients.items()):
                            if o is not s and ost["raw"] and ost["ch"] == st["ch"]:
                                queue(o, out)
    finally:
        for c in clients:
            c.close()
        server.close()
        sel.close()


def _broker_main(conn: Connection) -> None:
    """The broker process: bind 127.0.0.1 on an ephemeral port, report it on ``conn``, serve until ``conn``
    closes (the parent ended) or says stop."""
    import os

    try:  # the bus, wires of its own on a robot: ahead of the PC's other jobs where permitted
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(10))
    except (OSError, AttributeError):
        try:
            os.setpriority(os.PRIO_PROCESS, 0, -10)
        except OSError:
            pass
    server = socket.create_server((HOST, 0))
    conn.send(server.getsockname()[1])
    serve(server, conn)


class Broker:
    """A broker process of its own (see module docstring): ``port`` once started; :meth:`close` ends it."""

    def __init__(self, start_timeout: float = 30.0) -> None:
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_broker_main, args=(child,), name="msk-can-broker", daemon=True)
        self.process.start()
        child.close()
        if not self._conn.poll(start_timeout):
            self.close()
            raise RuntimeError("the CAN broker did not start")
        self.port: int = int(self._conn.recv())

    def channel(self, name: str = "msk") -> str:
        """The ``--channel`` of this broker's bus ``name``: ``name@127.0.0.1:PORT``."""
        return f"{name}@{HOST}:{self.port}"

    def close(self) -> None:
        """Stop the broker and wait for its process.  Safe twice."""
        try:
            self._conn.send("stop")
        except (OSError, ValueError):
            pass
        self._conn.close()
        self.process.join(timeout=2.0)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(timeout=2.0)


def start_broker() -> Broker:
    """A broker on 127.0.0.1 in a process of its own."""
    return Broker()
