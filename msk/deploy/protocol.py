"""msk's CAN protocol (docs/can.md): the DBC database ``msk.dbc`` read by cantools, identifiers, and the
mapping between frames and the arrays of :mod:`msk.ecu.low_level` (modes, gains, setpoints).

Classic CAN, 11-bit identifiers, 8-byte frames, 1 Mbit/s.  Identifier = ``(function << 7) | address``: the
DBC lists each message at address 0; a muscle's address is ``2 node + channel`` (robot.toml ``ecu``), a
joint sensor's is the joint's index.  Lower identifiers win arbitration: heartbeat, commands, on/off,
init, sensors, status, joints.

Values are scaled integers (Section 3.5 budgets 16-bit sensor values); a value outside its signal's range
is saturated (and counted), never wrapped.  A received frame with an unknown identifier, a wrong length,
an extended identifier or a remote request is garbage: :meth:`Protocol.decode` counts it and returns None.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from typing import Any

import can
import cantools
import numpy as np

from msk.core.errors import InputError
from msk.ecu import low_level as ll
from msk.ecu.dsc_ecu import G_LOCAL, S_FFW, S_LB, S_RATE, S_SEQ
from msk.model.robot import Robot

#: MuscleOn / MuscleOff must carry this byte (a stray one-byte frame does not switch a motor).
CONFIRM = 0xA5
#: MuscleInit.Part codes.
PART_MIDDLE, PART_FIRST, PART_LAST, PART_FIRST_LAST = 0, 1, 2, 3
PART_NAMES = {PART_MIDDLE: "middle", PART_FIRST: "first", PART_LAST: "last", PART_FIRST_LAST: "first_last"}
#: MuscleStatus.Ack codes.
ACK_PERIODIC, ACK_INIT, ACK_ON, ACK_OFF = 0, 1, 2, 3
#: The parameters a MuscleInit sequence carries: index 0 the law's mode, 1..G its gains.
INIT_COUNT = 1 + ll.G
#: Raw MuscleSensor.Force that marks an invalid reading (decoded as NaN).
FORCE_INVALID = 655.35

#: ControlType of MuscleCommand per low-level mode; DSC has two (ECU-side length rate or host feed-forward).
CONTROL_TYPES = {ll.MODE_VOLTAGE: 1, ll.MODE_FORCE_SS: 2, ll.MODE_FORCE_PD: 3, ll.MODE_POSITION: 4}
DSC_LOCAL, DSC_FFW = 5, 6


def muscle_address(node: int, channel: int) -> int:
    """The 7-bit address of the muscle on ``channel`` (0 or 1) of ECU ``node`` (1..63)."""
    return 2 * int(node) + int(channel)


def control_type(mode: int, gains: np.ndarray) -> int:
    """MuscleCommand.ControlType for a muscle running ``mode`` with ``gains`` (G,); 0 for MODE_OFF, which
    takes no commands."""
    if mode == ll.MODE_OFF:
        return 0
    if mode == ll.MODE_DSC:
        return DSC_LOCAL if gains[G_LOCAL] != 0.0 else DSC_FFW
    if mode not in CONTROL_TYPES:
        raise InputError(f"low-level mode {ll.MODE_NAMES.get(mode, mode)} cannot be commanded over CAN")
    return CONTROL_TYPES[mode]


def control_type_mode(ctype: int) -> int:
    """The low-level mode a ControlType commands."""
    if ctype in (DSC_LOCAL, DSC_FFW):
        return ll.MODE_DSC
    for mode, c in CONTROL_TYPES.items():
        if c == ctype:
            return mode
    return -1


# setpoint entries <-> MuscleCommand signals, per ControlType
_COMMAND_SIGNALS: dict[int, tuple[tuple[str, int], ...]] = {
    1: (("VoltageRef", ll.S_REF),),
    2: (("ForceRefSS", ll.S_REF),),
    3: (("ForceRefPD", ll.S_REF),),
    4: (("ThetaRef", ll.S_REF),),
    DSC_LOCAL: (("DscPhi1", ll.S_REF), ("DscLb", S_LB), ("DscRate", S_RATE)),
    DSC_FFW: (("DscFfwPhi1", ll.S_REF), ("DscFfw", S_FFW), ("DscFfwRate", S_RATE)),
}


@dataclass
class Frame:
    """A decoded frame: message ``name``, ``address`` (muscle or joint; 0 for the heartbeat), signal values."""

    name: str
    address: int
    values: dict[str, Any]


@dataclass
class Counters:
    """Frames that were ignored (garbage) and values that were saturated to their signal's range."""

    unknown_id: int = 0
    wrong_length: int = 0
    undecodable: int = 0
    saturated: int = 0

    @property
    def garbage(self) -> int:
        return self.unknown_id + self.wrong_length + self.undecodable

    def to_dict(self) -> dict[str, int]:
        return {"garbage": self.garbage, "unknown_id": self.unknown_id, "wrong_length": self.wrong_length,
                "undecodable": self.undecodable, "saturated": self.saturated}


class Protocol:
    """The DBC database and the frame <-> value mapping (see module docstring)."""

    def __init__(self) -> None:
        path = resources.files("msk.deploy").joinpath("msk.dbc")
        self.db = cantools.database.load_string(path.read_text(), database_format="dbc")
        self.messages = {m.name: m for m in self.db.messages}
        self._by_function = {m.frame_id >> 7: m for m in self.db.messages}
        self._ranges = {m.name: {s.name: (s.minimum, s.maximum) for s in m.signals} for m in self.db.messages}
        self.counters = Counters()

    def frame_id(self, name: str, address: int = 0) -> int:
        return self.messages[name].frame_id | int(address)

    def encode(self, name: str, address: int, values: dict[str, float], timestamp: float = 0.0) -> can.Message:
        """A frame of message ``name`` to/from ``address``; each value saturated to its signal's range."""
        msg = self.messages[name]
        ranges = self._ranges[name]
        data: dict[str, float] = {}
        for k, v in values.items():
            lo, hi = ranges[k]
            x = float(v)
            if lo is not None and x < lo:
                x, self.counters.saturated = lo, self.counters.saturated + 1
            elif hi is not None and x > hi:
                x, self.counters.saturated = hi, self.counters.saturated + 1
            data[k] = x
        payload = msg.encode(data, strict=False)
        return can.Message(arbitration_id=msg.frame_id | int(address), data=payload, is_extended_id=False,
                           timestamp=timestamp)

    def decode(self, frame: can.Message) -> Frame | None:
        """The frame's message and values, or None (counted) if it is garbage."""
        c = self.counters
        if frame.is_extended_id or frame.is_remote_frame or frame.is_error_frame:
            c.unknown_id += 1
            return None
        msg = self._by_function.get(frame.arbitration_id >> 7)
        if msg is None:
            c.unknown_id += 1
            return None
        if frame.dlc != msg.length or len(frame.data) != msg.length:
            c.wrong_length += 1
            return None
        try:
            values = msg.decode(bytes(frame.data), decode_choices=False, scaling=True)
        except Exception:  # cantools raises several types for a malformed payload
            c.undecodable += 1
            return None
        return Frame(msg.name, frame.arbitration_id & 0x7F, values)

    # ---- the low-level law's parameters and commands --------------------------------------------------------
    def init_frames(self, address: int, mode: int, gains: np.ndarray) -> list[can.Message]:
        """The MuscleInit sequence (first ... last) loading ``mode`` and ``gains`` (G,) into a muscle."""
        params = [float(mode), *[float(g) for g in gains]]
        out = []
        for i, value in enumerate(params):
            part = PART_FIRST if i == 0 else PART_LAST if i == len(params) - 1 else PART_MIDDLE
            out.append(self.encode("MuscleInit", address, {"Index": i, "Part": part, "Count": len(params),
                                                           "Value": value}))
        return out

    def command_frame(self, address: int, ctype: int, setpoint: np.ndarray, seq: int) -> can.Message:
        """A MuscleCommand of ControlType ``ctype`` carrying ``setpoint`` (S,)."""
        values: dict[str, float] = {"ControlType": ctype, "Seq": seq % 16}
        for sig, col in _COMMAND_SIGNALS[ctype]:
            values[sig] = setpoint[col]
        return self.encode("MuscleCommand", address, values)

    @staticmethod
    def command_setpoint(values: dict[str, Any], out: np.ndarray) -> int:
        """Write a decoded MuscleCommand's references into the setpoint row ``out`` (S,); returns its
        ControlType (-1 if unknown)."""
        ctype = int(values["ControlType"])
        sigs = _COMMAND_SIGNALS.get(ctype)
        if sigs is None:
            return -1
        for sig, col in sigs:
            out[col] = float(values[sig])
        out[S_SEQ] = float(values["Seq"])
        return ctype


def frame_bits(dlc: int, extended: bool = False) -> int:
    """Worst-case length of a classic CAN data frame with ``dlc`` data bytes [bit]: the 34 (11-bit id) or
    54 (29-bit id) header bits and the data are bit-stuffed (at most one stuff bit per four bits after the
    first), then CRC delimiter, ACK, end of frame and the 3-bit interframe space (13 bits, not stuffed)."""
    g = 54 if extended else 34
    return g + 8 * dlc + 13 + math.floor((g + 8 * dlc - 1) / 4)


def robot_addresses(robot: Robot) -> list[int]:
    """Each muscle's address, in robot.toml order; refuses nodes that do not fit the 7-bit address."""
    out = []
    for mu in robot.muscles:
        if not 1 <= mu.ecu_node <= 63:
            raise InputError(f"muscle {mu.name}: ECU node {mu.ecu_node} does not fit msk's CAN addressing "
                             "(nodes 1..63)")
        out.append(muscle_address(mu.ecu_node, mu.ecu_channel))
    return out
