"""Joint-angle sensors of the simulator: each joint's own sample rate, latency and noise (Chapter 8: the
Anthrob's elbow potentiometer, its shoulder motion capture at 60 Hz with 4.3 ms latency).

The plant's true configuration is recorded at every ECU tick; a sensor samples it at multiples of
1/rate and delivers each sample ``latency`` seconds later.  At host time t the host sees, per joint, the
newest sample with ``k / rate + latency <= t``.  A constant offset (a calibration error, ``msk run --plant``)
may be added to every sample.  Noise: Gaussian on a revolute angle; a random rotation
with Gaussian rotation-vector components for a spherical joint.  All randomness comes from the generator
the simulator passes in (one seed, one result).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from msk.model.robot import JointSensor, Robot


@dataclass
class JointReading:
    """The host's view of the joints: configuration (nq), velocity (nv, NaN where no sensor reports one),
    per joint the time of its sample [s] and whether it is new since the previous read."""

    alpha: np.ndarray
    v: np.ndarray
    sample_time: np.ndarray
    fresh: np.ndarray


class JointSensors:
    """Sampling, latency and noise of every joint sensor (see module docstring)."""

    def __init__(self, robot: Robot, tick: float, rng: np.random.Generator, ideal: bool = False,
                 history: float = 0.5, offset: np.ndarray | tuple[float, ...] | None = None) -> None:
        self.robot = robot
        #: constant sensor offsets (nv) [rad], a calibration error: added to a revolute angle, a rotation
        #: vector applied in the moving frame of a spherical joint (like the noise); also on ideal sensors
        self._offset = None if offset is None else np.asarray(offset, dtype=float)
        self.tick = tick
        self.rng = rng
        sk = robot.skeleton
        self.joints = sk.joints
        self.specs = [robot.sensors.joints.get(j.name, JointSensor()) for j in sk.joints]
        if ideal:
            self.specs = [JointSensor(rate=1.0 / tick, latency=0.0, noise=0.0, velocity=True) for _ in sk.joints]
        n = max(int(np.ceil(history / tick)) + 2, 8)
        self._t = np.full(n, -np.inf)
        self._q = np.zeros((n, sk.nq))
        self._v = np.zeros((n, sk.nv))
        self._head = -1
        self._count = 0
        self._last_k = np.full(len(self.joints), -1, dtype=np.int64)
        self._held = [None] * len(self.joints)  # type: list[tuple[float, np.ndarray, np.ndarray] | None]
        # per joint, what read() needs, looked up once: (index, idx_q, nq, idx_v, nv, spherical, rate, latency,
        # noise, velocity, velocity noise, offset or None)
        self._nq, self._nv = sk.nq, sk.nv

    @property
    def specs(self) -> list[JointSensor]:
        """Each joint's sensor (rate, latency, noise); setting them re-plans :meth:`read`."""
        return self._specs

    @specs.setter
    def specs(self, specs: list[JointSensor]) -> None:
        self._specs = list(specs)
        self._replan()

    @property
    def offset(self) -> np.ndarray | None:
        return self._offset

    @offset.setter
    def offset(self, offset: np.ndarray | None) -> None:
        self._offset = None if offset is None else np.asarray(offset, dtype=float)
        self._replan()

    def _replan(self) -> None:
        specs, off = getattr(self, "_specs", None), getattr(self, "_offset", None)
        if specs is None or not hasattr(self, "joints"):
            return
        self._plan = [(n, j.idx_q, j.nq, j.idx_v, j.nv, j.kind == "spherical", float(sp.rate), float(sp.latency),
                       float(sp.noise), bool(sp.velocity), float(sp.velocity_noise),
                       None if off is None else off[j.idx_v:j.idx_v + j.nv])
                      for n, (j, sp) in enumerate(zip(self.joints, specs, strict=True))]

    def record(self, t: np.ndarray, alpha: np.ndarray, v: np.ndarray) -> None:
        """Record the true state at the end of each tick (rows of t, alpha, v)."""
        n = self._t.shape[0]
        k = t.shape[0]
        idx = (self._head + 1 + np.arange(k)) % n
        self._t[idx] = t
        self._q[idx] = alpha
        self._v[idx] = v
        self._head = int(idx[-1])
        self._count += k

    def _true_at(self, ts: float) -> tuple[np.ndarray, np.ndarray]:
        """The recorded state nearest to time ts (ticks are equally spaced: index arithmetic, no search)."""
        n = self._t.shape[0]
        back = int(round((self._t[self._head] - ts) / self.tick))
        back = min(max(back, 0), min(self._count, n) - 1)
        i = (self._head - back) % n
        return self._q[i], self._v[i]

    def read(self, t: float) -> JointReading:
        alpha = np.empty(self._nq)
        v = np.full(self._nv, np.nan)
        nj = len(self._plan)
        times = np.empty(nj)
        fresh = np.zeros(nj, dtype=bool)
        last_k, held, rng = self._last_k, self._held, self.rng
        for n, iq, nq, iv, nv, spherical, rate, latency, noise, velocity, vnoise, off in self._plan:
            # floor of a float equals numpy's floor of it; the sample time k / rate as before
            k = math.floor((t - latency) * rate + 1e-9)
            hk = held[n]
            if k != last_k[n] or hk is None:
                ts = k / rate
                q_true, v_true = self._true_at(ts)
                qj = q_true[iq:iq + nq].copy()
                vj = v_true[iv:iv + nv].copy()
                if noise > 0.0:
                    if spherical:
                        qj = _perturb_quaternion(qj, rng.normal(0.0, noise, 3))
                    else:
                        qj = qj + rng.normal(0.0, noise, nq)
                if off is not None:
                    qj = _perturb_quaternion(qj, off) if spherical else qj + off
                if velocity and vnoise > 0.0:
                    vj = vj + rng.normal(0.0, vnoise, nv)
                hk = held[n] = (ts, qj, vj)
                fresh[n] = k != last_k[n]
                last_k[n] = k
            ts, qj, vj = hk
            alpha[iq:iq + nq] = qj
            if velocity:
                v[iv:iv + nv] = vj
            times[n] = ts
        return JointReading(alpha, v, times, fresh)


def _perturb_quaternion(q_xyzw: np.ndarray, rotvec: np.ndarray) -> np.ndarray:
    """q o exp(rotvec / 2) in Pinocchio order (x, y, z, w)."""
    th = float(np.linalg.norm(rotvec))
    if th < 1e-15:
        return q_xyzw
    ax = rotvec / th
    d = np.concatenate([ax * np.sin(th / 2), [np.cos(th / 2)]])
    x, y, z, w = q_xyzw
    dx, dy, dz, dw = d
    out = np.array([w * dx + x * dw + y * dz - z * dy,
                    w * dy - x * dz + y * dw + z * dx,
                    w * dz + x * dy - y * dx + z * dw,
                    w * dw - x * dx - y * dy - z * dz])
    return out / np.linalg.norm(out)


__all__ = ["JointReading", "JointSensors"]
