"""High-gain observer of joint angles and velocities for slow joint sensors (Eq. 8.1-8.2).

With x1 = alpha and x2 = v (Eq. 8.1) and the measurement y = alpha, the observer is

    x1_hat' = A(x1_hat) [x2_hat + h1 dq]           (Eq. 8.2)
    x2_hat' = gamma0 + h2 dq

with ``dq`` the moving-frame error of Eq. 5.23 between the estimate and the measurement
(:meth:`msk.model.skeleton.Skeleton.error`) and ``gamma0`` the nominal acceleration: since the controller
compensates the dynamics, the reference acceleration (Chapter 8).  It is integrated at the host period
``dt`` on the configuration manifold: each :meth:`HighGainObserver.step` first propagates the last estimate
over one period with the last ``gamma0`` (``x1 <- x1 (+) x2 dt``, ``x2 <- x2 + gamma0 dt``), then corrects it
with the measurement (``x1 <- x1 (+) h1 dq dt``, ``x2 <- x2 + h2 dq dt``), so the estimate it returns at
tick k already uses the measurement of tick k.  For a revolute joint the error dynamics have the
characteristic polynomial s^2 + h1 s + h2; for a spherical joint ``|dq| = sin(angle / 2)``, so the
small-error gains are h1/2 and h2/2.

Only the ``joints`` configured are observed; the others pass through (their angle is the measurement;
their velocity the caller's ``v_meas`` or else the backward difference of consecutive measurements).

Slow sensors (the Anthrob's 60 Hz motion capture with 4.3 ms latency, Chapter 8).  The caller passes the
latest measurement every host tick; a sample is new when it differs from the previous one (or when the
caller says so with ``new_sample``).  Two modes (control.toml ``[observer] mode``):

* ``predict`` (default): the latest sample is held and predicted forward to the current time with the
  estimated velocity over its age (time since capture: the configured latency, plus half a period for
  the mean wait until the tick that reads it, plus the ticks since), ``y_pred = y (+) x2_hat age``,
  and the correction uses ``y_pred``.  The hold and the latency then add no lag; for age < h1/h2 the
  error dynamics stay stable (trace -h1 + h2 age < 0, det h2).
* ``hold``: the latest sample is used as it is every tick (a zero-order hold).  Simple; the estimate lags
  the motion by about half a sample period plus the latency.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from msk.core.arrays import frozen as _ro
from msk.core.errors import FaultError, InputError

if TYPE_CHECKING:
    from msk.io.control_toml import ObserverParams
    from msk.model.skeleton import Skeleton

Array = NDArray[np.float64]
MODES = ("predict", "hold")


@dataclass(frozen=True, eq=False)
class ObserverEstimate:
    """The estimate at one host tick: ``alpha`` (nq,), ``v`` (nv,) [rad/s] (moving frame), the correction
    error ``dq`` (nv,) of Eq. 5.23 (zero on pass-through joints), and whether a ``new_sample`` arrived."""

    alpha: Array
    v: Array
    dq: Array
    new_sample: bool


class HighGainObserver:
    """The high-gain observer of Eq. 8.2 for the ``joints`` named (default: all), at host period ``dt`` [s].

    ``h1`` [1/s], ``h2`` [1/s^2]: scalars or (nv,) (entries of pass-through joints are ignored);
    ``latency`` [s]: the age of a sample when it arrives, a scalar or a dict by joint name (``predict``
    mode only).
    """

    def __init__(self, skeleton: Skeleton, h1: ArrayLike, h2: ArrayLike, dt: float,
                 joints: tuple[str, ...] | list[str] | None = None, mode: str = "predict",
                 latency: float | dict[str, float] = 0.0) -> None:
        if mode not in MODES:
            raise InputError(f"observer mode {mode!r}: expected one of {', '.join(MODES)}")
        if not (dt > 0):
            raise InputError(f"observer period dt must be positive, got {dt}")
        self.skeleton = skeleton
        self.dt = float(dt)
        self.mode = mode
        nv = skeleton.nv
        self.h1 = self._gain(h1, nv, "h1")
        self.h2 = self._gain(h2, nv, "h2")
        names = [j.name for j in skeleton.joints]
        joints = tuple(names if joints is None else joints)
        for name in joints:
            if name not in names:
                raise InputError(f"observer joint {name!r}: the skeleton has {', '.join(names)}")
        self.joints = joints
        self._q_obs = np.zeros(skeleton.nq, dtype=bool)
        self._v_obs = np.zeros(nv, dtype=bool)
        lat_v = np.zeros(nv)
        for j in skeleton.joints:
            if j.name in joints:
                self._q_obs[j.idx_q:j.idx_q + j.nq] = True
                self._v_obs[j.idx_v:j.idx_v + j.nv] = True
                lat = latency.get(j.name, 0.0) if isinstance(latency, dict) else latency
                if lat < 0:
                    raise InputError(f"observer latency of {j.name} must not be negative, got {lat}")
                lat_v[j.idx_v:j.idx_v + j.nv] = lat
        self._latency = lat_v
        # index forms of the masks (the per-tick code indexes with them; same entries as the masks)
        self._q_obs_i = np.flatnonzero(self._q_obs)
        self._q_pass_i = np.flatnonzero(~self._q_obs)
        self._v_pass_i = np.flatnonzero(~self._v_obs)
        self._v_obs_f = self._v_obs.astype(float)
        self.reset()

    @staticmethod
    def _gain(h: ArrayLike, nv: int, name: str) -> Array:
        a = np.asarray(h, dtype=float)
        a = np.full(nv, float(a)) if a.ndim == 0 else a.copy()
        if a.shape != (nv,) or not np.all(np.isfinite(a)) or np.any(a <= 0):
            raise InputError(f"observer gain {name}: expected a positive scalar or {nv} positive values")
        return a

    @classmethod
    def from_params(cls, skeleton: Skeleton, params: ObserverParams, dt: float) -> HighGainObserver:
        """The observer of control.toml ``[observer]`` (:attr:`msk.io.control_toml.ControlParams.observer`)."""
        return cls(skeleton, params.h1, params.h2, dt, params.joints, params.mode, dict(params.latency))

    @property
    def initialized(self) -> bool:
        return self._alpha is not None

    def reset(self, alpha: ArrayLike | None = None, v: ArrayLike | None = None) -> None:
        """Forget the state; with ``alpha`` (and ``v``, default zero) start from that estimate, else the
        first measurement initialises it (at zero velocity)."""
        self._alpha: Array | None = None
        self._v = np.zeros(self.skeleton.nv)
        self._gamma0 = np.zeros(self.skeleton.nv)
        self._y_last: Array | None = None
        self._y_prev_tick: Array | None = None
        self._age = np.zeros(self.skeleton.nv)
        if alpha is not None:
            self._alpha = self.skeleton.normalize(alpha)
            if v is not None:
                self._v = np.array(v, dtype=float)

    def step(self, y: ArrayLike, gamma0: ArrayLike | None = None, *, v_meas: ArrayLike | None = None,
             new_sample: bool | None = None, age: float | None = None) -> ObserverEstimate:
        """Advance one host period and return the estimate at the current tick.

        ``y`` (nq,) the latest joint measurement (held by the sensor between samples); ``gamma0`` (nv,)
        [rad/s^2] the nominal acceleration over the period starting now (used for the next propagation;
        default zero); ``v_meas`` (nv,) velocities of the pass-through joints if the caller has them;
        ``new_sample`` whether ``y`` is a new sample (default: detected as a change of the observed joints'
        entries); ``age`` [s] the age of a new sample at this tick (default: the configured latency + dt/2).
        """
        skel, dt = self.skeleton, self.dt
        yy = np.asarray(y, dtype=float)
        if yy.shape != (skel.nq,):
            raise InputError(f"observer measurement: expected {skel.nq} entries, got shape {yy.shape}")
        if not math.isfinite(float(yy.sum())) and not np.all(np.isfinite(yy)):   # a finite sum: all finite
            raise FaultError("sensor-nan", "observer: the joint measurement is not finite", source="observer")
        yy = skel.normalize(yy)
        qi = self._q_obs_i
        if new_sample is None:
            new_sample = self._y_last is None or yy[qi].tolist() != self._y_last[qi].tolist()
        if self._alpha is None:
            self._alpha = yy.copy()
            self._v = np.zeros(skel.nv)
        else:
            # propagate the previous estimate over one period (Eq. 8.2 without the correction)
            self._alpha = skel.integrate(self._alpha, self._v, dt)
            self._v = self._v + dt * self._gamma0
        if new_sample:
            self._y_last = yy.copy()
            # on average a sample arrived half a period before the tick that reads it
            self._age[:] = self._latency + 0.5 * dt if age is None else float(age)
        else:
            self._age += dt
        meas = self._y_last if self._y_last is not None else yy
        if self.mode == "predict":
            meas = skel.integrate(meas, np.where(self._v_obs, self._v * self._age, 0.0))
        dq = np.where(self._v_obs, skel.error(self._alpha, meas), 0.0)
        alpha = skel.normalize(skel.integrate(self._alpha, self.h1 * dq, dt))
        v = self._v + dt * self.h2 * dq
        # pass-through joints: the measurement, and the caller's velocity or a backward difference
        qp, vp = self._q_pass_i, self._v_pass_i
        alpha[qp] = yy[qp]
        if v_meas is not None:
            vm = np.asarray(v_meas, dtype=float)
            if vm.shape != (skel.nv,):
                raise InputError(f"observer v_meas: expected {skel.nv} entries, got shape {vm.shape}")
            v[vp] = vm[vp]
        elif self._y_prev_tick is not None:
            v[vp] = skel.difference(self._y_prev_tick, yy)[vp] / dt
        else:
            v[vp] = 0.0
        self._y_prev_tick = yy
        self._alpha, self._v = alpha, v
        if gamma0 is not None:
            g = np.asarray(gamma0, dtype=float)
            if g.shape != (skel.nv,):
                raise InputError(f"observer gamma0: expected {skel.nv} entries, got shape {g.shape}")
            self._gamma0 = np.where(self._v_obs, g, 0.0)
        else:
            self._gamma0 = np.zeros(skel.nv)
        return ObserverEstimate(alpha=_ro(alpha.copy()), v=_ro(v.copy()), dq=_ro(dq),
                                new_sample=bool(new_sample))

    @property
    def alpha(self) -> Array:
        """Copy of the current angle estimate (nq,)."""
        if self._alpha is None:
            raise InputError("the observer has no estimate yet: call step() with a measurement first")
        return self._alpha.copy()

    @property
    def v(self) -> Array:
        """Copy of the current velocity estimate (nv,) [rad/s]."""
        return self._v.copy()
