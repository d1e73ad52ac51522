"""Fault drills: ``--inject KIND[:ARG]@T`` (docs/contracts.md), shared by the simulator and the CAN target.

* ``heartbeat-loss``: the host stops broadcasting its HeartBeatMsg; every ECU must be in Error, motors off,
  within 200 ms (+ one period) of the last heartbeat (Fig. B.1);
* ``ecu-silent:NODE``: the ECU of that node stops answering; the host must notice within 3 periods and
  switch every muscle off;
* ``sensor-nan:MUSCLE``: that muscle's force sensor reads NaN; a fault, and no NaN may reach a command;
* ``bus-garbage``: malformed frames on the bus (unknown identifiers, wrong lengths); counted and ignored by
  the host and the ECUs, the run completes (CAN target only: the simulator has no bus);
* ``rupture:MUSCLE``: that muscle's tendon breaks: it pulls nothing at either end and the motor spins free
  against its own friction (the plant of the simulator or of the emulated ECUs); the host must detect it
  within 20 ms, switch the muscle off and go on without it, or stop safely (msk.control.rupture);
* ``slip:MUSCLE:MM``: that muscle's tendon slips MM millimetres on its spindle: its rest length l0 grows by
  MM mm at once (negative: shorter); the force loop re-tensions it.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterable
from dataclasses import dataclass, replace
from typing import Any

from msk.core.errors import FaultError, InputError
from msk.model.robot import Robot

INJECTION_KINDS = ("heartbeat-loss", "ecu-silent", "sensor-nan", "bus-garbage", "rupture", "slip")
#: the drills that act on a tendon of the plant (staged by the simulator or the emulated ECUs)
TENDON_KINDS = ("rupture", "slip")
#: the largest slip [mm] ``slip:MUSCLE:MM`` accepts (a tendon is a few hundred millimetres long)
MAX_SLIP_MM = 100.0


@dataclass(frozen=True)
class Injection:
    """A fault to inject at robot time ``t`` [s]: ``kind`` with an optional ``arg`` (a node or a muscle)."""

    kind: str
    t: float
    arg: str | None = None

    @staticmethod
    def parse(spec: str) -> Injection:
        """``KIND[:ARG]@T``, e.g. ``heartbeat-loss@2.0``, ``ecu-silent:3@1.5``, ``sensor-nan:biceps@4``,
        ``rupture:biceps@12``, ``slip:triceps:10@8`` (10 mm)."""
        if "@" not in spec:
            raise InputError(f"--inject {spec!r}: expected KIND[:ARG]@T, e.g. heartbeat-loss@2.0")
        what, _, t_s = spec.rpartition("@")
        kind, _, arg = what.partition(":")
        if kind not in INJECTION_KINDS:
            raise InputError(f"--inject {spec!r}: unknown fault kind {kind!r}; valid: {', '.join(INJECTION_KINDS)}")
        try:
            t = float(t_s)
        except ValueError:
            raise InputError(f"--inject {spec!r}: {t_s!r} is not a time in seconds") from None
        if not math.isfinite(t) or t < 0:
            raise InputError(f"--inject {spec!r}: the time must be a finite number of seconds >= 0, got {t_s!r}")
        if kind in ("ecu-silent", "sensor-nan", "rupture") and not arg:
            raise InputError(f"--inject {spec!r}: {kind} needs an argument ({kind}:NODE@T or {kind}:MUSCLE@T)")
        if kind == "slip":
            muscle, _, mm_s = arg.partition(":")
            try:
                mm = float(mm_s)
            except ValueError:
                mm = float("nan")
            if not muscle or not math.isfinite(mm) or mm == 0 or abs(mm) > MAX_SLIP_MM:
                raise InputError(f"--inject {spec!r}: slip needs a muscle and a slip in millimetres, "
                                 f"0 < |MM| <= {MAX_SLIP_MM:g}: slip:MUSCLE:MM@T, e.g. slip:triceps:10@8")
        return Injection(kind, t, arg or None)

    @property
    def muscle(self) -> str | None:
        """The muscle a ``sensor-nan``, ``rupture`` or ``slip`` injection names (None for the others)."""
        if self.arg is None or self.kind not in ("sensor-nan", "rupture", "slip"):
            return None
        return self.arg.partition(":")[0]

    @property
    def slip_m(self) -> float:
        """The slip of a ``slip:MUSCLE:MM`` injection [m] (0 for the other kinds)."""
        if self.kind != "slip" or self.arg is None:
            return 0.0
        return float(self.arg.partition(":")[2]) * 1e-3


def validate_injection(robot: Robot, inj: Injection, target: str) -> None:
    """Refuse (exit 2) an injection that names no ECU node or muscle of ``robot``, or that ``target``
    (``sim`` or ``can``) cannot stage."""
    if inj.kind == "ecu-silent":
        nodes = {mu.ecu_node for mu in robot.muscles}
        if not (inj.arg or "").isdigit() or int(inj.arg or -1) not in nodes:
            raise InputError(f"--inject ecu-silent:{inj.arg}: no ECU node {inj.arg!r}; nodes: "
                             f"{', '.join(str(n) for n in sorted(nodes))}")
    if inj.kind in ("sensor-nan", "rupture", "slip") and inj.muscle not in robot.muscle_names:
        raise InputError(f"--inject {inj.kind}:{inj.arg}: unknown muscle; muscles: "
                         f"{', '.join(robot.muscle_names)}")
    if inj.kind == "bus-garbage" and target != "can":
        raise InputError("--inject bus-garbage: the simulator has no bus; use --target can "
                         "(e.g. --target can --interface virtual --emulate-ecus)")


@dataclass(frozen=True)
class Fault:
    """What ended a job as a fault (the ``fault`` of the run summary, design.md): ``kind`` (an injection
    kind, ``bound-exceeded``, ``nonfinite-command``, ...), ``source`` (the ECU node, ``guard``, ...),
    ``t_detected`` and ``t_motors_off`` [s] and the one-line ``message``.

    Built one way, :meth:`from_error`, from the :class:`~msk.core.errors.FaultError` that ended the job.
    """

    kind: str
    source: str | None
    t_detected: float | None
    t_motors_off: float | None
    message: str

    @staticmethod
    def from_error(e: FaultError) -> Fault:
        """The record of the fault ``e`` (its times as raised: robot time [s])."""
        return Fault(e.kind, e.source, e.t, e.t_motors_off, e.message)

    def since(self, t0: float) -> Fault:
        """The same fault with its times counted from ``t0`` [s] (the start of the run)."""
        def shift(t: float | None) -> float | None:
            return None if t is None else float(t) - t0

        return replace(self, t_detected=shift(self.t_detected), t_motors_off=shift(self.t_motors_off))

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "source": self.source, "t_detected": self.t_detected,
                "t_motors_off": self.t_motors_off, "message": self.message}


#: injection times within this of a period boundary [s] count as on it (float rounding of the clocks)
BOUNDARY = 1e-9


class InjectionSchedule:
    """The injections still to fire, in time order (stable for equal times): :meth:`due` pops, once each,
    those due before a robot time.  The one scheduler of both backends (:class:`msk.backend.backend.Backend`
    feeds its :meth:`~msk.backend.backend.Backend.inject` effects from it)."""

    def __init__(self, injections: Iterable[Injection] = ()) -> None:
        self._pending: list[Injection] = []
        for inj in injections:
            self.add(inj)

    def add(self, inj: Injection) -> None:
        """Schedule ``inj`` after every pending injection at or before its time."""
        bisect.insort_right(self._pending, inj, key=lambda i: i.t)

    def due(self, t1: float) -> list[Injection]:
        """Remove and return, in time order, the injections with ``t < t1`` [s], the end of the period about
        to run.  An injection on a period boundary belongs to the period that starts there, however the
        backend's clock rounds it (within :data:`BOUNDARY` s): the simulator's clock counts ECU ticks, the CAN
        host's adds up host periods, and both must fire ``heartbeat-loss@0.5`` in the same period."""
        n = bisect.bisect_left(self._pending, t1 - BOUNDARY, key=lambda i: i.t)
        if n == 0:
            return []
        out, self._pending = self._pending[:n], self._pending[n:]
        return out

    @property
    def pending(self) -> tuple[Injection, ...]:
        return tuple(self._pending)

    def __len__(self) -> int:
        return len(self._pending)
