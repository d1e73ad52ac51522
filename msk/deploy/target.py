"""``--target can``: the host driver on a bus, with emulated ECUs on the same bus when asked.

    backend = can_backend(robot, CanOptions(interface="virtual", emulate_ecus=True), ...)

opens the host's bus handle, and with ``emulate_ecus`` a second handle for :class:`EmulatedEcus` (the
simulator's plant behind the ECUs' state machines and laws), lockstep with simulated time; a ``bus-garbage``
drill gets a third handle of its own.

``realtime``: the ECUs run in a process of their own against the wall clock (:mod:`msk.deploy.ecu_process`),
on a bus that crosses processes: msk's socketcand broker on 127.0.0.1 (:mod:`msk.deploy.broker`), which the
host and the ECU process reach with python-can's ``socketcand`` interface (``--interface virtual`` cannot
cross processes, so it stands for this bus here).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import numpy as np

from msk.backend.faults import Injection
from msk.core.errors import InputError
from msk.deploy.bus import DEFAULT_BITRATE, GarbageSource, open_bus
from msk.deploy.emulator import EmulatedEcus
from msk.deploy.host import CanBackend, EmulatorLink, Link
from msk.deploy.protocol import Protocol, robot_addresses
from msk.model.robot import Robot
from msk.sim.plant import PlantOptions


@dataclass
class CanOptions:
    """The CAN options of ``msk run`` and ``msk collect``."""

    interface: str = "virtual"
    channel: str | None = None
    bitrate: int = DEFAULT_BITRATE
    emulate_ecus: bool = False
    realtime: bool = False
    can_log: str | None = None
    reply_timeout: float = 0.1


def default_can_log(log: str | Path) -> str:
    """The CAN log next to a run log or session: ``run.parquet`` -> ``run.blf``."""
    return str(Path(log).with_suffix(".blf"))


def can_backend(robot: Robot, opts: CanOptions, plant: PlantOptions | None = None, host_period: float = 5e-3,
                seed: int = 0, injections: list[Injection] | tuple[Injection, ...] = (),
                plant_robot: Robot | None = None) -> CanBackend:
    """The host driver on ``opts.interface``/``opts.channel`` (see module docstring).  ``plant_robot``: the
    emulated ECUs' plant (``--plant``, :mod:`msk.sim.deviation`; default ``robot``)."""
    plant = plant or PlantOptions()
    if opts.realtime and not opts.emulate_ecus:
        raise InputError("--realtime applies to --emulate-ecus (on a robot the bus always runs in real time)")
    addresses = robot_addresses(robot)  # every node must be addressable before anything is opened
    if opts.realtime:
        return _realtime_backend(robot, opts, plant, host_period, seed, injections, addresses, plant_robot)
    bus = open_bus(opts.interface, opts.channel, opts.bitrate)
    opened = [bus]
    try:
        link: Link = Link()
        if opts.emulate_ecus:
            ebus = open_bus(opts.interface, opts.channel, opts.bitrate)
            opened.append(ebus)
            link = EmulatorLink(EmulatedEcus(plant_robot or robot, ebus, plant, seed, host_period), opts.realtime)
        garbage = None
        if any(i.kind == "bus-garbage" for i in injections):
            gbus = open_bus(opts.interface, opts.channel, opts.bitrate)
            opened.append(gbus)
            garbage = _garbage(gbus, addresses, seed)
        return CanBackend(robot, bus, link, host_period, plant.ecu_period, injections, opts.can_log,
                          opts.reply_timeout, garbage)
    except BaseException:
        for b in opened:
            b.shutdown()
        raise


def _garbage(bus: can.BusABC, addresses: list[int], seed: int) -> GarbageSource:
    proto = Protocol()
    known = [(m.frame_id | a, m.length) for m in proto.db.messages for a in addresses]
    return GarbageSource(bus, np.random.default_rng([seed, 4]), known)


def _realtime_backend(robot: Robot, opts: CanOptions, plant: PlantOptions, host_period: float, seed: int,
                      injections: list[Injection] | tuple[Injection, ...], addresses: list[int],
                      plant_robot: Robot | None = None) -> CanBackend:
    """The host on msk's broker, the emulated ECUs in a process of their own (see module docstring)."""
    from msk.deploy.broker import Broker
    from msk.deploy.ecu_process import EcuProcess, ProcessLink

    if opts.interface not in ("virtual", "socketcand") or (opts.interface == "socketcand" and opts.channel):
        raise InputError("--realtime runs the emulated ECUs in a process of their own on msk's bus broker: use "
                         "--interface virtual (--channel names the broker's bus)")
    broker = Broker()
    opened: list[Any] = [broker]
    try:
        channel = broker.channel(opts.channel or "msk")
        ecus = EcuProcess(plant_robot or robot, channel, plant, seed, host_period, injections)
        opened.append(ecus)
        bus = open_bus("socketcand", channel)
        opened.append(bus)
        garbage = None
        if any(i.kind == "bus-garbage" for i in injections):
            gbus = open_bus("socketcand", channel)
            opened.append(gbus)
            garbage = _garbage(gbus, addresses, seed)
        return CanBackend(robot, bus, ProcessLink(ecus, broker), host_period, plant.ecu_period, injections,
                          opts.can_log, opts.reply_timeout, garbage)
    except BaseException:
        for o in reversed(opened):
            if isinstance(o, can.BusABC):
                o.shutdown()
            else:
                o.close()
        raise
