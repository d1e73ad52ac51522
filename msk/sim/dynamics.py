"""Compiled rigid-body dynamics of the skeleton tree: the recursive Newton-Euler algorithm (thesis Listing A.1,
Eq. A.53) and the joint-space inertia H(alpha) by unit-acceleration passes of it (Section A.4).

Used by the simulator's compiled 1 kHz loop (``PlantOptions.dynamics = "compiled"``, the default), so that a
whole host period runs in one compiled call; the Python loop calling Pinocchio's ABA is kept as
``dynamics = "pinocchio"``.  Both give the same forward dynamics: ``tests/sim/test_dynamics.py`` checks H,
C v + tau_G and the accelerations against Pinocchio (RNEA, CRBA, ABA) to 1e-10 on every shipped robot.

Conventions as :mod:`msk.model.tree` and Pinocchio: body quantities in each joint's moving frame, spatial
motion (omega, v) and force (n, f) vectors; a spherical joint's motion subspace is (I3; 0) (moving-frame
angular velocity), a revolute one (a; 0), a prismatic one (0; a).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from msk.model.skeleton import Skeleton
from msk.model.tree import axis_angle_into, quat_matrix_into


def body_inertias(skeleton: Skeleton) -> np.ndarray:
    """(nj, 13): per joint the mass [kg], the centre of mass (3) [m] in the joint frame and the inertia about
    the centre of mass (9, row-major) [kg m^2], from the Pinocchio model."""
    model = skeleton.model
    out = np.zeros((model.njoints, 13))
    for j in range(1, model.njoints):
        y = model.inertias[j]
        out[j, 0] = y.mass
        out[j, 1:4] = y.lever
        out[j, 4:13] = np.asarray(y.inertia).ravel()
    return out


@njit(cache=True, inline="always")
def _cross(a0, a1, a2, b0, b1, b2):  # type: ignore[no-untyped-def]
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True)
def joint_transforms(parent, kind, idx_q, axis, rot0, pos0, q, R, p):  # type: ignore[no-untyped-def]
    """R[j] (3x3), p[j] (3): orientation and origin of joint j's moving frame in its parent's frame at q."""
    rj = np.empty((3, 3))
    for j in range(1, parent.shape[0]):
        iq = idx_q[j]
        k = kind[j]
        for a in range(3):
            p[j, a] = pos0[j, a]
        if k == 0:
            axis_angle_into(axis[j], q[iq], rj)
        elif k == 1:
            for a in range(3):
                for b in range(3):
                    rj[a, b] = 1.0 if a == b else 0.0
                p[j, a] += (rot0[j, a, 0] * axis[j, 0] + rot0[j, a, 1] * axis[j, 1]
                            + rot0[j, a, 2] * axis[j, 2]) * q[iq]
        else:
            quat_matrix_into(q[iq], q[iq + 1], q[iq + 2], q[iq + 3], rj)
        for a in range(3):
            for b in range(3):
                R[j, a, b] = rot0[j, a, 0] * rj[0, b] + rot0[j, a, 1] * rj[1, b] + rot0[j, a, 2] * rj[2, b]


@njit(cache=True)
def rnea(parent, kind, idx_v, axis, inertia, gravity, R, p, qd, qdd, use_gravity, tau):  # type: ignore[no-untyped-def]
    """Recursive Newton-Euler (Listing A.1): tau = H qdd + C qd (+ tau_G if ``use_gravity``) [Nm], with the
    joint transforms R, p of :func:`joint_transforms`.  ``inertia`` from :func:`body_inertias`, ``gravity``
    the gravity vector (3) in the base frame [m/s^2]."""
    nj = parent.shape[0]
    rnea_into(parent, kind, idx_v, axis, inertia, gravity, R, p, qd, qdd, use_gravity, tau, np.empty((nj, 6)),
              np.empty((nj, 6)), np.empty((nj, 6)))


@njit(cache=True, inline="always")
def _io(ic, inertia, j, m, cc, a, b):  # type: ignore[no-untyped-def]
    """Entry (a, b) of a body's rotational inertia about its frame origin (parallel axes)."""
    return ic[3 * a + b] + m * ((cc if a == b else 0.0) - inertia[j, 1 + a] * inertia[j, 1 + b])


@njit(cache=True, inline="always")
def _body_inertia(inertia, j):  # type: ignore[no-untyped-def]
    """Body j's mass [kg], centre of mass c [m] and rotational inertia about its frame origin [kg m^2]
    (parallel axes: I_o = I_c + m (|c|^2 1 - c c^T), row by row), from its row of :func:`body_inertias`."""
    m = inertia[j, 0]
    cx, cy, cz = inertia[j, 1], inertia[j, 2], inertia[j, 3]
    ic = inertia[j, 4:13]
    cc = cx * cx + cy * cy + cz * cz
    return (m, cx, cy, cz,
            _io(ic, inertia, j, m, cc, 0, 0), _io(ic, inertia, j, m, cc, 0, 1), _io(ic, inertia, j, m, cc, 0, 2),
            _io(ic, inertia, j, m, cc, 1, 0), _io(ic, inertia, j, m, cc, 1, 1), _io(ic, inertia, j, m, cc, 1, 2),
            _io(ic, inertia, j, m, cc, 2, 0), _io(ic, inertia, j, m, cc, 2, 1), _io(ic, inertia, j, m, cc, 2, 2))


@njit(cache=True, inline="always")
def _backward(nj, parent, kind, idx_v, axis, R, p, F, tau):  # type: ignore[no-untyped-def]
    """The backward pass of the recursive Newton-Euler algorithm (Eq. A.53, Section A.4): each joint's torque
    [Nm] from its body's spatial force F (moment, force in the body frame), leaves first, and the force carried
    to the parent frame: f_p += R f, n_p += R n + p x (R f)."""
    for j in range(nj - 1, 0, -1):
        iv = idx_v[j]
        k = kind[j]
        if k == 2:
            for r in range(3):
                tau[iv + r] = F[j, r]
        elif k == 0:
            tau[iv] = axis[j, 0] * F[j, 0] + axis[j, 1] * F[j, 1] + axis[j, 2] * F[j, 2]
        else:
            tau[iv] = axis[j, 0] * F[j, 3] + axis[j, 1] * F[j, 4] + axis[j, 2] * F[j, 5]
        pj = parent[j]
        if pj > 0:
            # to the parent frame: f_p = R f, n_p = R n + p x (R f)
            rf0 = R[j, 0, 0] * F[j, 3] + R[j, 0, 1] * F[j, 4] + R[j, 0, 2] * F[j, 5]
            rf1 = R[j, 1, 0] * F[j, 3] + R[j, 1, 1] * F[j, 4] + R[j, 1, 2] * F[j, 5]
            rf2 = R[j, 2, 0] * F[j, 3] + R[j, 2, 1] * F[j, 4] + R[j, 2, 2] * F[j, 5]
            rn0 = R[j, 0, 0] * F[j, 0] + R[j, 0, 1] * F[j, 1] + R[j, 0, 2] * F[j, 2]
            rn1 = R[j, 1, 0] * F[j, 0] + R[j, 1, 1] * F[j, 1] + R[j, 1, 2] * F[j, 2]
            rn2 = R[j, 2, 0] * F[j, 0] + R[j, 2, 1] * F[j, 1] + R[j, 2, 2] * F[j, 2]
            px = _cross(p[j, 0], p[j, 1], p[j, 2], rf0, rf1, rf2)
            F[pj, 0] += rn0 + px[0]
            F[pj, 1] += rn1 + px[1]
            F[pj, 2] += rn2 + px[2]
            F[pj, 3] += rf0
            F[pj, 4] += rf1
            F[pj, 5] += rf2


@njit(cache=True)
def rnea_into(parent, kind, idx_v, axis, inertia, gravity, R, p, qd, qdd, use_gravity, tau, V, A,
              F):  # type: ignore[no-untyped-def]
    """:func:`rnea` (Listing A.1, Eq. A.53) without allocating: V, A, F (nj, 6) are scratch arrays for the
    spatial velocities (omega, v), accelerations and forces (n, f) of the bodies, in their own frames."""
    nj = parent.shape[0]
    for j in range(nj):
        for r in range(6):
            V[j, r] = 0.0
            A[j, r] = 0.0
            F[j, r] = 0.0
    if use_gravity:
        A[0, 3], A[0, 4], A[0, 5] = -gravity[0], -gravity[1], -gravity[2]
    for j in range(1, nj):
        pj = parent[j]
        iv = idx_v[j]
        # parent velocity/acceleration transformed into this frame: omega' = R^T omega, v' = R^T (v + omega x p)
        w0, w1, w2 = V[pj, 0], V[pj, 1], V[pj, 2]
        c0, c1, c2 = _cross(w0, w1, w2, p[j, 0], p[j, 1], p[j, 2])
        u0, u1, u2 = V[pj, 3] + c0, V[pj, 4] + c1, V[pj, 5] + c2
        a0, a1, a2 = A[pj, 0], A[pj, 1], A[pj, 2]
        d0, d1, d2 = _cross(a0, a1, a2, p[j, 0], p[j, 1], p[j, 2])
        b0, b1, b2 = A[pj, 3] + d0, A[pj, 4] + d1, A[pj, 5] + d2
        for r in range(3):
            V[j, r] = R[j, 0, r] * w0 + R[j, 1, r] * w1 + R[j, 2, r] * w2
            V[j, 3 + r] = R[j, 0, r] * u0 + R[j, 1, r] * u1 + R[j, 2, r] * u2
            A[j, r] = R[j, 0, r] * a0 + R[j, 1, r] * a1 + R[j, 2, r] * a2
            A[j, 3 + r] = R[j, 0, r] * b0 + R[j, 1, r] * b1 + R[j, 2, r] * b2
        # joint motion S qd, S qdd, and the velocity-product term v x (S qd)
        k = kind[j]
        if k == 2:
            s = (qd[iv], qd[iv + 1], qd[iv + 2], 0.0, 0.0, 0.0)
            sa = (qdd[iv], qdd[iv + 1], qdd[iv + 2], 0.0, 0.0, 0.0)
        elif k == 0:
            s = (axis[j, 0] * qd[iv], axis[j, 1] * qd[iv], axis[j, 2] * qd[iv], 0.0, 0.0, 0.0)
            sa = (axis[j, 0] * qdd[iv], axis[j, 1] * qdd[iv], axis[j, 2] * qdd[iv], 0.0, 0.0, 0.0)
        else:
            s = (0.0, 0.0, 0.0, axis[j, 0] * qd[iv], axis[j, 1] * qd[iv], axis[j, 2] * qd[iv])
            sa = (0.0, 0.0, 0.0, axis[j, 0] * qdd[iv], axis[j, 1] * qdd[iv], axis[j, 2] * qdd[iv])
        # A += S qdd + V_parent' x (S qd), with V_parent' the parent velocity in this frame
        vp0, vp1, vp2 = V[j, 0], V[j, 1], V[j, 2]
        vp3, vp4, vp5 = V[j, 3], V[j, 4], V[j, 5]
        cw = _cross(vp0, vp1, vp2, s[0], s[1], s[2])
        cv1 = _cross(vp0, vp1, vp2, s[3], s[4], s[5])
        cv2 = _cross(vp3, vp4, vp5, s[0], s[1], s[2])
        for r in range(3):
            A[j, r] += sa[r] + cw[r]
            A[j, 3 + r] += sa[3 + r] + cv1[r] + cv2[r]
            V[j, r] += s[r]
            V[j, 3 + r] += s[3 + r]
        # body force f = I A + V x* (I V)  (Eq. A.53)
        m, cx, cy, cz, io00, io01, io02, io10, io11, io12, io20, io21, io22 = _body_inertia(inertia, j)
        w0, w1, w2 = V[j, 0], V[j, 1], V[j, 2]
        v0, v1, v2 = V[j, 3], V[j, 4], V[j, 5]
        al0, al1, al2 = A[j, 0], A[j, 1], A[j, 2]
        ac0, ac1, ac2 = A[j, 3], A[j, 4], A[j, 5]
        # momentum: n_h = Io w + m c x v, f_h = m (v + w x c)
        cxv = _cross(cx, cy, cz, v0, v1, v2)
        wxc = _cross(w0, w1, w2, cx, cy, cz)
        nh0 = io00 * w0 + io01 * w1 + io02 * w2 + m * cxv[0]
        nh1 = io10 * w0 + io11 * w1 + io12 * w2 + m * cxv[1]
        nh2 = io20 * w0 + io21 * w1 + io22 * w2 + m * cxv[2]
        fh0, fh1, fh2 = m * (v0 + wxc[0]), m * (v1 + wxc[1]), m * (v2 + wxc[2])
        # I A = (Io al + m c x ac, m (ac + al x c))
        cxa = _cross(cx, cy, cz, ac0, ac1, ac2)
        alxc = _cross(al0, al1, al2, cx, cy, cz)
        ia0 = io00 * al0 + io01 * al1 + io02 * al2 + m * cxa[0]
        ia1 = io10 * al0 + io11 * al1 + io12 * al2 + m * cxa[1]
        ia2 = io20 * al0 + io21 * al1 + io22 * al2 + m * cxa[2]
        # V x* h = (w x n_h + v x f_h, w x f_h)
        t1 = _cross(w0, w1, w2, nh0, nh1, nh2)
        t2 = _cross(v0, v1, v2, fh0, fh1, fh2)
        t3 = _cross(w0, w1, w2, fh0, fh1, fh2)
        F[j, 0] = ia0 + t1[0] + t2[0]
        F[j, 1] = ia1 + t1[1] + t2[1]
        F[j, 2] = ia2 + t1[2] + t2[2]
        F[j, 3] = m * (ac0 + alxc[0]) + t3[0]
        F[j, 4] = m * (ac1 + alxc[1]) + t3[1]
        F[j, 5] = m * (ac2 + alxc[2]) + t3[2]
    _backward(nj, parent, kind, idx_v, axis, R, p, F, tau)


@njit(cache=True)
def mass_matrix_and_bias(parent, kind, idx_q, idx_v, axis, rot0, pos0, inertia, gravity, q, qd, H,
                         bias):  # type: ignore[no-untyped-def]
    """H(alpha) (nv x nv) by unit-acceleration RNEA passes without velocity and gravity, and
    bias = C(alpha, v) v + tau_G(alpha) by one pass with qdd = 0 (Section A.4, Eq. 4.14)."""
    nj = parent.shape[0]
    nv = qd.shape[0]
    mass_matrix_and_bias_into(parent, kind, idx_q, idx_v, axis, rot0, pos0, inertia, gravity, q, qd, H, bias,
                              np.empty((nj, 3, 3)), np.empty((nj, 3)), np.empty(nv), np.empty(nv), np.empty(nv),
                              np.empty((nj, 6)), np.empty((nj, 6)), np.empty((nj, 6)))


@njit(cache=True)
def mass_matrix_and_bias_into(parent, kind, idx_q, idx_v, axis, rot0, pos0, inertia, gravity, q, qd, H, bias,
                              R, p, zero, e, col, V, A, F):  # type: ignore[no-untyped-def]
    """:func:`mass_matrix_and_bias` without allocating: R (nj, 3, 3), p (nj, 3), zero, e, col (nv,) and
    V, A, F (nj, 6) are scratch arrays."""
    nv = qd.shape[0]
    joint_transforms(parent, kind, idx_q, axis, rot0, pos0, q, R, p)
    for c in range(nv):
        zero[c] = 0.0
        e[c] = 0.0
    rnea_into(parent, kind, idx_v, axis, inertia, gravity, R, p, qd, zero, True, bias, V, A, F)
    for c in range(nv):
        e[c] = 1.0
        unit_acceleration_pass(parent, kind, idx_v, axis, inertia, R, p, e, c, col, A, F)
        for r in range(nv):
            H[r, c] = col[r]
        e[c] = 0.0


@njit(cache=True)
def unit_acceleration_pass(parent, kind, idx_v, axis, inertia, R, p, qdd, c, tau, A,
                           F):  # type: ignore[no-untyped-def]
    """:func:`rnea_into` with qd = 0, no gravity and qdd the unit vector of velocity index ``c`` (column c of
    H, Section A.4) [Nm], without its terms that are exactly zero: every velocity product (V = 0), and the
    accelerations of the bodies outside the subtree of c's joint (0).  What is left is the same arithmetic in
    the same order, so the column has the same bits as :func:`rnea_into`'s (signed zeros aside, which no
    sum with a non-zero term keeps)."""
    nj = parent.shape[0]
    jc = 1
    for j in range(1, nj):
        if idx_v[j] <= c < idx_v[j] + (3 if kind[j] == 2 else 1):
            jc = j
    for j in range(nj):
        for r in range(6):
            A[j, r] = 0.0
            F[j, r] = 0.0
    for j in range(jc, nj):
        # only the subtree of jc moves (joints are numbered parents first)
        b = j
        while b > jc:
            b = parent[b]
        if b != jc:
            continue
        pj = parent[j]
        iv = idx_v[j]
        a0, a1, a2 = A[pj, 0], A[pj, 1], A[pj, 2]
        d0, d1, d2 = _cross(a0, a1, a2, p[j, 0], p[j, 1], p[j, 2])
        b0, b1, b2 = A[pj, 3] + d0, A[pj, 4] + d1, A[pj, 5] + d2
        for r in range(3):
            A[j, r] = R[j, 0, r] * a0 + R[j, 1, r] * a1 + R[j, 2, r] * a2
            A[j, 3 + r] = R[j, 0, r] * b0 + R[j, 1, r] * b1 + R[j, 2, r] * b2
        k = kind[j]
        if k == 2:
            sa = (qdd[iv], qdd[iv + 1], qdd[iv + 2], 0.0, 0.0, 0.0)
        elif k == 0:
            sa = (axis[j, 0] * qdd[iv], axis[j, 1] * qdd[iv], axis[j, 2] * qdd[iv], 0.0, 0.0, 0.0)
        else:
            sa = (0.0, 0.0, 0.0, axis[j, 0] * qdd[iv], axis[j, 1] * qdd[iv], axis[j, 2] * qdd[iv])
        for r in range(6):
            A[j, r] += sa[r]
        m, cx, cy, cz, io00, io01, io02, io10, io11, io12, io20, io21, io22 = _body_inertia(inertia, j)
        al0, al1, al2 = A[j, 0], A[j, 1], A[j, 2]
        ac0, ac1, ac2 = A[j, 3], A[j, 4], A[j, 5]
        # f = I A (Eq. A.53 with V = 0): (Io al + m c x ac, m (ac + al x c))
        cxa = _cross(cx, cy, cz, ac0, ac1, ac2)
        alxc = _cross(al0, al1, al2, cx, cy, cz)
        F[j, 0] = io00 * al0 + io01 * al1 + io02 * al2 + m * cxa[0]
        F[j, 1] = io10 * al0 + io11 * al1 + io12 * al2 + m * cxa[1]
        F[j, 2] = io20 * al0 + io21 * al1 + io22 * al2 + m * cxa[2]
        F[j, 3] = m * (ac0 + alxc[0])
        F[j, 4] = m * (ac1 + alxc[1])
        F[j, 5] = m * (ac2 + alxc[2])
    _backward(nj, parent, kind, idx_v, axis, R, p, F, tau)
