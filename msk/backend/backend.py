"""The one small interface that controllers and ``msk collect`` are written against.

Both the built-in simulator (:class:`msk.sim.backend.SimBackend`) and the CAN bus driver
(:class:`msk.deploy.host.CanBackend`) implement it, so a
controller never knows which one it talks to:

    with make_backend(...) as be:
        meas = be.start(alpha0)               # ECUs initialised and on; first readings
        be.configure(mode, gains)             # the low-level law every ECU runs (MuscleInitMsg parameters)
        while ...:
            be.command(setpoints)             # per-muscle setpoints for the next high-level period
            meas = be.step()                  # advance one high-level period, read the sensors

The base class owns the shared rules: lifetime (a context manager; :meth:`shutdown` is safe twice and
leaves the motors off), argument checks, the fault drills (:meth:`inject`: one
:class:`~msk.backend.faults.InjectionSchedule`, fired at the start of the period it falls in; a backend
implements only the effect of each kind) and the record of the fault that ended the job (:attr:`fault`).
What the caller may ask besides: :attr:`can_log` (the CAN log written, None without a bus) and
:meth:`summary` (the bus figures, None without a bus).  A backend implements the underscore methods.
"""

from __future__ import annotations

import warnings
from abc import ABC, abstractmethod
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from msk.backend.faults import Fault, Injection, InjectionSchedule, validate_injection
from msk.core.errors import FaultError, InputError
from msk.ecu import low_level as ll
from msk.model.robot import Robot


@dataclass
class Measurement:
    """What the host knows after a high-level period.

    t [s] robot time; alpha (nq) the joint sensors' newest samples; v (nv) joint velocities where a sensor
    reports them (NaN elsewhere); joint_time (per joint) the sample time of each joint's reading [s];
    joint_fresh (per joint) whether the reading is new; per muscle, as the ECUs report them: theta [rad],
    theta_dot [rad/s], force [N], current [A], voltage [V] (mean over the period).
    """

    t: float
    alpha: np.ndarray
    v: np.ndarray
    joint_time: np.ndarray
    joint_fresh: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray
    force: np.ndarray
    current: np.ndarray
    voltage: np.ndarray
    extra: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True)
class BusSummary:
    """Bus figures of a run on a CAN bus: the CAN log and its frame count, the protocol's counters
    (garbage frames ignored, values saturated; msk.deploy.protocol.Counters), the garbage the emulated ECUs
    ignored (None on a robot), how many muscles acknowledged the final MuscleOff, which did not (after every
    retry), which did only once re-armed out of their fail-silent Error state, the real-time deadline figures
    (None in lockstep), the emulated ECUs' own figures in real time and the muscles switched off during the
    run (:meth:`Backend.switch_off`, a rupture: name -> robot time [s] of the acknowledged MuscleOff)
    (docs/contracts.md, run summary)."""

    can_log: str | None
    frames: int | None
    counters: dict[str, int]
    ecu_garbage: int | None
    off_acknowledged: int
    off_unacknowledged: list[str] = field(default_factory=list)
    off_rearmed: list[str] = field(default_factory=list)
    deadline: dict[str, Any] | None = None
    ecus: dict[str, Any] | None = None
    switched_off: dict[str, float] = field(default_factory=dict)


    def to_dict(self) -> dict[str, Any]:
        c: dict[str, Any] = dict(self.counters)
        if self.ecu_garbage is not None:
            c["ecu_garbage"] = self.ecu_garbage
        out = {"can_log": self.can_log, "frames": self.frames, **c, "off_acknowledged": self.off_acknowledged,
               "off_unacknowledged": list(self.off_unacknowledged), "off_rearmed": list(self.off_rearmed),
               "deadline": self.deadline, "switched_off": dict(self.switched_off)}
        if self.ecus is not None:
            out["ecus"] = self.ecus
        return out


class Backend(ABC):
    """A robot (simulated or real) seen from the host: ECUs with their low-level laws, and sensors."""

    #: what :func:`msk.backend.faults.validate_injection` checks injections against: ``sim`` or ``can``
    target: ClassVar[str] = "sim"

    def __init__(self, robot: Robot, host_period: float, ecu_period: float) -> None:
        if not host_period > 0 or not ecu_period > 0:
            raise InputError("control periods must be positive")
        ratio = host_period / ecu_period
        if abs(ratio - round(ratio)) > 1e-9:
            raise InputError(f"the host period ({host_period} s) must be a multiple of the ECU period "
                             f"({ecu_period} s)")
        self.robot = robot
        self.host_period = float(host_period)
        self.ecu_period = float(ecu_period)
        self.ticks_per_period = int(round(ratio))
        self.m = len(robot.muscles)
        self._open = True
        self._started = False
        self._schedule = InjectionSchedule()
        self._fault: Fault | None = None
        self._can_log: str | None = None

    # ---- public API (shared rules) ---------------------------------------------------------------------
    def start(self, alpha0: np.ndarray | None = None, forces: float | np.ndarray = 0.0) -> Measurement:
        """Initialise every ECU and switch it on (Fig. B.1); returns the first measurement."""
        self._check_open()
        try:
            meas = self._start(alpha0, forces)
        except FaultError as e:
            self._fault = Fault.from_error(e)
            raise
        self._started = True
        return meas

    def configure(self, mode: int | np.ndarray, gains: np.ndarray) -> None:
        """Load the low-level law ``mode`` (msk.ecu.low_level MODE_*) with per-muscle ``gains`` (m x G)."""
        self._check_open()
        g = np.asarray(gains, dtype=float)
        if g.shape != (self.m, ll.G):
            raise InputError(f"gains must have shape ({self.m}, {ll.G}), got {g.shape}")
        self._configure(np.broadcast_to(np.asarray(mode, dtype=np.int64), (self.m,)).copy(), g)

    def command(self, setpoint: np.ndarray) -> None:
        """Per-muscle setpoints (m x S, or (m,) for the first entry) held until the next command."""
        self._check_open()
        sp = np.asarray(setpoint, dtype=float)
        if sp.ndim == 1:
            full = np.zeros((self.m, ll.S))
            full[:, 0] = sp
            sp = full
        if sp.shape != (self.m, ll.S):
            raise InputError(f"setpoints must have shape ({self.m}, {ll.S}), got {sp.shape}")
        try:
            self._command(sp)
        except FaultError as e:
            self._fault = Fault.from_error(e)
            raise

    def step(self) -> Measurement:
        """Advance one high-level period and return the sensors' readings at its end.  The injections due
        in this period (``t < t_start + host_period``) take effect first, in time order."""
        self._check_open()
        for inj in self._schedule.due(self._time() + self.host_period):
            self._apply_injection(inj)
        try:
            return self._step()
        except FaultError as e:
            self._fault = Fault.from_error(e)
            raise

    def inject(self, injection: Injection | Iterable[Injection]) -> None:
        """Schedule fault drills (``--inject``): each takes effect at the start of the high-level period its
        time ``t`` [s] of robot time falls in, once.  InputError (exit 2) for one that names no node or
        muscle of the robot or that this backend cannot stage."""
        self._check_open()
        items = [injection] if isinstance(injection, Injection) else list(injection)
        for inj in items:
            validate_injection(self.robot, inj, target=self.target)
            self._check_injection(inj)
        for inj in items:
            self._schedule.add(inj)

    def switch_off(self, muscle: int) -> None:
        """Switch muscle index ``muscle`` off for the rest of the run (its motor unpowered: MuscleOff on CAN,
        the ECU's Off state on the simulator) and send it no more commands; the others run on.  Used when
        its tendon ruptured (msk.control.rupture).  Safe twice."""
        self._check_open()
        if not 0 <= int(muscle) < self.m:
            raise InputError(f"switch_off: no muscle index {muscle} (the robot has {self.m})")
        try:
            self._switch_off(int(muscle))
        except FaultError as e:
            self._fault = Fault.from_error(e)
            raise

    @property
    def pending_injections(self) -> tuple[Injection, ...]:
        """The injections that have not fired yet, in time order."""
        return self._schedule.pending

    @property
    def fault(self) -> Fault | None:
        """The fault that ended the job (times in robot time [s]), None while there was none."""
        return self._fault

    @property
    def can_log(self) -> str | None:
        """The CAN log this backend writes (None: no bus, or not logged)."""
        return self._can_log

    def summary(self) -> BusSummary | None:
        """Bus figures for the run summary (None: no bus)."""
        return None

    def shutdown(self) -> None:
        """Motors off and the connection closed.  Safe to call twice."""
        if not self._open:
            return
        self._open = False
        self._shutdown()

    @property
    def t(self) -> float:
        return self._time()

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown()

    def __del__(self) -> None:
        if getattr(self, "_open", False):
            try:  # (at interpreter exit the warnings module may already be torn down: the shutdown still runs)
                warnings.warn(f"{type(self).__name__} was not shut down; switching its motors off now",
                              ResourceWarning, stacklevel=1)
            except Exception:  # pragma: no cover - interpreter shutdown
                pass
            try:
                self.shutdown()
            except Exception:  # pragma: no cover - interpreter shutdown
                pass

    def _check_open(self) -> None:
        if not self._open:
            raise InputError(f"{type(self).__name__} is shut down")

    def _apply_injection(self, inj: Injection) -> None:
        """The effect of one injection (design.md "Fault drills"), by kind."""
        if inj.kind == "heartbeat-loss":
            self._stop_heartbeat(inj.t)
        elif inj.kind == "ecu-silent":
            self._silence_node(int(inj.arg or 0), inj.t)
        elif inj.kind == "sensor-nan":
            self._nan_sensor(self.robot.muscle_names.index(inj.arg or ""), inj.t)
        elif inj.kind == "bus-garbage":
            self._bus_garbage(inj.t)
        elif inj.kind == "rupture":
            self._rupture_tendon(self.robot.muscle_names.index(inj.muscle or ""), inj.t)
        elif inj.kind == "slip":
            self._slip_tendon(self.robot.muscle_names.index(inj.muscle or ""), inj.slip_m, inj.t)

    def _check_injection(self, inj: Injection) -> None:
        """Refuse (InputError) an injection this backend cannot stage (beyond validate_injection)."""
        return None

    # ---- fault drills: the effect of each kind ---------------------------------------------------------
    @abstractmethod
    def _stop_heartbeat(self, t: float) -> None:
        """heartbeat-loss: the host stops broadcasting its HeartBeat from robot time ``t`` [s]."""

    @abstractmethod
    def _silence_node(self, node: int, t: float) -> None:
        """ecu-silent: the ECU ``node`` stops answering at ``t`` [s]."""

    @abstractmethod
    def _nan_sensor(self, muscle: int, t: float) -> None:
        """sensor-nan: muscle index ``muscle``'s force sensor reads NaN from ``t`` [s]."""

    @abstractmethod
    def _bus_garbage(self, t: float) -> None:
        """bus-garbage: malformed frames on the bus from ``t`` [s]."""

    def _rupture_tendon(self, muscle: int, t: float) -> None:
        """rupture: muscle index ``muscle``'s tendon breaks at ``t`` [s] (a backend with a plant behind it)."""
        raise InputError(f"--inject rupture: {type(self).__name__} has no plant to stage it")

    def _slip_tendon(self, muscle: int, slip: float, t: float) -> None:
        """slip: muscle index ``muscle``'s tendon slips ``slip`` [m] on its spindle at ``t`` [s]."""
        raise InputError(f"--inject slip: {type(self).__name__} has no plant to stage it")

    def _switch_off(self, muscle: int) -> None:
        """Muscle index ``muscle``'s motor off for good, no more commands to it (see :meth:`switch_off`)."""
        raise InputError(f"{type(self).__name__} cannot switch one muscle off")

    # ---- to implement ---------------------------------------------------------------------------------
    @abstractmethod
    def _start(self, alpha0: np.ndarray | None, forces: float | np.ndarray) -> Measurement: ...

    @abstractmethod
    def _configure(self, mode: np.ndarray, gains: np.ndarray) -> None: ...

    @abstractmethod
    def _command(self, setpoint: np.ndarray) -> None: ...

    @abstractmethod
    def _step(self) -> Measurement: ...

    @abstractmethod
    def _shutdown(self) -> None: ...

    @abstractmethod
    def _time(self) -> float: ...
