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
        self.offset = None if offset is None else np.asarray(offset, dtype=float)
        self.tick = tick
        self.rng = rng
        sk = robot.skeleton
        self.joints = sk.joints
        self.specs: list[JointSensor] = [robot.sensors.joints.get(j.name, JointSensor()) for j in sk.joints]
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
        sk = self.robot.skeleton
        alpha = np.empty(sk.nq)
        v = np.full(sk.nv, np.nan)
        times = np.empty(len(self.joints))
        fresh = np.zeros(len(self.joints), dtype=bool)
        for n, (j, spec) in enumerate(zip(self.joints, self.specs, strict=True)):
            k = int(np.floor((t - spec.latency) * spec.rate + 1e-9))
            ts = k / spec.rate
            if k != self._last_k[n] or self._held[n] is None:
                q_true, v_true = self._true_at(ts)
                qj = q_true[j.idx_q:j.idx_q + j.nq].copy()
                vj = v_true[j.idx_v:j.idx_v + j.nv].copy()
                if spec.noise > 0.0:
                    if j.kind == "spherical":
                        qj = _perturb_quaternion(qj, self.rng.normal(0.0, spec.noise, 3))
                    else:
                        qj = qj + self.rng.normal(0.0, spec.noise, j.nq)
                if self.offset is not None:
                    off = self.offset[j.idx_v:j.idx_v + j.nv]
                    if j.kind == "spherical":
                        qj = _perturb_quaternion(qj, off)
                    else:
                        qj = qj + off
                if spec.velocity and spec.velocity_noise > 0.0:
                    vj = vj + self.rng.normal(0.0, spec.velocity_noise, j.nv)
                self._held[n] = (ts, qj, vj)
                fresh[n] = k != self._last_k[n]
                self._last_k[n] = k
            ts, qj, vj = self._held[n]  # type: ignore[misc]
            alpha[j.idx_q:j.idx_q + j.nq] = qj
            if spec.velocity:
                v[j.idx_v:j.idx_v + j.nv] = vj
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
