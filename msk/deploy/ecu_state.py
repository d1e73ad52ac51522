"""The ECU state machine of Fig. B.1, one instance per muscle (two per ECU), shared by the simulator's
emulated ECUs and the CAN ECU emulation.

States: ``uninitialized`` (after power on) -> ``initialize`` (MuscleInitMsg first ... last carry the
law's parameters) -> ``off`` (motor off) <-> ``on`` (MuscleOnMsg / MuscleOffMsg; the low-level law runs
at the ECU rate) and ``error`` (motor off, fail-silent: it stops replying) on a protocol error, a hardware
failure or when no HeartBeatMsg arrived for more than 200 ms.  From ``error`` only a new MuscleInitMsg
(first) leads back to ``initialize``.
"""

from __future__ import annotations

from enum import Enum


class EcuState(str, Enum):
    UNINITIALIZED = "uninitialized"
    INITIALIZE = "initialize"
    OFF = "off"
    ON = "on"
    ERROR = "error"


#: Heartbeat timeout of Fig. B.1 [s].
HEARTBEAT_TIMEOUT = 0.2


class EcuStateMachine:
    """Fig. B.1 for one muscle.  ``motor_on`` is True only in the On state."""

    def __init__(self, name: str = "") -> None:
        self.name = name
        self.state = EcuState.UNINITIALIZED
        self.last_heartbeat: float | None = None
        self.error_reason: str | None = None
        self.t_error: float | None = None

    @property
    def motor_on(self) -> bool:
        return self.state is EcuState.ON

    @property
    def replies(self) -> bool:
        """Fail-silent: an ECU in its error state does not answer."""
        return self.state is not EcuState.ERROR

    def _error(self, reason: str, t: float) -> None:
        if self.state is not EcuState.ERROR:
            self.state = EcuState.ERROR
            self.error_reason = reason
            self.t_error = t

    def init_msg(self, part: str, t: float = 0.0) -> None:
        """A MuscleInitMsg: ``part`` is ``first``, ``middle`` or ``last``."""
        if part == "first":
            self.state = EcuState.INITIALIZE
            self.error_reason = None
            self.t_error = None
        elif self.state is EcuState.INITIALIZE:
            if part == "last":
                self.state = EcuState.OFF
        elif self.state is not EcuState.ERROR:
            self._error("protocol error: MuscleInitMsg out of sequence", t)

    def on_msg(self, t: float = 0.0) -> None:
        if self.state is EcuState.OFF:
            self.state = EcuState.ON
        elif self.state is not EcuState.ON and self.state is not EcuState.ERROR:
            self._error("protocol error: MuscleOnMsg before initialisation", t)

    def off_msg(self, t: float = 0.0) -> None:
        if self.state is EcuState.ON:
            self.state = EcuState.OFF

    def heartbeat(self, t: float) -> None:
        self.last_heartbeat = t

    def protocol_error(self, t: float, what: str = "protocol error") -> None:
        self._error(what, t)

    def hardware_failure(self, t: float, what: str = "hardware failure") -> None:
        self._error(what, t)

    def tick(self, t: float) -> None:
        """Advance the ECU's clock: a heartbeat older than 200 ms puts an On/Off ECU into its error state."""
        if self.state in (EcuState.ON, EcuState.OFF) and self.last_heartbeat is not None \
                and t - self.last_heartbeat > HEARTBEAT_TIMEOUT:
            self._error("no HeartBeatMsg for more than 200 ms", t)

    def initialize(self, t: float = 0.0) -> None:
        """The host's whole init sequence (first ... last) in one call."""
        self.init_msg("first", t)
        self.init_msg("last", t)
        self.heartbeat(t)
