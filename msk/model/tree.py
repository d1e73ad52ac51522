"""The skeleton's kinematic tree as flat arrays, with compiled forward kinematics and integration.

The simulator evaluates muscle paths at every ECU tick (1 kHz); calling Pinocchio from Python for every
frame placement and Jacobian would cost more than the whole step budget, so the tree is extracted once
from the ``pinocchio.Model`` into arrays and walked by numba code.  The results are checked against
Pinocchio in ``tests/model/test_tree.py``.

Conventions as in Pinocchio: joint 0 is the fixed base; a revolute joint turns about its local axis, a
prismatic joint slides along it, a spherical joint's configuration is a unit quaternion (x, y, z, w) and
its velocity the angular velocity in its moving frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numba import njit

from msk.model.skeleton import Skeleton

KIND_REVOLUTE, KIND_PRISMATIC, KIND_SPHERICAL = 0, 1, 2


@dataclass(frozen=True)
class TreeArrays:
    """Flat description of the joint tree (index 0 = base).

    parent (nj,), kind (nj,), idx_q (nj,), idx_v (nj,), axis (nj, 3) local motion axis,
    rot0 (nj, 3, 3) / pos0 (nj, 3): placement of each joint frame in its parent joint frame at q = 0.
    """

    parent: np.ndarray
    kind: np.ndarray
    idx_q: np.ndarray
    idx_v: np.ndarray
    axis: np.ndarray
    rot0: np.ndarray
    pos0: np.ndarray
    nv: int

    def indices(self) -> np.ndarray:
        """(nj, 4) int64, contiguous: parent, kind, idx_q, idx_v per joint (the compiled kernels' ``tree_i``)."""
        return np.ascontiguousarray(np.column_stack([self.parent, self.kind, self.idx_q, self.idx_v]),
                                    dtype=np.int64)


def tree_from_skeleton(skeleton: Skeleton) -> TreeArrays:
    model = skeleton.model
    nj = model.njoints
    parent = np.zeros(nj, dtype=np.int64)
    kind = np.full(nj, -1, dtype=np.int64)
    idx_q = np.zeros(nj, dtype=np.int64)
    idx_v = np.zeros(nj, dtype=np.int64)
    axis = np.zeros((nj, 3))
    rot0 = np.tile(np.eye(3), (nj, 1, 1))
    pos0 = np.zeros((nj, 3))
    by_index = {j.index: j for j in skeleton.joints}
    for j in range(1, nj):
        jj = by_index[j]
        parent[j] = model.parents[j]
        kind[j] = {"revolute": KIND_REVOLUTE, "prismatic": KIND_PRISMATIC, "spherical": KIND_SPHERICAL}[jj.kind]
        idx_q[j] = jj.idx_q
        idx_v[j] = jj.idx_v
        axis[j] = jj.axis
        placement: pin.SE3 = model.jointPlacements[j]
        rot0[j] = placement.rotation
        pos0[j] = placement.translation
    return TreeArrays(parent, kind, idx_q, idx_v, axis, rot0, pos0, int(model.nv))


@njit(cache=True)
def axis_angle_into(ax: np.ndarray, angle: float, out: np.ndarray) -> None:
    """Rotation matrix of ``angle`` [rad] about the unit axis ``ax`` (Rodrigues), written into ``out``."""
    c, s = np.cos(angle), np.sin(angle)
    x, y, z = ax[0], ax[1], ax[2]
    t = 1.0 - c
    out[0, 0] = c + x * x * t
    out[0, 1] = x * y * t - z * s
    out[0, 2] = x * z * t + y * s
    out[1, 0] = y * x * t + z * s
    out[1, 1] = c + y * y * t
    out[1, 2] = y * z * t - x * s
    out[2, 0] = z * x * t - y * s
    out[2, 1] = z * y * t + x * s
    out[2, 2] = c + z * z * t


@njit(cache=True)
def quat_matrix_into(x: float, y: float, z: float, w: float, out: np.ndarray) -> None:
    """Rotation matrix of a unit quaternion in Pinocchio order (x, y, z, w) (Eq. A.25), written into ``out``."""
    out[0, 0] = 1 - 2 * (y * y + z * z)
    out[0, 1] = 2 * (x * y - w * z)
    out[0, 2] = 2 * (x * z + w * y)
    out[1, 0] = 2 * (x * y + w * z)
    out[1, 1] = 1 - 2 * (x * x + z * z)
    out[1, 2] = 2 * (y * z - w * x)
    out[2, 0] = 2 * (x * z - w * y)
    out[2, 1] = 2 * (y * z + w * x)
    out[2, 2] = 1 - 2 * (x * x + y * y)


@njit(cache=True)
def forward_kinematics(parent, kind, idx_q, axis, rot0, pos0, q, rot, pos):  # type: ignore[no-untyped-def]
    """World placement (rot[j], pos[j]) of every joint's moving frame at configuration q (written in place)."""
    forward_kinematics_into(parent, kind, idx_q, axis, rot0, pos0, q, rot, pos, np.empty((3, 3)), np.empty((3, 3)))


@njit(cache=True)
def forward_kinematics_into(parent, kind, idx_q, axis, rot0, pos0, q, rot, pos, rj, tmp):  # type: ignore[no-untyped-def]
    """:func:`forward_kinematics` without allocating (rj, tmp: (3, 3) scratch arrays)."""
    nj = parent.shape[0]
    for a in range(3):
        pos[0, a] = 0.0
        for b in range(3):
            rot[0, a, b] = 1.0 if a == b else 0.0
    for j in range(1, nj):
        p = parent[j]
        k = kind[j]
        iq = idx_q[j]
        # tmp = R_parent rot0; pos = R_parent pos0 + p_parent
        for a in range(3):
            pos[j, a] = (rot[p, a, 0] * pos0[j, 0] + rot[p, a, 1] * pos0[j, 1] + rot[p, a, 2] * pos0[j, 2]
                         + pos[p, a])
            for b in range(3):
                tmp[a, b] = rot[p, a, 0] * rot0[j, 0, b] + rot[p, a, 1] * rot0[j, 1, b] + rot[p, a, 2] * rot0[j, 2, b]
        if k == 1:
            d = q[iq]
            for a in range(3):
                pos[j, a] += (tmp[a, 0] * axis[j, 0] + tmp[a, 1] * axis[j, 1] + tmp[a, 2] * axis[j, 2]) * d
                for b in range(3):
                    rot[j, a, b] = tmp[a, b]
            continue
        if k == 0:
            axis_angle_into(axis[j], q[iq], rj)
        else:
            quat_matrix_into(q[iq], q[iq + 1], q[iq + 2], q[iq + 3], rj)
        for a in range(3):
            for b in range(3):
                rot[j, a, b] = tmp[a, 0] * rj[0, b] + tmp[a, 1] * rj[1, b] + tmp[a, 2] * rj[2, b]


@njit(cache=True)
def integrate_config(kind, idx_q, idx_v, q, v, dt, out):  # type: ignore[no-untyped-def]
    """out = q (+) v dt on the configuration manifold: exact exponential map for spherical joints
    (q_new = q o exp(v dt / 2), then normalised, Eq. A.43-A.44), Euler for 1-dof joints."""
    out[:] = q
    for j in range(1, kind.shape[0]):
        iq, iv = idx_q[j], idx_v[j]
        if kind[j] == 2:
            wx, wy, wz = v[iv] * dt, v[iv + 1] * dt, v[iv + 2] * dt
            th = np.sqrt(wx * wx + wy * wy + wz * wz)
            if th < 1e-12:
                c, s = 1.0, 0.5
            else:
                c, s = np.cos(0.5 * th), np.sin(0.5 * th) / th
            dx, dy, dz, dw = wx * s, wy * s, wz * s, c
            x, y, z, w = q[iq], q[iq + 1], q[iq + 2], q[iq + 3]
            # Hamilton product q o dq, (x, y, z, w) order
            nx = w * dx + x * dw + y * dz - z * dy
            ny = w * dy - x * dz + y * dw + z * dx
            nz = w * dz + x * dy - y * dx + z * dw
            nw = w * dw - x * dx - y * dy - z * dz
            n = np.sqrt(nx * nx + ny * ny + nz * nz + nw * nw)
            out[iq] = nx / n
            out[iq + 1] = ny / n
            out[iq + 2] = nz / n
            out[iq + 3] = nw / n
        else:
            out[iq] = q[iq] + v[iv] * dt
