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
from numba import njit
from numpy.typing import ArrayLike, NDArray

from msk.core.arrays import frozen as _ro
from msk.core.errors import FaultError, InputError
from msk.model.skeleton import difference_into, error_into, integrate_into, normalize_into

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


#: :func:`_observer_tick`'s flags: an estimate exists, a held sample exists, the previous tick's measurement exists
_HAS_ALPHA, _HAS_SAMPLE, _HAS_PREV = 0, 1, 2


@njit(cache=True)
def _observer_tick(jt: NDArray[np.int64], q_obs: NDArray[np.int64], q_pass: NDArray[np.int64],
                   v_pass: NDArray[np.int64], v_obs: Array, latency: Array, h1: Array, h2: Array, dt: float,
                   predict: bool, y_raw: Array, n_normalize: int, g: Array, has_g: bool, vm: Array, vm_mode: int,
                   new_in: int, age_in: float, sq: Array, sv: Array, flags: NDArray[np.int64], out_alpha: Array,
                   out_norm: int, out_v: Array, dq: Array) -> int:
    """One period of the high-gain observer, Eq. 8.2, on the configuration manifold (module docstring), on the
    observer's state arrays (alpha [rad], v [rad/s], gamma0 [rad/s^2], the held sample, the previous tick's
    measurement, the sample's age [s] (nv), ``flags``), updated in place.

    The measurement ``y_raw`` (nq), normalised ``n_normalize`` times (``yy``); a new sample when ``new_in`` is
    1, or (-1) when there is none held yet or its observed entries differ from the held one's.  Propagation
    (from the second tick): alpha <- alpha (+) v dt, v <- v + dt gamma0.  Correction with the held sample,
    predicted forward over its age (``latency + dt/2`` when it arrives, or ``age_in`` unless NaN; ``+ dt``
    per tick after) in predict mode: dq = the Eq. 5.23 error (moving frame) of the estimate to it on the
    observed joints (``v_obs`` 1.0, else 0) [rad]; alpha <- normalize(alpha (+) h1 dq dt), v <- v + dt h2 dq
    (h1 [1/s], h2 [1/s^2]).  Pass-through joints: alpha the measurement, v the caller's ``vm`` (``vm_mode`` 1;
    2: its non-finite entries NaN), else the backward difference of consecutive measurements over dt, else
    zero.  gamma0 <- g on the observed joints (zero elsewhere, and without ``has_g``).  Outputs: ``out_alpha``
    (the estimate, normalised ``out_norm`` more times), ``out_v``, ``dq``.  Returns -1 (nothing changed) for a
    non-finite measurement, else whether a new sample arrived (1 / 0).  The state: ``sq`` (5, nq) the estimate,
    the held sample, the previous measurement and two scratch rows; ``sv`` (3, nv) v, gamma0, the age."""
    alpha, y_last, y_prev, yy, work = sq[0], sq[1], sq[2], sq[3], sq[4]
    v, gamma0, age = sv[0], sv[1], sv[2]
    nq, nv = y_raw.shape[0], v.shape[0]
    for i in range(nq):
        if not math.isfinite(y_raw[i]):
            return -1
        yy[i] = y_raw[i]
    for _ in range(n_normalize):
        normalize_into(jt, yy)
    new = new_in == 1
    if new_in == -1:
        new = flags[_HAS_SAMPLE] == 0
        for i in q_obs:
            if yy[i] != y_last[i]:
                new = True
    if flags[_HAS_ALPHA] == 0:
        alpha[:] = yy
        v[:] = 0.0
        flags[_HAS_ALPHA] = 1
    else:
        # propagate the previous estimate over one period (Eq. 8.2 without the correction)
        integrate_into(jt, alpha, v, dt, alpha)
        for i in range(nv):
            v[i] = v[i] + dt * gamma0[i]
    if new:
        y_last[:] = yy
        flags[_HAS_SAMPLE] = 1
        for i in range(nv):
            age[i] = latency[i] + 0.5 * dt if math.isnan(age_in) else age_in
    else:
        for i in range(nv):
            age[i] += dt
    meas = y_last if flags[_HAS_SAMPLE] != 0 else yy     # (no sample held: new_sample=False on the first tick)
    if predict:
        for i in range(nv):
            dq[i] = v[i] * age[i] if v_obs[i] != 0.0 else 0.0
        integrate_into(jt, meas, dq, 1.0, work)
    else:
        work[:] = meas
    error_into(jt, alpha, work, 1.0, dq)
    for i in range(nv):
        if v_obs[i] == 0.0:
            dq[i] = 0.0
        out_v[i] = h1[i] * dq[i]
    integrate_into(jt, alpha, out_v, dt, out_alpha)
    normalize_into(jt, out_alpha)
    for i in range(nv):
        out_v[i] = v[i] + dt * h2[i] * dq[i]
    # pass-through joints: the measurement, and the caller's velocity or a backward difference
    for i in q_pass:
        out_alpha[i] = yy[i]
    if vm_mode != 0:
        for i in v_pass:
            x = vm[i]
            out_v[i] = x if (vm_mode == 1 or math.isfinite(x)) else np.nan
    elif flags[_HAS_PREV] != 0:
        difference_into(jt, y_prev, yy, work[:nv])
        for i in v_pass:
            out_v[i] = work[i] / dt
    else:
        for i in v_pass:
            out_v[i] = 0.0
    y_prev[:] = yy
    flags[_HAS_PREV] = 1
    alpha[:] = out_alpha
    v[:] = out_v
    for i in range(nv):
        gamma0[i] = g[i] if (has_g and v_obs[i] != 0.0) else 0.0
    for _ in range(out_norm):
        normalize_into(jt, out_alpha)
    return 1 if new else 0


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
        return bool(self._flags[_HAS_ALPHA])

    def reset(self, alpha: ArrayLike | None = None, v: ArrayLike | None = None) -> None:
        """Forget the state; with ``alpha`` (and ``v``, default zero) start from that estimate, else the
        first measurement initialises it (at zero velocity)."""
        nq, nv = self.skeleton.nq, self.skeleton.nv
        # the state, updated in place by _observer_tick: estimate, held sample, previous measurement, two scratch
        # rows (nq); velocity, gamma0, the sample's age (nv); the flags
        self._sq = np.zeros((5, nq))
        self._sv = np.zeros((3, nv))
        self._alpha, self._y_last, self._y_prev_tick = self._sq[0], self._sq[1], self._sq[2]
        self._v, self._gamma0, self._age = self._sv[0], self._sv[1], self._sv[2]
        self._flags = np.zeros(3, dtype=np.int64)
        if alpha is not None:
            a = self.skeleton.normalize(alpha)
            if a.shape != (nq,):
                raise InputError(f"observer reset: expected {nq} entries, got shape {a.shape}")
            self._alpha[:] = a
            self._flags[_HAS_ALPHA] = 1
            if v is not None:
                self._v[:] = np.asarray(v, dtype=float)

    def step(self, y: ArrayLike, gamma0: ArrayLike | None = None, *, v_meas: ArrayLike | None = None,
             new_sample: bool | None = None, age: float | None = None) -> ObserverEstimate:
        """Advance one host period and return the estimate at the current tick.

        ``y`` (nq,) the latest joint measurement (held by the sensor between samples); ``gamma0`` (nv,)
        [rad/s^2] the nominal acceleration over the period starting now (used for the next propagation;
        default zero); ``v_meas`` (nv,) velocities of the pass-through joints if the caller has them;
        ``new_sample`` whether ``y`` is a new sample (default: detected as a change of the observed joints'
        entries); ``age`` [s] the age of a new sample at this tick (default: the configured latency + dt/2).
        """
        skel = self.skeleton
        yy = np.asarray(y, dtype=float)
        if yy.shape != (skel.nq,):
            raise InputError(f"observer measurement: expected {skel.nq} entries, got shape {yy.shape}")
        vm = None
        if v_meas is not None:
            vm = np.asarray(v_meas, dtype=float)
            if vm.shape != (skel.nv,):
                raise InputError(f"observer v_meas: expected {skel.nv} entries, got shape {vm.shape}")
        g = None
        if gamma0 is not None:
            g = np.asarray(gamma0, dtype=float)
            if g.shape != (skel.nv,):
                raise InputError(f"observer gamma0: expected {skel.nv} entries, got shape {g.shape}")
        alpha, v, dq, new = self.advance(yy, g, vm, 1, 0, new_sample, age)
        return ObserverEstimate(alpha=_ro(alpha), v=_ro(v), dq=_ro(dq), new_sample=new)

    def advance(self, y: Array, g: Array | None, vm: Array | None, n_normalize: int = 1, out_norm: int = 0,
                new_sample: bool | None = None, age: float | None = None,
                vm_nan: bool = False) -> tuple[Array, Array, Array, bool]:
        """:meth:`step` on float arrays of the right shapes (``y`` (nq,), ``g`` = gamma0 and ``vm`` = v_meas
        (nv,) or None), in one compiled call (:func:`_observer_tick`): ``y`` normalised ``n_normalize`` times
        first, the returned estimate ``out_norm`` times more (new arrays: alpha (nq,) [rad], v (nv,) [rad/s],
        dq (nv,) [rad], whether a new sample arrived).  ``vm_nan``: ``vm``'s non-finite entries count as NaN."""
        nq, nv = self._alpha.shape[0], self._v.shape[0]
        alpha, v, dq = np.empty(nq), np.empty(nv), np.empty(nv)
        new_in = -1 if new_sample is None else int(bool(new_sample))
        vm_mode = 0 if vm is None else (2 if vm_nan else 1)
        st = _observer_tick(self.skeleton.joint_table, self._q_obs_i, self._q_pass_i, self._v_pass_i, self._v_obs_f,
                            self._latency, self.h1, self.h2, self.dt, self.mode == "predict", y, n_normalize,
                            self._v if g is None else g, g is not None, self._v if vm is None else vm, vm_mode,
                            new_in, math.nan if age is None else float(age), self._sq, self._sv, self._flags, alpha,
                            out_norm, v, dq)
        if st < 0:
            raise FaultError("sensor-nan", "observer: the joint measurement is not finite", source="observer")
        return alpha, v, dq, st == 1

    @property
    def alpha(self) -> Array:
        """Copy of the current angle estimate (nq,)."""
        if not self._flags[_HAS_ALPHA]:
            raise InputError("the observer has no estimate yet: call step() with a measurement first")
        return self._alpha.copy()

    @property
    def v(self) -> Array:
        """Copy of the current velocity estimate (nv,) [rad/s]."""
        return self._v.copy()
