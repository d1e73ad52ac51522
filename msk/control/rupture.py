"""Tendon rupture: detected from the force and spindle signals, the muscle switched off and taken out of the
force distribution; the run goes on degraded, or stops safely when the others cannot do the job.

Every high-level period :class:`RuptureWatch` (a :class:`msk.backend.events.Monitor` of the run loop) looks at
each muscle's measured force f, its commanded force f_ref and its spindle speed theta_dot.  A tendon that
breaks (or slips by more than its stretch g^-1(f), Eq. 4.29) loses its whole tension within one ECU tick,
and the motor, unloaded (tau_act = R_S f = 0, Eq. 4.28) while its force loop still pulls, accelerates.  The
signature, for :data:`PERIODS` periods in a row (10 ms at 5 ms), is

    f < f_low,   f_ref >= f_on,   theta_dot rising   (Eq. 4.30: +theta winds the tendon in),

starting with an abrupt collapse: the period before, the tendon was taut, f >= f_taut.  ``f_low`` =
max(f_min / 4, 6 sigma of the force noise, 0.2 N), ``f_taut`` = ``f_on`` = 3/4 f_min.  The collapse is what
tells a rupture from the slack spells of a nominal run: a tendon that goes slack because its path shortens
faster than the motor winds loses its tension gradually, over several periods (measured on the Anthrob with
every controller: the force is at most 0.93 N the period before it falls below f_low; a rupture falls from the
force loop's floor f_min = 2 N or more within one period; docs/adaptation.md "Rupture and slip").

A rupture and a large slip (``slip:MUSCLE:MM`` of more than the tendon's stretch g^-1(f)) look the same at
first: the tendon is slack and the spindle winds freely.  They differ in how much the spindle takes up before
the tension comes back.  So the watch works in two steps:

1. **lost** (the signature held, at ``t_detected``): the tendon is taken out of the force distribution at
   once (:meth:`msk.control.force_distribution.ForceDistributor.set_active`; the others carry the torque),
   its ECU is commanded a small hold force (f_min) that takes up a slack tendon, if the muscles left are
   tendon controllable at the current pose (Section 4.4, :func:`msk.model.controllability.pose_controllable`);
   otherwise it stays in the distribution (no degraded mode to fall back on) while the take-up is watched;
2. **rupture** when the spindle has taken up more than :data:`TAKE_UP` [m] of tendon since it was lost,
   R_S (theta - theta_lost) + (l(q) - l(q_lost)) > TAKE_UP, without the force coming back: the muscle is
   switched off (:meth:`msk.backend.backend.Backend.switch_off`: MuscleOff on CAN) and a ``rupture`` event
   recorded with the ``t_detected`` of step 1 and action ``degraded``, or ``stopped`` (a
   :class:`~msk.core.errors.FaultError` of kind ``rupture``: motors off, exit 1) when the others are not
   tendon controllable;
   **re-tensioned** when the force is back above 2 f_low for :data:`PERIODS` periods first: it was a slip (or a
   slack spell), the muscle rejoins the distribution and no rupture is recorded (flagging the slip is the
   length-residual detector's job).

A tendon that tears while it is already slack shows no collapse; it is found by the take-up alone: slack
while its force loop pulls, and more than :data:`TAKE_UP` taken up since it went slack (an intact slack
tendon is taut again first), detected then (:meth:`RuptureWatch._watch_slack`).

Controllers without a force reference (CMV, NaN) are not watched.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from msk.backend.backend import Backend, Measurement
from msk.backend.events import EventLog
from msk.core.errors import FaultError
from msk.model.controllability import pose_controllable

#: consecutive periods the signature (or the returned tension) must hold
PERIODS = 2
#: tendon take-up [m] after which a lost tendon counts as ruptured (a slip of up to about this much, plus
#: the tendon's stretch, re-tensions first)
TAKE_UP = 0.015

NORMAL, LOST, OFF = 0, 1, 2


@dataclass
class TendonState:
    """What the watch knows of one muscle: its state (normal, lost, off), the periods its signature (or, when
    lost, its returned tension) held, and where it was lost (run time [s], spindle angle [rad], length [m])."""

    state: int = NORMAL
    count: int = 0
    t_lost: float = 0.0
    theta_lost: float = 0.0
    l_lost: float = 0.0
    masked: bool = False
    f_prev: float = float("nan")
    thd_prev: float = float("nan")
    slack: bool = False             # slack while its force loop pulls (since theta_slack, l_slack)
    theta_slack: float = 0.0
    l_slack: float = 0.0


class RuptureWatch:
    """The rupture detector and its response (module docstring), for one run of ``controller`` on
    ``backend``."""

    def __init__(self, controller: Any, backend: Backend, periods: int = PERIODS, take_up: float = TAKE_UP) -> None:
        self.controller = controller
        self.backend = backend
        robot = controller.robot
        self.robot = robot
        self.names = robot.muscle_names
        self.m = len(robot.muscles)
        self.periods = int(periods)
        self.take_up = float(take_up)
        f_min = np.array([mu.force_min for mu in robot.muscles], dtype=float)
        noise = float(getattr(robot.sensors, "force_noise", 0.0) or 0.0)
        self.f_low = np.maximum.reduce([0.25 * f_min, np.full(self.m, 6.0 * noise), np.full(self.m, 0.2)])
        self.f_on = np.maximum(0.75 * f_min, 2.0 * self.f_low)
        self.f_taut = self.f_on
        self.f_hold = np.maximum(f_min, 2.0 * self.f_low)
        self.rs = np.array([mu.spindle_radius for mu in robot.muscles], dtype=float)
        self.tendons = [TendonState() for _ in range(self.m)]
        #: how often a tendon was seen lost (every one, ruptured or re-tensioned): 0 in a nominal run
        self.lost_count = 0
        self.retensioned = 0
        #: muscle name -> run time [s] it was switched off as ruptured
        self.off: dict[str, float] = {}
        self._t = 0.0

    # ---- the pieces -------------------------------------------------------------------------------------
    def _alpha(self, meas: Measurement) -> np.ndarray:
        return np.asarray(self.robot.skeleton.normalize(meas.alpha), dtype=float)

    def _lengths(self, alpha: np.ndarray) -> np.ndarray:
        return np.asarray(self.controller.kin.lengths(alpha), dtype=float)

    def usable(self, without: int) -> np.ndarray:
        """The muscles the distribution may use besides ``without``: not off, not lost-and-masked."""
        keep = np.array([t.state == NORMAL or (t.state == LOST and not t.masked) for t in self.tendons])
        keep[without] = False
        return keep

    def controllable(self, alpha: np.ndarray, keep: np.ndarray) -> tuple[bool, str]:
        """Are the muscles ``keep`` tendon controllable at ``alpha`` (Section 4.4, with the controller's own
        muscle Jacobian)?"""
        L = np.asarray(self.controller.kin.jacobian(alpha), dtype=float)
        return pose_controllable(L[keep])

    def _apply_mask(self) -> None:
        active = np.array([t.state == NORMAL or (t.state == LOST and not t.masked) for t in self.tendons])
        hold = np.where([t.state == LOST and t.masked for t in self.tendons], self.f_hold, 0.0)
        self.controller.distributor.set_active(active, hold)

    # ---- the monitor ------------------------------------------------------------------------------------
    def __call__(self, t: float, meas: Measurement, force_ref: np.ndarray, events: EventLog) -> None:
        self._t = float(t)
        f = np.asarray(meas.force, dtype=float)
        fr = np.asarray(force_ref, dtype=float)
        thd = np.asarray(meas.theta_dot, dtype=float)
        for i, ts in enumerate(self.tendons):
            f_prev, thd_prev = ts.f_prev, ts.thd_prev
            ts.f_prev, ts.thd_prev = float(f[i]), float(thd[i])
            if ts.state == OFF:
                continue
            if ts.state == NORMAL:
                slack = bool(np.isfinite(fr[i]) and fr[i] >= self.f_on[i] and f[i] < self.f_low[i])
                pulling = slack and thd[i] > thd_prev
                start = ts.count > 0 or f_prev >= self.f_taut[i]   # (NaN before the first period: False)
                ts.count = ts.count + 1 if pulling and start else 0
                if ts.count >= self.periods:
                    ts.slack = False
                    self._lost(i, t, meas)
                    continue
                self._watch_slack(i, t, meas, slack, events)
                continue
            # lost: re-tensioned (a slip), or taken up too much (a rupture)?
            back = bool(f[i] >= 2.0 * self.f_low[i])
            ts.count = ts.count + 1 if back else 0
            if ts.count >= self.periods:
                self._retensioned(i)
                continue
            alpha = self._alpha(meas)
            if self._take_up(i, meas, float(self._lengths(alpha)[i]), ts.theta_lost, ts.l_lost) > self.take_up:
                self._ruptured(i, alpha, events)

    def _take_up(self, i: int, meas: Measurement, l: float, theta0: float, l0: float) -> float:
        """Tendon muscle ``i``'s spindle has taken up since (theta0 [rad], l0 [m]), now that its path is ``l``
        [m]: R_S (theta - theta0) + (l - l0) [m] (Eq. 4.30 at zero force)."""
        return self.rs[i] * (float(meas.theta[i]) - theta0) + (l - l0)

    def _watch_slack(self, i: int, t: float, meas: Measurement, slack: bool, events: EventLog) -> None:
        """A tendon that tears while it is already slack shows no collapse.  While its force loop pulls on
        it and it stays slack, the take-up since the spell began is watched: a slack tendon that is intact
        is taut again before the take-up exceeds the slack it had (about 0 when the spell begins), a torn
        one never is.  More than :data:`TAKE_UP` is a rupture (detected then, not within 2 periods)."""
        ts = self.tendons[i]
        if not slack:
            ts.slack = False
            return
        alpha = self._alpha(meas)
        l = float(self._lengths(alpha)[i])
        if not ts.slack:
            ts.slack, ts.theta_slack, ts.l_slack = True, float(meas.theta[i]), l
            return
        if self._take_up(i, meas, l, ts.theta_slack, ts.l_slack) > self.take_up:
            ts.slack = False
            self._lost(i, t, meas)
            self._ruptured(i, alpha, events)

    def _lost(self, i: int, t: float, meas: Measurement) -> None:
        ts = self.tendons[i]
        alpha = self._alpha(meas)
        ts.state, ts.count, ts.t_lost = LOST, 0, float(t)
        ts.theta_lost, ts.l_lost = float(meas.theta[i]), float(self._lengths(alpha)[i])
        self.lost_count += 1
        ok, _ = self.controllable(alpha, self.usable(i))
        ts.masked = ok
        if ok:
            self._apply_mask()

    def _retensioned(self, i: int) -> None:
        ts = self.tendons[i]
        was_masked = ts.masked
        ts.state, ts.count, ts.masked = NORMAL, 0, False
        self.retensioned += 1
        if was_masked:
            self._apply_mask()

    def _ruptured(self, i: int, alpha: np.ndarray, events: EventLog) -> None:
        ts = self.tendons[i]
        ts.state, ts.masked = OFF, False
        self.backend.switch_off(i)
        self.off[self.names[i]] = round(self._t, 9)
        keep = self.usable(i)
        ok, why = self.controllable(alpha, keep) if keep.any() else (False, "no muscle left")
        name = self.names[i]
        events.add("rupture", name, ts.t_lost, "degraded" if ok else "stopped")
        if not ok:
            raise FaultError("rupture", f"tendon of {name} ruptured (detected at t = {ts.t_lost:.3f} s); the "
                                        f"muscles left are not tendon controllable at this pose ({why}): safe stop, "
                                        "motors off", t=self.backend.t, source=name)
        self._apply_mask()

    def summary(self) -> dict[str, Any]:
        """For the run summary: tendons lost, re-tensioned, switched off (name -> run time [s])."""
        return {"lost": self.lost_count, "retensioned": self.retensioned, "off": dict(self.off)}
