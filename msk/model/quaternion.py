"""Quaternion algebra of thesis Appendix A.2, in both component orders.

Order conventions — the one place where they are written down
--------------------------------------------------------------
The thesis writes a unit quaternion as ``Q = (eta, eps)`` = ``(w, x, y, z)``:
real part first (Eq. A.14).  Pinocchio (and therefore msk's configuration
vector ``alpha``, the session and run logs' ``q.<joint>.x/.y/.z/.w`` columns'
*storage* order inside ``alpha``) keeps a spherical joint's quaternion as
``(x, y, z, w)``: real part last.

* :func:`to_thesis` maps Pinocchio's ``(x, y, z, w)`` to the thesis' ``(eta, eps1, eps2, eps3)``;
  :func:`to_pinocchio` maps back.
* Every other function in this module takes and returns the **thesis order**
  ``(eta, eps)`` so that the formulas read exactly as in the thesis.
* Products are Hamilton products (Eq. A.15-A.17, A.20), the convention of
  Pinocchio and Eigen.  Angular velocities ``omega_prime`` are expressed in the
  moving (child) frame, as the thesis (Section 4.1.2) and Pinocchio's
  spherical-joint tangent vector both do.
* Unique representatives lie on the hemisphere ``eta >= 0`` (Section 5.2),
  :func:`hemisphere`.
* Batch operations (log map, angles, means, interpolation) use
  :class:`scipy.spatial.transform.Rotation`, whose quaternion order is scalar-last ``(x, y, z, w)``
  like Pinocchio's.  :func:`rotations` and :func:`from_rotations` are the only crossings between the
  thesis order and scipy's: callers convert there, explicitly, and nowhere else.

A note on Eq. 5.19: with Hamilton products, the thesis' literal
``eta eps_ref - eta_ref eps - S(eps_ref) eps`` is the vector part of
``Q_ref o Q~``, i.e. the rotation error expressed in the *fixed* frame.  The
Lyapunov argument of Eq. 5.20-5.22 with the moving-frame velocity of Eq. A.37
needs the same error expressed in the *moving* frame, the vector part of
``Q~ o Q_ref`` = ``eta eps_ref - eta_ref eps + S(eps_ref) eps``
(:func:`error_moving`).  The two differ by the rotation ``R(Q)`` only, so their
norms — the figures of Tables B.5-B.9 — are identical.  msk's controllers use
the moving-frame form (it is consistent with ``v``); run logs record the
literal fixed-frame form of docs/contracts.md (:func:`error_fixed`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

Array = NDArray[np.float64]


def to_thesis(q_xyzw: ArrayLike) -> Array:
    """Pinocchio order (x, y, z, w) -> thesis order (eta, eps1, eps2, eps3)."""
    q = np.asarray(q_xyzw, dtype=float)
    return np.concatenate([q[..., 3:4], q[..., 0:3]], axis=-1)


def to_pinocchio(q_wxyz: ArrayLike) -> Array:
    """Thesis order (eta, eps1, eps2, eps3) -> Pinocchio order (x, y, z, w)."""
    q = np.asarray(q_wxyz, dtype=float)
    return np.concatenate([q[..., 1:4], q[..., 0:1]], axis=-1)


def rotations(q_wxyz: ArrayLike) -> Rotation:
    """scipy ``Rotation`` of quaternions (..., 4) in thesis order (normalised by scipy; none may be zero)."""
    return Rotation.from_quat(to_pinocchio(q_wxyz))


def from_rotations(r: Rotation) -> Array:
    """Thesis-order quaternions (eta, eps) of a scipy ``Rotation``, on the hemisphere eta >= 0 (Section 5.2)."""
    return hemisphere(to_thesis(r.as_quat()))


def skew(x: ArrayLike) -> Array:
    """Skew-symmetric matrix S(x) with S(x) v = x x v (Eq. A.22)."""
    x = np.asarray(x, dtype=float)
    return np.array([[0.0, -x[2], x[1]], [x[2], 0.0, -x[0]], [-x[1], x[0], 0.0]])


def product(q1: ArrayLike, q2: ArrayLike) -> Array:
    """Hamilton product Q1 o Q2 (Eq. A.20), thesis order."""
    w1, x1, y1, z1 = np.asarray(q1, dtype=float)
    w2, x2, y2, z2 = np.asarray(q2, dtype=float)
    # eta1 eta2 - e1.e2, eta1 e2 + eta2 e1 + e1 x e2 (written out: np.cross is slow on 3-vectors)
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                     w1 * x2 + w2 * x1 + y1 * z2 - z1 * y2,
                     w1 * y2 + w2 * y1 + z1 * x2 - x1 * z2,
                     w1 * z2 + w2 * z1 + x1 * y2 - y1 * x2])


def left_matrix(q: ArrayLike) -> Array:
    """4x4 matrix of Eq. A.20: Q1 o Q2 = left_matrix(Q1) @ Q2."""
    eta, e = float(np.asarray(q)[0]), np.asarray(q, dtype=float)[1:]
    m = np.empty((4, 4))
    m[0, 0] = eta
    m[0, 1:] = -e
    m[1:, 0] = e
    m[1:, 1:] = eta * np.eye(3) + skew(e)
    return m


def right_matrix(q: ArrayLike) -> Array:
    """4x4 matrix of Eq. A.21: Q2 o Q1 = right_matrix(Q1) @ Q2."""
    eta, e = float(np.asarray(q)[0]), np.asarray(q, dtype=float)[1:]
    m = np.empty((4, 4))
    m[0, 0] = eta
    m[0, 1:] = -e
    m[1:, 0] = e
    m[1:, 1:] = eta * np.eye(3) - skew(e)
    return m


def conjugate(q: ArrayLike) -> Array:
    """Conjugate Q~ = (eta, -eps) (Eq. A.18); the inverse of a unit quaternion."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([q[..., 0:1], -q[..., 1:4]], axis=-1)


def normalize(q: ArrayLike) -> Array:
    """Project onto the unit sphere, as after an integration step (Eq. A.44)."""
    q = np.asarray(q, dtype=float)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    return q / n


def hemisphere(q: ArrayLike) -> Array:
    """Unique representative with eta >= 0 (Section 5.2), thesis order; works on (..., 4) arrays."""
    q = np.asarray(q, dtype=float)
    sign = np.where(q[..., 0:1] < 0.0, -1.0, 1.0)
    return q * sign


def rotation_matrix(q: ArrayLike) -> Array:
    """Rotation matrix R(Q) of a unit quaternion (Eq. A.23-A.25; a proper rotation, Hamilton convention)."""
    w, x, y, z = np.asarray(q, dtype=float)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def from_axis_angle(axis: ArrayLike, angle: float) -> Array:
    """Unit quaternion of a rotation by ``angle`` [rad] about ``axis`` (normalised), thesis order."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    return np.concatenate([[np.cos(angle / 2.0)], np.sin(angle / 2.0) * a])


def G(q: ArrayLike) -> Array:
    """3x4 matrix G(Q) of Eq. A.38: omega = 2 G(Q) dQ/dt (fixed-frame angular velocity, Eq. A.40)."""
    eta, e1, e2, e3 = np.asarray(q, dtype=float)
    return np.array([[-e1, eta, -e3, e2], [-e2, e3, eta, -e1], [-e3, -e2, e1, eta]])


def U(q: ArrayLike) -> Array:
    """3x4 matrix U(Q) of Eq. A.39: omega' = 2 U(Q) dQ/dt (moving-frame angular velocity, Eq. A.42)."""
    eta, e1, e2, e3 = np.asarray(q, dtype=float)
    return np.array([[-e1, eta, e3, -e2], [-e2, -e3, eta, e1], [-e3, e2, -e1, eta]])


def derivative(q: ArrayLike, omega_prime: ArrayLike) -> Array:
    """dQ/dt = 1/2 U(Q)^T omega' (Eq. A.43); ``omega_prime`` [rad/s] in the moving frame."""
    return 0.5 * U(q).T @ np.asarray(omega_prime, dtype=float)


def integrate(q: ArrayLike, omega_prime: ArrayLike, dt: float) -> Array:
    """One explicit step of Eq. A.43 followed by the normalisation of Eq. A.44; ``dt`` [s]."""
    q = np.asarray(q, dtype=float)
    return normalize(q + derivative(q, omega_prime) * dt)


def error_fixed(q: ArrayLike, q_ref: ArrayLike) -> Array:
    """Eq. 5.19 literally: eta eps_ref - eta_ref eps - S(eps_ref) eps, the vector part of Q_ref o Q~.

    With Hamilton products this is the rotation error expressed in the fixed (parent) frame.
    Zero if and only if Q and Q_ref are the same rotation (up to sign, see :func:`hemisphere`).
    """
    w, x, y, z = np.asarray(q, dtype=float)
    wr, xr, yr, zr = np.asarray(q_ref, dtype=float)
    # w eps_ref - w_ref eps - eps_ref x eps, written out (np.cross is slow on 3-vectors)
    return np.array([w * xr - wr * x - (yr * z - zr * y),
                     w * yr - wr * y - (zr * x - xr * z),
                     w * zr - wr * z - (xr * y - yr * x)])


def error_moving(q: ArrayLike, q_ref: ArrayLike) -> Array:
    """Eq. 5.19 in the moving frame: eta eps_ref - eta_ref eps + S(eps_ref) eps = vec(Q~ o Q_ref).

    Consistent with moving-frame velocities (Eq. A.37, 5.20-5.22): for a small rotation it is
    half of Pinocchio's ``difference(q, q_ref)``.  Equal in norm to :func:`error_fixed`.
    """
    w, x, y, z = np.asarray(q, dtype=float)
    wr, xr, yr, zr = np.asarray(q_ref, dtype=float)
    return np.array([w * xr - wr * x + (yr * z - zr * y),
                     w * yr - wr * y + (zr * x - xr * z),
                     w * zr - wr * z + (xr * y - yr * x)])


def geodesic_angle(q: ArrayLike, q_ref: ArrayLike) -> float:
    """Angle [rad] of the rotation between Q and Q_ref: 2 atan2(|eps|, |eta|) of Q~ o Q_ref, in [0, pi]."""
    d = product(conjugate(q), q_ref)
    return float(2.0 * np.arctan2(np.linalg.norm(d[1:]), abs(d[0])))
