"""Tendon events of a run (docs/contracts.md, run summary ``events``): a rupture or a slip the host detected,
and what it did about it.

An :class:`Event` is ``{kind: "rupture"|"slip", muscle: NAME, t: T_injected (None: not injected, a real
event), t_detected: T, action: "degraded"|"stopped"|"relearned"}``, times in run time [s] (counted from the
run's first measurement, as the run log's ``t``).  The run loop owns one :class:`EventLog`; the detectors
(rupture from the force and spindle signals, slip from the length residual) add to it, and the run summary
and the run log's metadata (``msk.events``) carry its :meth:`EventLog.to_list`.

Lives beside :mod:`msk.backend.faults` so that every layer above (the simulator, the CAN driver, the
controllers, the fitting, the app) can import it.  An event is not a fault: a run with events may complete.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np

from msk.backend.backend import Measurement
from msk.backend.faults import Injection
from msk.core.errors import InputError

EVENT_KINDS = ("rupture", "slip")
EVENT_ACTIONS = ("degraded", "stopped", "relearned")


@dataclass(frozen=True)
class Event:
    """One tendon event: ``kind`` (rupture, slip) of ``muscle`` (a robot.toml muscle name), injected at run
    time ``t`` [s] (None when no ``--inject`` staged it), detected at ``t_detected`` [s]; ``action`` what the
    host did: ``degraded`` (the muscle is off, the run goes on with the others), ``stopped`` (a safe stop,
    exit 1), ``relearned`` (``--adapt-model`` re-learned the muscle's length)."""

    kind: str
    muscle: str
    t: float | None
    t_detected: float
    action: str

    def __post_init__(self) -> None:
        if self.kind not in EVENT_KINDS:
            raise ValueError(f"event kind {self.kind!r}: valid: {', '.join(EVENT_KINDS)}")
        if self.action not in EVENT_ACTIONS:
            raise ValueError(f"event action {self.action!r}: valid: {', '.join(EVENT_ACTIONS)}")

    @property
    def latency(self) -> float | None:
        """``t_detected - t`` [s], the detection latency of an injected event (None when not injected)."""
        return None if self.t is None else self.t_detected - self.t

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "muscle": self.muscle, "t": self.t, "t_detected": self.t_detected,
                "action": self.action}

    @staticmethod
    def from_dict(d: Mapping[str, Any]) -> Event:
        """The event of a summary's or a run log's ``events`` entry; ValueError naming what is wrong."""
        try:
            t = d.get("t")
            return Event(str(d["kind"]), str(d["muscle"]), None if t is None else float(t),
                         float(d["t_detected"]), str(d["action"]))
        except KeyError as e:
            raise ValueError(f"event {dict(d)!r}: missing {e.args[0]!r}") from None
        except (TypeError, AttributeError):
            raise ValueError(f"event {d!r}: not an object {{kind, muscle, t, t_detected, action}}") from None


def injection_muscle(inj: Injection) -> str | None:
    """The muscle an injection names: ``rupture:MUSCLE`` and ``sensor-nan:MUSCLE`` name it, ``slip:MUSCLE:MM``
    names it before the millimetres; None for the others (:attr:`Injection.muscle`)."""
    return inj.muscle


class EventLog:
    """The events of one run, in the order detected.  ``injections`` (``--inject``, times in run time [s])
    give each detected event its ``t``: the latest injection of the same kind and muscle at or before the
    detection that no earlier event claimed.  A tendon ruptures once: a second rupture of a muscle is
    ignored (:meth:`add` returns None).  A tendon may slip many times; the slip detector debounces itself."""

    def __init__(self, injections: Iterable[Injection] = ()) -> None:
        self._injections = [i for i in injections if i.kind in EVENT_KINDS]
        self._claimed: set[int] = set()
        self._events: list[Event] = []

    def _injected(self, kind: str, muscle: str, t_detected: float) -> tuple[int, float] | None:
        best: tuple[int, float] | None = None
        for k, inj in enumerate(self._injections):
            if (k in self._claimed or inj.kind != kind or injection_muscle(inj) != muscle
                    or inj.t > t_detected + 1e-9):
                continue
            if best is None or inj.t >= best[1]:
                best = (k, inj.t)
        return best

    def add(self, kind: str, muscle: str, t_detected: float, action: str) -> Event | None:
        """Record a detected event (``t_detected`` [s] run time); its injection time is looked up.  Returns
        the event, or None for a muscle whose rupture was already recorded."""
        if kind == "rupture" and self.has("rupture", muscle):
            return None
        hit = self._injected(kind, muscle, t_detected)
        if hit is not None:
            self._claimed.add(hit[0])
        # (times to the nanosecond: a host clock that adds up periods carries float dust)
        ev = Event(kind, muscle, None if hit is None else round(hit[1], 9), round(float(t_detected), 9), action)
        self._events.append(ev)
        return ev

    def set_action(self, event: Event, action: str) -> Event:
        """Replace the action of a recorded event (e.g. a slip ``degraded`` until it is ``relearned``)."""
        i = self._events.index(event)
        new = Event(event.kind, event.muscle, event.t, event.t_detected, action)
        self._events[i] = new
        return new

    def has(self, kind: str, muscle: str) -> bool:
        return any(e.kind == kind and e.muscle == muscle for e in self._events)

    @property
    def events(self) -> tuple[Event, ...]:
        return tuple(self._events)

    def to_list(self) -> list[dict[str, Any]]:
        """The summary's and the run log's ``events``: a JSON-ready list of :meth:`Event.to_dict`."""
        return [e.to_dict() for e in self._events]

    def __len__(self) -> int:
        return len(self._events)


class Monitor(Protocol):
    """A detector the run loop calls once per period, after the backend stepped: ``t`` the run time [s] of
    ``meas``, ``force_ref`` the forces commanded for the period that just ran [N] (m,).  It adds what it
    detects to ``events``; raising :class:`~msk.core.errors.FaultError` ends the run (a safe stop)."""

    def __call__(self, t: float, meas: Measurement, force_ref: np.ndarray, events: EventLog) -> None: ...


def shifted(injections: Iterable[Injection], t0: float) -> list[Injection]:
    """``injections`` with their times counted from ``t0`` [s] (robot time -> run time)."""
    return [replace(i, t=i.t - t0) for i in injections]


def events_from_list(items: Any, where: str = "events") -> list[Event]:
    """Decode a JSON ``events`` list; InputError naming ``where`` and the bad entry."""
    if not isinstance(items, list):
        raise InputError(f"{where}: must be a JSON list of events, got {type(items).__name__}")
    out = []
    for k, d in enumerate(items):
        if not isinstance(d, Mapping):
            raise InputError(f"{where}[{k}]: must be an object {{kind, muscle, t, t_detected, action}}")
        try:
            out.append(Event.from_dict(d))
        except ValueError as e:
            raise InputError(f"{where}[{k}]: {e}") from None
    return out
