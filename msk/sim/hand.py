"""The simulator's stand-in for the person who moves the limb during a sampling session (Section 4.3.2).

The hand holds the limb with an impedance (a spring-damper towards its own target, applied inside the
plant's 1 kHz loop) and supports the limb's weight, while its target moves smoothly through the workspace:
minimum-jerk segments between waypoints, each waypoint chosen among random candidates as the one whose
coverage cell has been visited least, so the whole workspace is swept "as a person would", slowly enough
(``speed`` [rad/s] peak) for the force control to keep the tendons near their setpoint.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Slerp

from msk.model import quaternion as quat

try:  # scipy's compiled rotation kernels: the very operations Slerp.__call__ runs, without its array-API layer
    from scipy.spatial.transform import _rotation_cy as _cy

    _FAST = all(hasattr(_cy, f) for f in ("from_rotvec", "compose_quat", "from_quat", "as_quat", "inv", "as_rotvec"))
except ImportError:  # pragma: no cover - another scipy layout: Slerp itself
    _cy, _FAST = None, False
from msk.model.robot import Robot
from msk.model.workspace import Workspace


def _key_and_rotvec(qa: np.ndarray, qb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What ``Slerp([0, 1], Rotation.from_quat([qa, qb]))`` keeps, through scipy's compiled kernels (the very
    operations of ``Rotation.from_quat``, ``inv``, ``__mul__`` and ``as_rotvec``; bit for bit, tested): the key
    rotation Qa (1, 4) normalised, x y z w, and the rotation vector (3,) [rad] of Qa~ o Qb.  Measured: 25 us
    against 203 us through the Rotation and Slerp objects."""
    q = _cy.from_quat(np.stack([qa, qb]), normalize=True, copy=True, scalar_first=False)
    rel = _cy.from_quat(_cy.compose_quat(_cy.inv(q[0:1]), q[1:2]), normalize=True, copy=False, scalar_first=False)
    key = np.array(_cy.as_quat(q[0:1], canonical=False, scalar_first=False), dtype=float)
    return key, np.array(_cy.as_rotvec(rel, degrees=False), dtype=float)[0]


class WorkspaceHand:
    """Target generator and impedance of the simulated hand (see module docstring)."""

    def __init__(self, robot: Robot, workspace: Workspace, rng: np.random.Generator, speed: float = 0.5,
                 stiffness: float = 15.0, candidates: int = 24) -> None:
        self.robot = robot
        self.ws = workspace
        self.rng = rng
        self.speed = float(speed)
        self.stiffness = float(stiffness)
        self.candidates = int(candidates)
        sk = robot.skeleton
        h = sk.mass_matrix(sk.neutral())
        self.damping = 2.0 * 0.7 * float(np.sqrt(self.stiffness * np.max(np.diag(h))))
        self.visits: dict[int, int] = {}
        self._a = sk.neutral()
        self._b = sk.neutral()
        self._t0 = 0.0
        self._T = 0.0
        self._omega: list[np.ndarray] = []
        self._slerp: list[Slerp | None] = []
        # per joint of the segment: (idx_q, idx_v, Slerp's key rotation (1, 4), its rotation vector (1, 3)) for a
        # spherical joint, (idx_q, idx_v, a, b - a) for a 1-dof joint (target() reads these, not the objects)
        self._seg: list[tuple] = []  # type: ignore[type-arg]

    def note_visit(self, alpha: np.ndarray) -> None:
        c = self.ws.cell(alpha)
        self.visits[c] = self.visits.get(c, 0) + 1

    def note_visits(self, alphas: np.ndarray) -> None:
        """:meth:`note_visit` of each row of ``alphas`` (N x nq), in order."""
        for c in self.ws.cells(alphas).tolist():
            self.visits[c] = self.visits.get(c, 0) + 1

    def _next_waypoint(self) -> np.ndarray:
        cands = self.ws.sample(self.rng, self.candidates)
        counts = np.array([self.visits.get(c, 0) for c in self.ws.cells(cands).tolist()])
        best = np.flatnonzero(counts == counts.min())
        return cands[int(self.rng.choice(best))]

    def _start_segment(self, t: float, a: np.ndarray) -> None:
        sk = self.robot.skeleton
        self._a = a.copy()
        self._b = self._next_waypoint()
        dist = 0.0
        self._omega = []
        self._slerp = []
        self._seg = []
        for j in sk.joints:
            iq, iv = j.idx_q, j.idx_v
            if j.is_spherical:
                # the shortest rotation from a to b, as a moving-frame rotation vector (log of Qa~ o Qb)
                if _FAST:
                    key, w = _key_and_rotvec(self._a[iq:iq + 4], self._b[iq:iq + 4])
                    self._slerp.append(None)
                    self._seg.append((iq, iv, key, w.reshape(1, 3), w))
                else:  # pragma: no cover - see the import (and the reference path of the tests)
                    r = quat.rotations(np.stack([quat.to_thesis(self._a[iq:iq + 4]),
                                                 quat.to_thesis(self._b[iq:iq + 4])]))
                    w = (r[0].inv() * r[1]).as_rotvec()
                    slerp = Slerp([0.0, 1.0], r)
                    self._slerp.append(slerp)
                    self._seg.append((iq, iv, np.array(slerp.rotations.as_quat(), dtype=float).reshape(1, 4),
                                      np.array(slerp.rotvecs, dtype=float).reshape(1, 3), w))
                self._omega.append(w)
                dist = max(dist, float(np.linalg.norm(w)))
            else:
                self._slerp.append(None)
                d = self._b[iq] - self._a[iq]
                self._omega.append(np.array([d]))
                self._seg.append((iq, iv, float(self._a[iq]), float(d), None))
                dist = max(dist, abs(float(d)))
        # minimum-jerk peak speed is 1.875 x the mean speed
        self._T = max(0.8, 1.875 * dist / self.speed)
        self._t0 = t

    def target(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The hand's target configuration (nq) and velocity (nv) at robot time t [s]."""
        if t >= self._t0 + self._T:
            self._start_segment(t, self._b)
        tau = min(max((t - self._t0) / self._T, 0.0), 1.0)
        s = 10 * tau ** 3 - 15 * tau ** 4 + 6 * tau ** 5
        sd = (30 * tau ** 2 - 60 * tau ** 3 + 30 * tau ** 4) / self._T
        alpha = self._a.copy()
        v = np.zeros(self.robot.skeleton.nv)
        if not _FAST:  # pragma: no cover - see the import
            return self._target_slerp(s, sd, alpha, v)
        for iq, iv, qa, rv, w in self._seg:
            if w is not None:
                # Slerp(s) = Qa o exp(s w), computed as scipy's Slerp.__call__ does (bit for bit, tested):
                # from_rotvec(w s), compose with the key rotation, normalise; Pinocchio order throughout
                q = _cy.from_quat(_cy.compose_quat(qa, _cy.from_rotvec(rv * s, degrees=False)), normalize=True,
                                  copy=False, scalar_first=False)
                alpha[iq:iq + 4] = _cy.as_quat(q, canonical=False, scalar_first=False)[0]
                v[iv:iv + 3] = sd * w
            else:
                alpha[iq] = qa + s * rv
                v[iv] = sd * rv
        return alpha, v

    def segment_end(self) -> float:
        """The robot time [s] at which the current segment ends: :meth:`target` at or after it starts the
        next one (its waypoint chosen by the cells visited so far)."""
        return self._t0 + self._T

    def targets(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`target` at each of ``times`` [s] (all inside the current segment, before
        :meth:`segment_end`): configurations (N, nq) and velocities (N, nv), the same numbers, the rotations
        of all times in one call of each of scipy's kernels."""
        times = np.asarray(times, dtype=float)
        n = times.shape[0]
        sk = self.robot.skeleton
        alpha = np.tile(self._a, (n, 1))
        v = np.zeros((n, sk.nv))
        if n == 0:
            return alpha, v
        if not _FAST:  # pragma: no cover - see the import
            for r, t in enumerate(times):
                alpha[r], v[r] = self.target(float(t))
            return alpha, v
        t0, T = self._t0, self._T
        if np.any(times >= t0 + T):
            raise ValueError("targets(): a time beyond the current segment")
        # target()'s arithmetic over the array (numpy's power calls pow as Python's float power does; tested)
        tau = np.minimum(np.maximum((times - t0) / T, 0.0), 1.0)
        s = 10 * tau ** 3 - 15 * tau ** 4 + 6 * tau ** 5
        sd = (30 * tau ** 2 - 60 * tau ** 3 + 30 * tau ** 4) / T
        for iq, iv, qa, rv, w in self._seg:
            if w is not None:
                q = _cy.from_quat(_cy.compose_quat(qa, _cy.from_rotvec(rv * s[:, None], degrees=False)),
                                  normalize=True, copy=False, scalar_first=False)
                alpha[:, iq:iq + 4] = _cy.as_quat(q, canonical=False, scalar_first=False)
                v[:, iv:iv + 3] = sd[:, None] * w
            else:
                alpha[:, iq] = qa + s * rv
                v[:, iv] = sd * rv
        return alpha, v

    def _target_slerp(self, s: float, sd: float, alpha: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """target() through scipy's Slerp objects (the reference of the fast path)."""
        sk = self.robot.skeleton
        for j, w, slerp in zip(sk.joints, self._omega, self._slerp, strict=True):
            if slerp is not None:
                # Qa o exp(s w): scipy's Slerp keeps Qa's sign (w >= 0 of the relative rotation)
                alpha[j.idx_q:j.idx_q + 4] = quat.to_pinocchio(quat.to_thesis(slerp(s).as_quat()))
                v[j.idx_v:j.idx_v + 3] = sd * w
            else:
                alpha[j.idx_q] = self._a[j.idx_q] + s * w[0]
                v[j.idx_v] = sd * w[0]
        return alpha, v

    def reset(self, t: float, alpha: np.ndarray) -> None:
        self._b = np.asarray(alpha, dtype=float).copy()
        self._t0, self._T = t, 0.0
