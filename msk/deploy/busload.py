"""Bus load of msk's CAN traffic with real frame overhead (``msk deploy bus-load``), next to the thesis'
payload-only estimate of Eq. 3.1.

Per high-level period the host sends one HeartBeat and one MuscleCommand per muscle; each ECU answers
with one MuscleSensor per muscle and every tenth period a MuscleStatus; the joint-sensor node sends one
JointAngle per revolute joint and a JointQuat + JointQuatInfo per spherical joint.  Each frame is counted
at its worst-case length (:func:`msk.deploy.protocol.frame_bits`: header, data, worst-case bit stuffing,
CRC delimiter, ACK, end of frame, interframe space).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from msk.core.errors import InputError
from msk.deploy.emulator import STATUS_EVERY
from msk.deploy.protocol import Protocol, frame_bits
from msk.model.robot import Robot

#: Eq. 3.1: per muscle and period 4 bit control type + one 16-bit command + three 16-bit sensor values.
EQ31_BITS_PER_MUSCLE = (4 + 16) + 3 * 16
#: The load above which msk warns.
WARN_LOAD = 0.70


@dataclass
class BusLoadRow:
    message: str
    direction: str
    dlc: int
    per_second: float
    bits_worst: int
    bits_nominal: int

    @property
    def load_worst(self) -> float:
        return self.per_second * self.bits_worst


#: The most muscles msk's CAN addressing holds: ECU nodes 1..63, two channels each.
MAX_MUSCLES = 126


def eq31(muscles: int, rate: float) -> float:
    """Eq. 3.1: BDW = muscles * ((4 + 16) + 3 * 16) bit * rate [bit/s] (payload only)."""
    return muscles * EQ31_BITS_PER_MUSCLE * rate


def bus_load(robot: Robot, rate: float = 200.0, bitrate: float = 1e6, muscles: int | None = None) -> dict[str, Any]:
    """The traffic of ``robot`` (or of ``muscles`` muscles with the robot's joints) at ``rate`` [Hz] on a bus
    of ``bitrate`` [bit/s]: per-message rows and totals (see module docstring)."""
    from msk.core import checks

    checks.in_range(rate, "--rate", 0.1, 1e5, unit="Hz")
    checks.in_range(bitrate, "--bitrate", 1e4, 8e6, unit="bit/s")  # classic CAN 10 kbit/s .. CAN FD 8 Mbit/s
    m = len(robot.muscles) if muscles is None else int(muscles)
    if not 1 <= m <= MAX_MUSCLES:
        raise InputError(f"--muscles must be in 1..{MAX_MUSCLES} (63 ECU nodes x 2 channels of msk's CAN "
                         f"addressing), got {m}")
    proto = Protocol()
    n_rev = sum(1 for j in robot.skeleton.joints if j.kind != "spherical")
    n_sph = sum(1 for j in robot.skeleton.joints if j.kind == "spherical")
    plan = [("HeartBeat", "host -> ECUs", 1.0), ("MuscleCommand", "host -> ECU", float(m)),
            ("MuscleSensor", "ECU -> host", float(m)), ("MuscleStatus", "ECU -> host", m / STATUS_EVERY),
            ("JointAngle", "joints -> host", float(n_rev)), ("JointQuat", "joints -> host", float(n_sph)),
            ("JointQuatInfo", "joints -> host", float(n_sph))]
    rows = []
    for name, direction, per_period in plan:
        if per_period == 0:
            continue
        dlc = proto.messages[name].length
        rows.append(BusLoadRow(name, direction, dlc, per_period * rate, frame_bits(dlc),
                               47 + 8 * dlc))
    worst = sum(r.load_worst for r in rows)
    nominal = sum(r.per_second * r.bits_nominal for r in rows)
    return {
        "robot": robot.name, "muscles": m, "rate": rate, "bitrate": bitrate,
        "rows": [{"message": r.message, "direction": r.direction, "dlc": r.dlc, "frames_per_s": r.per_second,
                  "bits_worst": r.bits_worst, "bit_per_s_worst": r.load_worst} for r in rows],
        "frames_per_s": sum(r.per_second for r in rows),
        "bit_per_s_worst": worst, "bit_per_s_nominal": nominal,
        "load_worst": worst / bitrate, "load_nominal": nominal / bitrate,
        "eq31_bit_per_s": eq31(m, rate), "eq31_load": eq31(m, rate) / bitrate,
        "warn": worst / bitrate > WARN_LOAD,
    }
