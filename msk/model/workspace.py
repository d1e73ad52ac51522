"""The workspace a sampling session explores and a fitted model covers (docs/contracts.md, "Robot description").

A revolute joint ranges over [lower, upper]; a spherical joint's child frame axis ``a`` may tilt up to
``cone`` from its rest direction and twist about it within [twist_lower, twist_upper].  A unit quaternion
is split into swing and twist about ``a``: Q = Q_swing o Q_twist with Q_twist a rotation about ``a``
(twist angle psi = 2 atan2(eps . a, eta)) and Q_swing a rotation about an axis perpendicular to ``a``
(its angle is the tilt).

Coverage (shown by ``msk collect``) is the share of joint-space cells visited, cells being a product grid:
per spherical joint the swing vector (tilt x its direction, 2-D) on a square grid of ``swing_cell`` [rad]
restricted to the cone, times twist bins of ``twist_cell`` [rad]; per revolute joint bins of
``angle_cell`` [rad].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from msk.model import quaternion as quat
from msk.model.robot import Robot


def _perpendicular_basis(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = a / np.linalg.norm(a)
    t = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = t - a * (a @ t)
    u /= np.linalg.norm(u)
    return u, np.cross(a, u)


def swing_twist(q_wxyz: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, float]:
    """Swing rotation vector (3,) [rad], perpendicular to ``axis``, and twist angle [rad] of a quaternion
    (thesis order) about ``axis`` (unit, child frame)."""
    q = np.asarray(q_wxyz, dtype=float)
    q = -q if q[0] < 0.0 else q * 1.0   # quat.hemisphere (a sign flip is exact), without np.where
    a = np.asarray(axis, dtype=float)
    psi = 2.0 * np.arctan2(float(q[1:] @ a), float(q[0]))
    psi = (psi + np.pi) % (2 * np.pi) - np.pi
    q_twist = quat.from_axis_angle(a, psi)
    q_swing = quat.hemisphere(quat.product(q, quat.conjugate(q_twist)))
    s = np.linalg.norm(q_swing[1:])
    if s < 1e-15:
        return np.zeros(3), psi
    ang = 2.0 * np.arctan2(s, q_swing[0])
    return q_swing[1:] / s * ang, psi


def _bin(x: float, n: int) -> int:
    """int(np.clip(x, 0, n - 1)) for a number x, without numpy's scalar overhead (NaN raises as before)."""
    x = float(x)
    if x != x:
        return int(x)
    if x <= 0.0:
        return 0
    return int(x) if x < n - 1 else n - 1


@njit(cache=True, inline="always")
def _bin_nb(x, n):  # type: ignore[no-untyped-def]
    """:func:`_bin` in compiled code; -1 for a NaN."""
    if x != x:
        return -1
    if x <= 0.0:
        return 0
    return int(x) if x < n - 1 else n - 1


@njit(cache=True)
def _cells_kernel(al, pi, pf, out):  # type: ignore[no-untyped-def]
    """:meth:`Workspace.cells` of each row of ``al`` into ``out``: :meth:`Workspace.cell_reference`'s
    swing-twist split and bins written out on scalars; False if a coordinate is NaN."""
    for r in range(al.shape[0]):
        idx = 0
        for k in range(pi.shape[0]):
            iq, n, nt, size = pi[k, 1], pi[k, 2], pi[k, 3], pi[k, 4]
            if pi[k, 0] == 1:
                qx, qy, qz, qw = al[r, iq], al[r, iq + 1], al[r, iq + 2], al[r, iq + 3]
                if qw < 0.0:
                    qw, qx, qy, qz = -qw, -qx, -qy, -qz
                psi = 2.0 * math.atan2(qx * pf[k, 0] + qy * pf[k, 1] + qz * pf[k, 2], qw)
                psi = (psi + math.pi) % (2.0 * math.pi) - math.pi
                c, sn = math.cos(psi / 2.0), math.sin(psi / 2.0)
                x2, y2, z2 = -(sn * pf[k, 3]), -(sn * pf[k, 4]), -(sn * pf[k, 5])
                pw = qw * c - qx * x2 - qy * y2 - qz * z2
                px = qw * x2 + c * qx + qy * z2 - qz * y2
                py = qw * y2 + c * qy + qz * x2 - qx * z2
                pz = qw * z2 + c * qz + qx * y2 - qy * x2
                if pw < 0.0:
                    pw, px, py, pz = pw * -1.0, px * -1.0, py * -1.0, pz * -1.0
                sw_n = math.sqrt(px * px + py * py + pz * pz)
                if sw_n < 1e-15:
                    x = y = 0.0
                else:
                    ang = 2.0 * math.atan2(sw_n, pw)
                    sx, sy, sz = px / sw_n * ang, py / sw_n * ang, pz / sw_n * ang
                    x = sx * pf[k, 7] + sy * pf[k, 8] + sz * pf[k, 9]
                    y = sx * pf[k, 10] + sy * pf[k, 11] + sz * pf[k, 12]
                cone = pf[k, 6]
                ix = _bin_nb((x + cone) / (2 * cone) * n, n)
                iy = _bin_nb((y + cone) / (2 * cone) * n, n)
                it = _bin_nb((psi - pf[k, 13]) / (pf[k, 14] - pf[k, 13]) * nt, nt)
                if ix < 0 or iy < 0 or it < 0:
                    return False
                jc = (ix * n + iy) * nt + it
            else:
                lo, hi = pf[k, 0], pf[k, 1]
                jc = _bin_nb((al[r, iq] - lo) / (hi - lo) * n, n)
                if jc < 0:
                    return False
            idx = idx * size + jc
        out[r] = idx
    return True


@njit(cache=True)
def _swing_twist_quats(phi, tilt, psi, u, w, au, iq, out):  # type: ignore[no-untyped-def]
    """Row k of ``out``, columns iq .. iq + 3: hemisphere(Q_swing o Q_twist) in Pinocchio order, Q_swing the
    rotation by tilt[k] about cos(phi[k]) u + sin(phi[k]) w (normalised), Q_twist by psi[k] about ``au``
    (:meth:`Workspace.sample`, the quaternion product of msk.model.quaternion written out)."""
    for k in range(phi.shape[0]):
        c, sn = math.cos(phi[k]), math.sin(phi[k])
        a0, a1, a2 = c * u[0] + sn * w[0], c * u[1] + sn * w[1], c * u[2] + sn * w[2]
        nrm = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        a0, a1, a2 = a0 / nrm, a1 / nrm, a2 / nrm
        t2, p2 = tilt[k] / 2.0, psi[k] / 2.0
        qw1, st = math.cos(t2), math.sin(t2)
        qx1, qy1, qz1 = st * a0, st * a1, st * a2
        qw2, sp = math.cos(p2), math.sin(p2)
        qx2, qy2, qz2 = sp * au[0], sp * au[1], sp * au[2]
        pw = qw1 * qw2 - qx1 * qx2 - qy1 * qy2 - qz1 * qz2
        px = qw1 * qx2 + qw2 * qx1 + qy1 * qz2 - qz1 * qy2
        py = qw1 * qy2 + qw2 * qy1 + qz1 * qx2 - qx1 * qz2
        pz = qw1 * qz2 + qw2 * qz1 + qx1 * qy2 - qy1 * qx2
        sg = -1.0 if pw < 0.0 else 1.0
        out[k, iq] = px * sg
        out[k, iq + 1] = py * sg
        out[k, iq + 2] = pz * sg
        out[k, iq + 3] = pw * sg


@dataclass
class Workspace:
    """The joint ranges of a robot as a sampling domain and a coverage grid."""

    robot: Robot
    swing_cell: float = 0.2
    twist_cell: float = 0.3
    angle_cell: float = 0.2

    def __post_init__(self) -> None:
        self._dims: list[tuple[str, object]] = []
        sizes: list[int] = []
        valid: list[np.ndarray] = []
        for j in self.robot.skeleton.joints:
            rng = self.robot.ranges[j.name]
            if j.is_spherical:
                n = max(1, int(np.ceil(2 * rng.cone / self.swing_cell)))
                nt = max(1, int(np.ceil((rng.twist_upper - rng.twist_lower) / self.twist_cell)))
                u, w = _perpendicular_basis(np.asarray(rng.axis))
                self._dims.append(("spherical", (rng, n, nt, u, w)))
                centres = (np.arange(n) + 0.5) * (2 * rng.cone / n) - rng.cone
                cx, cy = np.meshgrid(centres, centres, indexing="ij")
                inside = (np.hypot(cx, cy) <= rng.cone + 0.5 * self.swing_cell).ravel()
                valid.append(np.repeat(inside, nt))
                sizes.append(n * n * nt)
            else:
                n = max(1, int(np.ceil((rng.upper - rng.lower) / self.angle_cell)))
                self._dims.append(("revolute", (rng, n)))
                valid.append(np.ones(n, dtype=bool))
                sizes.append(n)
        self._sizes = sizes
        total = 1
        for v in valid:
            total *= int(v.sum())
        self.n_cells = total
        self._valid = valid
        # what cell() needs per joint, looked up once, as _cells_kernel's arrays: (spherical, idx_q, n, nt, size)
        # and (axis (3), unit axis (3), cone, u (3), w (3), twist lower, twist upper) or (lower, upper, 0...)
        self._plan_i = np.zeros((len(sizes), 5), dtype=np.int64)
        self._plan_f = np.zeros((len(sizes), 15))
        for k, (j, (kind, data), size) in enumerate(zip(self.robot.skeleton.joints, self._dims, sizes,
                                                        strict=True)):
            if kind == "spherical":
                rng, n, nt, u, w = data  # type: ignore[misc]
                a = np.asarray(rng.axis, dtype=float)
                self._plan_i[k] = (1, j.idx_q, n, nt, size)
                self._plan_f[k] = (*a, *(a / np.linalg.norm(a)), float(rng.cone), *u, *w, rng.twist_lower,
                                   rng.twist_upper)
            else:
                rng, n = data  # type: ignore[misc]
                self._plan_i[k] = (0, j.idx_q, n, 1, size)
                self._plan_f[k, :2] = (rng.lower, rng.upper)

    def _joint_cell(self, k: int, alpha: np.ndarray) -> int:
        kind, data = self._dims[k]
        j = self.robot.skeleton.joints[k]
        if kind == "spherical":
            rng, n, nt, u, w = data  # type: ignore[misc]
            q = alpha[j.idx_q:j.idx_q + 4]
            q = np.array([q[3], q[0], q[1], q[2]], dtype=float)   # quat.to_thesis
            sw, psi = swing_twist(q, np.asarray(rng.axis))
            x, y = float(sw @ u), float(sw @ w)
            ix = _bin((x + rng.cone) / (2 * rng.cone) * n, n)
            iy = _bin((y + rng.cone) / (2 * rng.cone) * n, n)
            it = _bin((psi - rng.twist_lower) / (rng.twist_upper - rng.twist_lower) * nt, nt)
            return (ix * n + iy) * nt + it
        rng, n = data  # type: ignore[misc]
        return _bin((alpha[j.idx_q] - rng.lower) / (rng.upper - rng.lower) * n, n)

    def cell(self, alpha: np.ndarray) -> int:
        """Index of the product-grid cell that holds ``alpha`` (Pinocchio order): :meth:`cells` of one pose
        (tested against :meth:`cell_reference`).  A NaN raises ValueError."""
        return int(self.cells(np.asarray(alpha, dtype=float)[None, :])[0])

    def cells(self, alphas: np.ndarray) -> np.ndarray:
        """:meth:`cell` of each row of ``alphas`` (N x nq) as an int64 array, in one compiled pass: the
        operations of :func:`swing_twist` and the bins written out on scalars (libm's atan2, sin and cos, which
        are numpy's on float64; the 3-vector dot products summed in order), equal to :meth:`cell_reference` on
        every pose tested (tests/model/test_workspace.py).  A NaN raises ValueError."""
        al = np.ascontiguousarray(alphas, dtype=float)
        out = np.empty(al.shape[0], dtype=np.int64)
        if not _cells_kernel(al, self._plan_i, self._plan_f, out):
            raise ValueError("cannot convert float NaN to integer")
        return out

    def cell_reference(self, alpha: np.ndarray) -> int:
        """:meth:`cell` through :func:`swing_twist` (the reference of the written-out path)."""
        idx = 0
        for k, size in enumerate(self._sizes):
            idx = idx * size + self._joint_cell(k, alpha)
        return idx

    def contains(self, alpha: np.ndarray, margin: float = 0.0) -> bool:
        """Whether ``alpha`` lies inside the ranges (widened by ``margin`` [rad])."""
        for j in self.robot.skeleton.joints:
            rng = self.robot.ranges[j.name]
            if j.is_spherical:
                sw, psi = swing_twist(quat.to_thesis(alpha[j.idx_q:j.idx_q + 4]), np.asarray(rng.axis))
                if np.linalg.norm(sw) > rng.cone + margin:
                    return False
                if not (rng.twist_lower - margin <= psi <= rng.twist_upper + margin):
                    return False
            elif not (rng.lower - margin <= alpha[j.idx_q] <= rng.upper + margin):
                return False
        return True

    def sample(self, rng: np.random.Generator, n: int = 1, shrink: float = 1.0, fast: bool = True) -> np.ndarray:
        """``n`` poses (n x nq) uniform over the workspace (spherical: uniform on the tilt cap and in twist),
        optionally shrunk towards the centre by ``shrink`` in (0, 1].  ``fast`` False: through
        msk.model.quaternion's functions (the reference of the written-out path; the same numbers)."""
        sk = self.robot.skeleton
        out = np.tile(sk.neutral(), (n, 1))
        for j, (_, data) in zip(sk.joints, self._dims, strict=True):
            r = self.robot.ranges[j.name]
            if j.is_spherical:
                a = np.asarray(r.axis)
                u, w = data[3], data[4]  # type: ignore[index]   # _perpendicular_basis(a), from __post_init__
                cone = r.cone * shrink
                cos_t = rng.uniform(np.cos(cone), 1.0, n)
                tilt = np.arccos(cos_t)
                phi = rng.uniform(0.0, 2 * np.pi, n)
                mid = 0.5 * (r.twist_lower + r.twist_upper)
                half = 0.5 * (r.twist_upper - r.twist_lower) * shrink
                psi = rng.uniform(mid - half, mid + half, n)
                if not fast:
                    for k in range(n):
                        ax = np.cos(phi[k]) * u + np.sin(phi[k]) * w
                        qs = quat.from_axis_angle(ax, tilt[k])
                        qt = quat.from_axis_angle(a, psi[k])
                        out[k, j.idx_q:j.idx_q + 4] = quat.to_pinocchio(quat.hemisphere(quat.product(qs, qt)))
                    continue
                # the same operations written out on scalars, compiled (math's sin and cos are numpy's on
                # float64; the 3-vector norm summed in order): Q = hemisphere(Q_swing o Q_twist)
                _swing_twist_quats(phi, tilt, psi, np.asarray(u, dtype=float), np.asarray(w, dtype=float),
                                   a / np.linalg.norm(a), j.idx_q, out)
            else:
                mid = 0.5 * (r.lower + r.upper)
                half = 0.5 * (r.upper - r.lower) * shrink
                out[:, j.idx_q] = rng.uniform(mid - half, mid + half, n)
        return out
