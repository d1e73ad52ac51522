"""Muscle lengths l(alpha) and the muscle Jacobian L(alpha) in compiled code, on the tree's arrays
(:mod:`msk.model.tree`): the evaluation the simulator runs at every substep and :class:`msk.model.path.MusclePaths`
runs for the controllers (Eq. 4.44-4.46; the wrap geometry of :mod:`msk.model.wrapping`).

:func:`muscle_arrays` resolves a robot's anchors and obstacles against its skeleton once: each point in its
joint's frame, each obstacle's rotation (z = a cylinder's axis) in its joint's frame, and the chains of
joints that move each muscle's bodies (:func:`muscle_chains`).  Checked against Pinocchio's frame Jacobians
(``MusclePaths``' reference evaluation) in tests/model/test_path.py and tests/sim/test_plant.py.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from msk.model.robot import Robot
from msk.model.tree import TreeArrays, forward_kinematics_into
from msk.model.wrapping import KIND_CODES, world_gradients


@dataclass(frozen=True)
class MuscleArrays:
    """A robot's muscle paths as the kernels' arrays (m muscles, nj joints).

    ``mus_i`` (4 + nj, m) int64: origin joint, insertion joint, obstacle joint, wrap kind, then the chain
    flags of :func:`muscle_chains`; ``mus_pts`` (3, m, 3): origin, insertion and obstacle centre [m], each in
    its joint's frame; ``w_rot`` (m, 3, 3): the obstacle frame in its joint's frame; ``w_radius`` (m,) [m]."""

    mus_i: np.ndarray
    mus_pts: np.ndarray
    w_rot: np.ndarray
    w_radius: np.ndarray


def muscle_arrays(robot: Robot, tree: TreeArrays) -> MuscleArrays:
    """The :class:`MuscleArrays` of ``robot`` on its tree (``tree_from_skeleton(robot.skeleton)``)."""
    sk = robot.skeleton
    m = len(robot.muscles)
    ids = np.zeros((m, 4), dtype=np.int64)      # origin joint, insertion joint, obstacle joint, wrap kind
    pts = np.zeros((m, 3, 3))                   # origin, insertion, obstacle centre (joint frames)
    w_rot = np.tile(np.eye(3), (m, 1, 1))
    w_radius = np.zeros(m)

    def anchor(body: str, point: tuple[float, float, float]) -> tuple[int, np.ndarray]:
        fr = sk.model.frames[sk.frame_id(body)]
        return int(fr.parentJoint), np.asarray(fr.placement.act(np.asarray(point, dtype=float)))

    for i, mu in enumerate(robot.muscles):
        ids[i, 0], pts[i, 0] = anchor(mu.origin.body, mu.origin.point)
        ids[i, 1], pts[i, 1] = anchor(mu.insertion.body, mu.insertion.point)
        if mu.wrap:
            w = mu.wrap[0]
            ids[i, 3] = KIND_CODES[w.kind]
            fr = sk.model.frames[sk.frame_id(w.body)]
            ids[i, 2] = int(fr.parentJoint)
            pts[i, 2] = fr.placement.act(np.asarray(w.center, dtype=float))
            z = np.asarray(w.axis, dtype=float)
            x0 = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
            x = x0 - z * (z @ x0)
            x /= np.linalg.norm(x)
            w_rot[i] = fr.placement.rotation @ np.column_stack([x, np.cross(z, x), z])
            w_radius[i] = w.radius
    chains = muscle_chains(tree.parent, ids[:, 0], ids[:, 1], ids[:, 2], ids[:, 3])
    return MuscleArrays(np.ascontiguousarray(np.vstack([ids.T, chains])),
                        np.ascontiguousarray(pts.transpose(1, 0, 2)), w_rot, w_radius)


@njit(cache=True, inline="always")
def _point_world(rot, pos, j, local, out):  # type: ignore[no-untyped-def]
    for a in range(3):
        out[a] = rot[j, a, 0] * local[0] + rot[j, a, 1] * local[1] + rot[j, a, 2] * local[2] + pos[j, a]


def muscle_chains(parent: np.ndarray, o_joint: np.ndarray, i_joint: np.ndarray, w_joint: np.ndarray,
                  w_kind: np.ndarray) -> np.ndarray:
    """(nj, m) int64 flags of the joints whose motion moves a muscle's points relative to its obstacle:
    bit 1 the joint is on the chain from the base to the origin's body, bit 2 to the insertion's, bit 4 to the
    obstacle's (none for a straight line).  A joint on both an end point's and the obstacle's chain moves the
    point and the obstacle together and drops out of that point's relative Jacobian."""
    nj, m = parent.shape[0], o_joint.shape[0]
    flags = np.zeros((nj, m), dtype=np.int64)
    for i in range(m):
        for bit, j in ((1, int(o_joint[i])), (2, int(i_joint[i])), (4, int(w_joint[i]) if w_kind[i] else 0)):
            while j > 0:
                flags[j, i] |= bit
                j = int(parent[j])
    return flags


@njit(cache=True)
def muscle_geometry(parent, kind, idx_q, idx_v, axis, rot0, pos0,
                    o_joint, o_point, i_joint, i_point, w_kind, w_joint, w_center, w_rot, w_radius, chains,
                    q, rot, pos, l_out, L_out, status_out):  # type: ignore[no-untyped-def]
    """Muscle lengths l [m] (Eq. 4.44) and the muscle Jacobian L = dl/dq (m x nv, Eq. 4.45-4.46) at q.

    Anchors and obstacles are given in their joint's frame; ``chains`` from :func:`muscle_chains`.  The end
    points' Jacobians are taken relative to the obstacle's body (see
    :func:`msk.model.wrapping.jacobian_row_into`); for a straight line the base is used.
    """
    muscle_geometry_into(parent, kind, idx_q, idx_v, axis, rot0, pos0, o_joint, o_point, i_joint, i_point, w_kind,
                         w_joint, w_center, w_rot, w_radius, chains, q, rot, pos, l_out, L_out, status_out,
                         np.empty(3), np.empty(3), np.empty(3), np.empty((3, 3)), np.empty((3, 3)),
                         np.empty((3, 3)))


@njit(cache=True)
def muscle_geometry_into(parent, kind, idx_q, idx_v, axis, rot0, pos0,
                         o_joint, o_point, i_joint, i_point, w_kind, w_joint, w_center, w_rot, w_radius, chains,
                         q, rot, pos, l_out, L_out, status_out, p, x, c_obs, r_obs, rj,
                         tmp):  # type: ignore[no-untyped-def]
    """:func:`muscle_geometry` without allocating: p, x, c_obs (3,), r_obs, rj, tmp (3, 3) are scratch.

    Each row L_i = w_p^T J_rel(p) + w_x^T J_rel(x) (Eq. 4.45-4.46, :func:`msk.model.wrapping.jacobian_row_into`)
    is summed joint by joint without forming the point Jacobians: a revolute joint k with world axis
    omega_k at p_k adds w . (omega_k x (y - p_k)) = omega_k . ((y - p_k) x w) for each point y its motion
    moves relative to the obstacle (sign -1 for a joint that moves only the obstacle), a spherical joint
    the same for each of its moving frame's axes, a prismatic joint omega_k . w [m per unit of v].
    """
    forward_kinematics_into(parent, kind, idx_q, axis, rot0, pos0, q, rot, pos, rj, tmp)
    m = l_out.shape[0]
    nj = parent.shape[0]
    for i in range(m):
        oj, ij, wj = o_joint[i], i_joint[i], w_joint[i]
        _point_world(rot, pos, oj, o_point[i], p)
        _point_world(rot, pos, ij, i_point[i], x)
        if w_kind[i] == 0:
            for a in range(3):
                c_obs[a] = 0.0
                for b in range(3):
                    r_obs[a, b] = 1.0 if a == b else 0.0
        else:
            _point_world(rot, pos, wj, w_center[i], c_obs)
            for a in range(3):
                for b in range(3):
                    r_obs[a, b] = (rot[wj, a, 0] * w_rot[i, 0, b] + rot[wj, a, 1] * w_rot[i, 1, b]
                                   + rot[wj, a, 2] * w_rot[i, 2, b])
        l, st, wpx, wpy, wpz, wqx, wqy, wqz = world_gradients(w_kind[i], w_radius[i], r_obs, c_obs, p, x)
        l_out[i] = l
        status_out[i] = st
        row = L_out[i]
        for j in range(1, nj):
            f = chains[j, i]
            obs = (f >> 2) & 1
            cp = float((f & 1) - obs)
            cx = float(((f >> 1) & 1) - obs)
            k = kind[j]
            iv = idx_v[j]
            if cp == 0.0 and cx == 0.0:
                row[iv] = 0.0
                if k == 2:
                    row[iv + 1] = 0.0
                    row[iv + 2] = 0.0
                continue
            if k == 1:
                a0, a1, a2 = axis[j, 0], axis[j, 1], axis[j, 2]
                row[iv] = ((rot[j, 0, 0] * a0 + rot[j, 0, 1] * a1 + rot[j, 0, 2] * a2) * (cp * wpx + cx * wqx)
                           + (rot[j, 1, 0] * a0 + rot[j, 1, 1] * a1 + rot[j, 1, 2] * a2) * (cp * wpy + cx * wqy)
                           + (rot[j, 2, 0] * a0 + rot[j, 2, 1] * a1 + rot[j, 2, 2] * a2) * (cp * wpz + cx * wqz))
                continue
            # u = cp (p - p_j) x w_p + cx (x - p_j) x w_x: the moment of the gradients about the joint
            d0, d1, d2 = p[0] - pos[j, 0], p[1] - pos[j, 1], p[2] - pos[j, 2]
            e0, e1, e2 = x[0] - pos[j, 0], x[1] - pos[j, 1], x[2] - pos[j, 2]
            u0 = cp * (d1 * wpz - d2 * wpy) + cx * (e1 * wqz - e2 * wqy)
            u1 = cp * (d2 * wpx - d0 * wpz) + cx * (e2 * wqx - e0 * wqz)
            u2 = cp * (d0 * wpy - d1 * wpx) + cx * (e0 * wqy - e1 * wqx)
            if k == 0:
                a0, a1, a2 = axis[j, 0], axis[j, 1], axis[j, 2]
                row[iv] = ((rot[j, 0, 0] * a0 + rot[j, 0, 1] * a1 + rot[j, 0, 2] * a2) * u0
                           + (rot[j, 1, 0] * a0 + rot[j, 1, 1] * a1 + rot[j, 1, 2] * a2) * u1
                           + (rot[j, 2, 0] * a0 + rot[j, 2, 1] * a1 + rot[j, 2, 2] * a2) * u2)
            else:
                for c in range(3):
                    row[iv + c] = rot[j, 0, c] * u0 + rot[j, 1, c] * u1 + rot[j, 2, c] * u2


@njit(cache=True)
def paths_into(tree_i, axis, rot0, pos0, mus_i, mus_pts, w_rot, w_radius, q, rot, pos, l_out, L_out,
               status_out):  # type: ignore[no-untyped-def]
    """:func:`muscle_geometry` on the packed arrays (``tree_i`` (nj, 4): parent, kind, idx_q, idx_v; the rest
    as in :class:`MuscleArrays`), for callers outside the simulator's loop: fewer arguments to dispatch."""
    muscle_geometry(tree_i[:, 0], tree_i[:, 1], tree_i[:, 2], tree_i[:, 3], axis, rot0, pos0, mus_i[0], mus_pts[0],
                    mus_i[1], mus_pts[1], mus_i[3], mus_i[2], mus_pts[2], w_rot, w_radius, mus_i[4:], q, rot, pos,
                    l_out, L_out, status_out)


@njit(cache=True)
def config_paths_into(alpha, quat_starts, tree_i, axis, rot0, pos0, mus_i, mus_pts, w_rot, w_radius, q, rot, pos,
                      l_out, L_out, status_out):  # type: ignore[no-untyped-def]
    """:func:`normalized_config` of ``alpha`` into ``q``, then (when it returns -1, done) :func:`paths_into` at
    ``q``, in one compiled call.  Returns normalized_config's code (the geometry is computed only on -1)."""
    st = normalized_config(alpha, quat_starts, q)
    if st == -1:
        paths_into(tree_i, axis, rot0, pos0, mus_i, mus_pts, w_rot, w_radius, q, rot, pos, l_out, L_out, status_out)
    return st


@njit(cache=True)
def normalized_config(alpha, quat_starts, out):  # type: ignore[no-untyped-def]
    """``out`` = ``alpha`` with every quaternion (entries s .. s + 3 for s in ``quat_starts``) divided by its
    norm.  Returns -1 when done, -2 for a non-finite entry, or the start of a zero quaternion."""
    for k in range(alpha.shape[0]):
        x = alpha[k]
        if not np.isfinite(x):
            return -2
        out[k] = x
    for s in quat_starts:
        n = np.sqrt(out[s] * out[s] + out[s + 1] * out[s + 1] + out[s + 2] * out[s + 2] + out[s + 3] * out[s + 3])
        if n == 0.0:
            return s
        for k in range(4):
            out[s + k] /= n
    return -1
