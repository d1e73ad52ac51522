"""The ECU state machine of Fig. B.1, one instance per muscle (two per ECU), shared by the simulator's
emulated ECUs and the CAN ECU emulation.

States: ``uninitialized`` (after power on) -> ``initialize`` (MuscleInitMsg first ... last carry the
law's parameters) -> ``off`` (motor off) <-> ``on`` (MuscleOnMsg / MuscleOffMsg; the low-level law runs
at the ECU rate) and ``error`` (motor off, fail-silent: it stops replying) on a protocol error, a hardware
failure or when no HeartBeatMsg arrived for more than 200 ms.  From ``error`` only a new MuscleInitMsg
(first) leads back to ``initialize``.

Every message in every state (the table docs/can.md prints and tests/ecu/test_state.py checks):

==================  =============  ===========================  ==========  ===========  =====
message             uninitialized  initialize                   off         on           error
==================  =============  ===========================  ==========  ===========  =====
MuscleInit(first)   initialize     initialize (restart)         initialize  initialize   initialize
MuscleInit(middle)  protocol err.  initialize (index in order)  prot. err.  prot. err.   --
MuscleInit(last)    protocol err.  off (index = count - 1)      prot. err.  prot. err.   --
MuscleOn            protocol err.  protocol error               on          on           --
MuscleOff           uninitialized  protocol error               off         off          --
MuscleCommand       protocol err.  protocol error               ignored     executed     --
HeartBeat           recorded       recorded                     recorded    recorded     --
==================  =============  ===========================  ==========  ===========  =====

(-- : ignored, the ECU is silent.)  A MuscleInit frame whose index is out of order, a MuscleCommand whose
control type is not the law that was loaded, and a MuscleInit(last) that leaves the parameters incomplete
are protocol errors too.  Heartbeat timeout: in ``off`` and ``on``, more than 200 ms since the last
HeartBeatMsg puts the ECU into ``error``.
"""

from __future__ import annotations

from enum import Enum


class EcuState(str, Enum):
    UNINITIALIZED = "uninitialized"
    INITIALIZE = "initialize"
    OFF = "off"
    ON = "on"
    ERROR = "error"


#: Numeric codes of the states on the bus (MuscleStatus.State, MuscleSensor.State).
STATE_CODES = {EcuState.UNINITIALIZED: 0, EcuState.INITIALIZE: 1, EcuState.OFF: 2, EcuState.ON: 3,
               EcuState.ERROR: 4}
#: Error codes on the bus (MuscleStatus.ErrorCode).
ERROR_NONE, ERROR_PROTOCOL, ERROR_HARDWARE, ERROR_HEARTBEAT = 0, 1, 2, 3

#: Heartbeat timeout of Fig. B.1 [s].
HEARTBEAT_TIMEOUT = 0.2


class EcuStateMachine:
    """Fig. B.1 for one muscle.  ``motor_on`` is True only in the On state."""

    def __init__(self, name: str = "") -> None:
        self.name = name
        self.state = EcuState.UNINITIALIZED
        self.last_heartbeat: float | None = None
        self.error_reason: str | None = None
        self.error_code = ERROR_NONE
        self.t_error: float | None = None
        self._next_index = 0
        self._count = 0

    @property
    def motor_on(self) -> bool:
        return self.state is EcuState.ON

    @property
    def replies(self) -> bool:
        """Fail-silent: an ECU in its error state does not answer."""
        return self.state is not EcuState.ERROR

    @property
    def init_count(self) -> int:
        """MuscleInit frames accepted in the current sequence."""
        return self._next_index

    def _error(self, reason: str, t: float, code: int = ERROR_PROTOCOL) -> None:
        if self.state is not EcuState.ERROR:
            self.state = EcuState.ERROR
            self.error_reason = reason
            self.error_code = code
            self.t_error = t

    def init_msg(self, part: str, t: float = 0.0, index: int | None = None, count: int | None = None) -> None:
        """A MuscleInitMsg: ``part`` is ``first``, ``middle``, ``last`` or ``first_last`` (a one-frame
        sequence); ``index`` of ``count`` when the frame carries them (checked: in order, complete)."""
        if part in ("first", "first_last"):
            self.state = EcuState.INITIALIZE
            self.error_reason = None
            self.error_code = ERROR_NONE
            self.t_error = None
            if index not in (None, 0):
                self._error(f"protocol error: MuscleInitMsg(first) with index {index}", t)
                return
            self._next_index, self._count = 1, int(count or 0)
            if part == "first_last":
                self._finish_init(t)
            return
        if self.state is EcuState.ERROR:
            return
        if self.state is not EcuState.INITIALIZE:
            self._error("protocol error: MuscleInitMsg out of sequence", t)
            return
        if index is not None and index != self._next_index:
            self._error(f"protocol error: MuscleInitMsg index {index}, expected {self._next_index}", t)
            return
        self._next_index += 1
        if part == "last":
            self._finish_init(t)

    def _finish_init(self, t: float) -> None:
        if self._count and self._next_index != self._count:
            self._error(f"protocol error: MuscleInitMsg(last) after {self._next_index} of {self._count} "
                        "parameters", t)
            return
        self.state = EcuState.OFF

    def on_msg(self, t: float = 0.0) -> None:
        if self.state is EcuState.OFF:
            self.state = EcuState.ON
        elif self.state is not EcuState.ON and self.state is not EcuState.ERROR:
            self._error("protocol error: MuscleOnMsg before initialisation", t)

    def off_msg(self, t: float = 0.0) -> None:
        if self.state is EcuState.ON:
            self.state = EcuState.OFF
        elif self.state is EcuState.INITIALIZE:
            self._error("protocol error: MuscleOffMsg during initialisation", t)

    def command_msg(self, t: float = 0.0, type_matches: bool = True) -> bool:
        """A MuscleCommand; True if the law executes it (On state and the control type that was loaded)."""
        if self.state is EcuState.ON:
            if not type_matches:
                self._error("protocol error: MuscleCommand of another control type than the one loaded", t)
                return False
            return True
        if self.state in (EcuState.UNINITIALIZED, EcuState.INITIALIZE):
            self._error("protocol error: MuscleCommand before initialisation", t)
        return False

    def heartbeat(self, t: float) -> None:
        if self.state is not EcuState.ERROR:
            self.last_heartbeat = t

    def protocol_error(self, t: float, what: str = "protocol error") -> None:
        self._error(what, t, ERROR_PROTOCOL)

    def hardware_failure(self, t: float, what: str = "hardware failure") -> None:
        self._error(what, t, ERROR_HARDWARE)

    def tick(self, t: float) -> None:
        """Advance the ECU's clock: a heartbeat older than 200 ms puts an On/Off ECU into its error state."""
        if self.state in (EcuState.ON, EcuState.OFF) and self.last_heartbeat is not None \
                and t - self.last_heartbeat > HEARTBEAT_TIMEOUT + 1e-9:
            self._error("no HeartBeatMsg for more than 200 ms", t, ERROR_HEARTBEAT)

    def initialize(self, t: float = 0.0) -> None:
        """The host's whole init sequence (first ... last) in one call."""
        self.init_msg("first", t)
        self.init_msg("last", t)
        self.heartbeat(t)
