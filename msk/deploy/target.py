"""``--target can``: the host driver on a bus, with emulated ECUs on the same bus when asked.

    backend = can_backend(robot, CanOptions(interface="virtual", emulate_ecus=True), ...)

opens the host's bus handle, and with ``emulate_ecus`` a second handle for :class:`EmulatedEcus` (the
simulator's plant behind the ECUs' state machines and laws), lockstep with simulated time unless
``realtime``; a ``bus-garbage`` drill gets a third handle of its own.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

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
                seed: int = 0, injections: list[Injection] | tuple[Injection, ...] = ()) -> CanBackend:
    """The host driver on ``opts.interface``/``opts.channel`` (see module docstring)."""
    plant = plant or PlantOptions()
    if opts.realtime and not opts.emulate_ecus:
        raise InputError("--realtime applies to --emulate-ecus (on a robot the bus always runs in real time)")
    addresses = robot_addresses(robot)  # every node must be addressable before anything is opened
    bus = open_bus(opts.interface, opts.channel, opts.bitrate)
    opened = [bus]
    try:
        link: Link = Link()
        if opts.emulate_ecus:
            ebus = open_bus(opts.interface, opts.channel, opts.bitrate)
            opened.append(ebus)
            link = EmulatorLink(EmulatedEcus(robot, ebus, plant, seed, host_period), opts.realtime)
        garbage = None
        if any(i.kind == "bus-garbage" for i in injections):
            gbus = open_bus(opts.interface, opts.channel, opts.bitrate)
            opened.append(gbus)
            proto = Protocol()
            known = [(m.frame_id | a, m.length) for m in proto.db.messages for a in addresses]
            garbage = GarbageSource(gbus, np.random.default_rng([seed, 4]), known)
        return CanBackend(robot, bus, link, host_period, plant.ecu_period, injections, opts.can_log,
                          opts.reply_timeout, garbage)
    except BaseException:
        for b in opened:
            b.shutdown()
        raise
