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
leaves the motors off) and argument checks.  A backend implements the underscore methods.
"""

from __future__ import annotations

import warnings
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from msk.core.errors import InputError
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


class Backend(ABC):
    """A robot (simulated or real) seen from the host: ECUs with their low-level laws, and sensors."""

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

    # ---- public API (shared rules) ---------------------------------------------------------------------
    def start(self, alpha0: np.ndarray | None = None, forces: float | np.ndarray = 0.0) -> Measurement:
        """Initialise every ECU and switch it on (Fig. B.1); returns the first measurement."""
        self._check_open()
        meas = self._start(alpha0, forces)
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
        self._command(sp)

    def step(self) -> Measurement:
        """Advance one high-level period and return the sensors' readings at its end."""
        self._check_open()
        return self._step()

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
            warnings.warn(f"{type(self).__name__} was not shut down; switching its motors off now",
                          ResourceWarning, stacklevel=1)
            try:
                self.shutdown()
            except Exception:  # pragma: no cover - interpreter shutdown
                pass

    def _check_open(self) -> None:
        if not self._open:
            raise InputError(f"{type(self).__name__} is shut down")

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
