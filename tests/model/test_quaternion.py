"""Quaternion algebra of Appendix A.2 (msk.model.quaternion), thesis order (eta, eps) unless stated.

References used instead of the module's own formulas: Pinocchio's Quaternion (Hamilton products,
toRotationMatrix, log3/exp3, integrate/difference of a spherical joint) and rotation matrices
differentiated numerically.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from msk.model import quaternion as quat

RNG = np.random.default_rng(7)
QUATS = [q / np.linalg.norm(q) for q in RNG.normal(size=(20, 4))]
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
#: One spherical joint: Pinocchio's integrate/difference on the unit quaternions (order x, y, z, w).
_SPHERE = pin.Model()
_SPHERE.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")


def pin_quat(q: np.ndarray) -> pin.Quaternion:
    """Thesis-order array -> Pinocchio Quaternion (its constructor takes w, x, y, z)."""
    return pin.Quaternion(float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def from_pin(q: pin.Quaternion) -> np.ndarray:
    return np.array([q.w, q.x, q.y, q.z])


def vee(s: np.ndarray) -> np.ndarray:
    return np.array([s[2, 1], s[0, 2], s[1, 0]])


def same_rotation(a: np.ndarray, b: np.ndarray, tol: float = 1e-12) -> bool:
    return bool(min(np.abs(a - b).max(), np.abs(a + b).max()) < tol)


def test_order_conversion_round_trip_and_pinocchio_coeffs():
    for q in QUATS:
        xyzw = quat.to_pinocchio(q)
        np.testing.assert_array_equal(xyzw, pin_quat(q).coeffs())  # Pinocchio stores (x, y, z, w)
        np.testing.assert_array_equal(quat.to_thesis(xyzw), q)
    batch = np.array(QUATS)
    np.testing.assert_array_equal(quat.to_thesis(quat.to_pinocchio(batch)), batch)


def test_skew_is_the_cross_product():
    a, b = RNG.normal(size=(2, 3))
    np.testing.assert_allclose(quat.skew(a) @ b, np.cross(a, b), atol=1e-15)
    np.testing.assert_allclose(quat.skew(a), -quat.skew(a).T)


def test_product_is_hamilton_and_associative():
    for q1, q2, q3 in zip(QUATS[0::3], QUATS[1::3], QUATS[2::3], strict=False):
        np.testing.assert_allclose(quat.product(q1, q2), from_pin(pin_quat(q1) * pin_quat(q2)), atol=1e-14)
        np.testing.assert_allclose(quat.product(quat.product(q1, q2), q3),
                                   quat.product(q1, quat.product(q2, q3)), atol=1e-14)
        # composition of rotations
        np.testing.assert_allclose(quat.rotation_matrix(quat.product(q1, q2)),
                                   quat.rotation_matrix(q1) @ quat.rotation_matrix(q2), atol=1e-14)
    i, j, k = np.eye(4)[1:]
    np.testing.assert_allclose(quat.product(i, j), k)      # Eq. A.16-A.17: ij = k, ji = -k
    np.testing.assert_allclose(quat.product(j, i), -k)
    np.testing.assert_allclose(quat.product(i, i), -IDENTITY)


def test_conjugate_is_the_inverse_of_a_unit_quaternion():
    for q in QUATS:
        np.testing.assert_allclose(quat.product(q, quat.conjugate(q)), IDENTITY, atol=1e-15)
        np.testing.assert_allclose(quat.product(quat.conjugate(q), q), IDENTITY, atol=1e-15)
        np.testing.assert_allclose(quat.rotation_matrix(quat.conjugate(q)), quat.rotation_matrix(q).T,
                                   atol=1e-15)


def test_left_and_right_matrices_eq_a20_a21():
    for q1, q2 in zip(QUATS[0::2], QUATS[1::2], strict=True):
        np.testing.assert_allclose(quat.left_matrix(q1) @ q2, quat.product(q1, q2), atol=1e-15)
        np.testing.assert_allclose(quat.right_matrix(q1) @ q2, quat.product(q2, q1), atol=1e-15)
        # for a unit quaternion both matrices are orthogonal, their transposes belong to the conjugate
        np.testing.assert_allclose(quat.left_matrix(q1).T, quat.left_matrix(quat.conjugate(q1)), atol=1e-15)
        np.testing.assert_allclose(quat.left_matrix(q1).T @ quat.left_matrix(q1), np.eye(4), atol=1e-14)
        np.testing.assert_allclose(quat.right_matrix(q1).T @ quat.right_matrix(q1), np.eye(4), atol=1e-14)


def test_rotation_matrix_matches_pinocchio():
    for q in QUATS:
        r = quat.rotation_matrix(q)
        np.testing.assert_allclose(r, pin_quat(q).toRotationMatrix(), atol=1e-14)
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-14)
        assert np.linalg.det(r) == pytest.approx(1.0)
        np.testing.assert_allclose(quat.rotation_matrix(-q), r)  # q and -q: the same rotation
        # Eq. A.23: rotating a vector is Q o (0, x) o Q~
        x = RNG.normal(size=3)
        rotated = quat.product(quat.product(q, np.concatenate([[0.0], x])), quat.conjugate(q))
        np.testing.assert_allclose(rotated, np.concatenate([[0.0], r @ x]), atol=1e-14)


def test_from_axis_angle_matches_exp3():
    axis = np.array([1.0, -2.0, 0.5])
    for angle in (0.0, 0.3, 2.0, np.pi):
        q = quat.from_axis_angle(axis, angle)
        np.testing.assert_allclose(quat.rotation_matrix(q), pin.exp3(axis / np.linalg.norm(axis) * angle),
                                   atol=1e-14)


def _curve(t: float) -> np.ndarray:
    """A smooth, non-trivial rotation Q(t) (neither constant axis nor constant rate)."""
    q = np.array([np.cos(1.3 * t), 0.4 + np.sin(0.7 * t), -0.3 * t ** 2, 0.2 + 0.5 * np.sin(2.1 * t)])
    return q / np.linalg.norm(q)


@pytest.mark.parametrize("t", [0.0, 0.4, 1.7])
def test_U_and_G_map_dQ_dt_to_moving_and_fixed_angular_velocity(t):
    """Eq. A.40-A.43 against angular velocities read off R(t): R^T dR/dt = S(omega'), dR/dt R^T = S(omega)."""
    h = 1e-6
    q = _curve(t)
    dq = (_curve(t + h) - _curve(t - h)) / (2 * h)
    r = pin_quat(q).toRotationMatrix()
    dr = (pin_quat(_curve(t + h)).toRotationMatrix() - pin_quat(_curve(t - h)).toRotationMatrix()) / (2 * h)
    omega_moving = vee(r.T @ dr)
    omega_fixed = vee(dr @ r.T)
    np.testing.assert_allclose(2 * quat.U(q) @ dq, omega_moving, atol=1e-8)   # Eq. A.42
    np.testing.assert_allclose(2 * quat.G(q) @ dq, omega_fixed, atol=1e-8)    # Eq. A.40
    np.testing.assert_allclose(quat.derivative(q, omega_moving), dq, atol=1e-8)  # Eq. A.43
    np.testing.assert_allclose(0.5 * quat.G(q).T @ omega_fixed, dq, atol=1e-8)  # Eq. A.41
    np.testing.assert_allclose(omega_fixed, r @ omega_moving, atol=1e-8)


def test_U_and_G_are_orthonormal_and_annihilate_Q():
    """U U^T = I (used for A^-1 = A^T, Eq. 4.17); U Q = G Q = 0 (dQ/dt is tangent to the unit sphere)."""
    for q in QUATS:
        for m in (quat.U(q), quat.G(q)):
            np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-14)
            np.testing.assert_allclose(m @ q, 0.0, atol=1e-15)
            # with Q they complete an orthonormal basis of R^4
            np.testing.assert_allclose(m.T @ m + np.outer(q, q), np.eye(4), atol=1e-14)


def test_integrate_keeps_unit_norm_and_follows_pinocchio():
    """Eq. A.43 + A.44: one explicit step agrees with the exact exponential map to O(dt^2)."""
    q = QUATS[0]
    w = np.array([0.8, -1.5, 2.0])
    for _ in range(2000):
        q = quat.integrate(q, w, 1e-3)
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-14)
    for dt, tol in ((1e-2, 2e-4), (1e-3, 2e-6)):
        q0 = QUATS[1]
        exact = pin.integrate(_SPHERE, quat.to_pinocchio(q0), w * dt)
        step = quat.to_pinocchio(quat.integrate(q0, w, dt))
        assert np.abs(step - exact).max() < tol


def test_normalize_and_hemisphere():
    q = np.array([-2.0, 1.0, 0.5, -0.3])
    n = quat.normalize(q)
    assert np.linalg.norm(n) == pytest.approx(1.0)
    h = quat.hemisphere(n)
    assert h[0] >= 0.0
    np.testing.assert_allclose(h, -n)
    np.testing.assert_allclose(quat.hemisphere(h), h)
    batch = quat.normalize(np.array(QUATS) * RNG.uniform(0.5, 2.0, size=(len(QUATS), 1)))
    np.testing.assert_allclose(np.linalg.norm(batch, axis=1), 1.0)
    hb = quat.hemisphere(batch)
    assert (hb[:, 0] >= 0).all()
    for a, b in zip(hb, batch, strict=True):
        assert same_rotation(a, b)


def test_error_eq_5_19_is_zero_iff_same_rotation():
    for q in QUATS:
        for err in (quat.error_fixed, quat.error_moving):
            np.testing.assert_allclose(err(q, q), 0.0, atol=1e-15)
            np.testing.assert_allclose(err(q, -q), 0.0, atol=1e-15)  # the double cover: still zero
    for q, r in zip(QUATS[0::2], QUATS[1::2], strict=True):
        angle = quat.geodesic_angle(q, r)
        assert angle > 1e-3
        for err in (quat.error_fixed, quat.error_moving):
            # |vec(dQ)| = sin(angle / 2): zero only at zero rotation
            assert np.linalg.norm(err(q, r)) == pytest.approx(np.sin(angle / 2), rel=1e-12)
    # a tiny rotation gives a tiny but non-zero error
    q = QUATS[3]
    r = quat.product(q, quat.from_axis_angle([0.0, 0.0, 1.0], 1e-6))
    assert 0.0 < np.linalg.norm(quat.error_fixed(q, r)) < 1e-6


def test_error_fixed_is_the_literal_eq_5_19_and_error_moving_its_moving_frame_form():
    for q, r in zip(QUATS[0::2], QUATS[1::2], strict=True):
        eta, eps, eta_r, eps_r = q[0], q[1:], r[0], r[1:]
        literal = eta * eps_r - eta_r * eps - quat.skew(eps_r) @ eps
        np.testing.assert_allclose(quat.error_fixed(q, r), literal, atol=1e-15)
        # Eq. 5.18: dQ = Q_ref o Q^-1
        np.testing.assert_allclose(quat.error_fixed(q, r), quat.product(r, quat.conjugate(q))[1:], atol=1e-15)
        np.testing.assert_allclose(quat.error_moving(q, r), quat.product(quat.conjugate(q), r)[1:],
                                   atol=1e-15)
        # the two forms differ by the rotation R(Q) only
        np.testing.assert_allclose(quat.error_fixed(q, r), quat.rotation_matrix(q) @ quat.error_moving(q, r),
                                   atol=1e-15)


def test_error_matches_pinocchio_difference_for_small_rotations():
    """Moving form ~ difference(q, q_ref) / 2 (moving frame); fixed form ~ R(Q) difference / 2."""
    for q in QUATS:
        d = RNG.normal(size=3) * 1e-4
        q_ref = quat.to_thesis(pin.integrate(_SPHERE, quat.to_pinocchio(q), d))
        diff = np.array(pin.difference(_SPHERE, quat.to_pinocchio(q), quat.to_pinocchio(q_ref)))
        np.testing.assert_allclose(diff, d, atol=1e-15)
        np.testing.assert_allclose(quat.error_moving(q, q_ref), diff / 2, atol=1e-12)
        np.testing.assert_allclose(quat.error_fixed(q, q_ref), quat.rotation_matrix(q) @ diff / 2, atol=1e-12)


def test_moving_error_drives_a_p_controller_to_the_reference():
    """Eq. 5.21-5.22: omega' = P dq with the moving-frame error converges (V decreases monotonically)."""
    q = quat.from_axis_angle([1.0, 1.0, 0.0], 1.2)
    q_ref = quat.from_axis_angle([0.0, 0.3, 1.0], -0.7)
    angle = quat.geodesic_angle(q, q_ref)
    for _ in range(3000):
        q = quat.hemisphere(quat.integrate(q, 10.0 * quat.error_moving(q, quat.hemisphere(q_ref)), 1e-3))
        new = quat.geodesic_angle(q, q_ref)
        assert new <= angle + 1e-12
        angle = new
    assert angle < 1e-5


def test_geodesic_angle():
    axis = np.array([0.2, -1.0, 0.4])
    for angle in (0.0, 0.1, 1.0, 3.0, np.pi):
        q0 = QUATS[5]
        q1 = quat.product(q0, quat.from_axis_angle(axis, angle))
        assert quat.geodesic_angle(q0, q1) == pytest.approx(angle, abs=1e-7)
        assert quat.geodesic_angle(q1, q0) == pytest.approx(angle, abs=1e-7)
        assert quat.geodesic_angle(q0, -q1) == pytest.approx(angle, abs=1e-7)  # sign-invariant
    # angle > pi the short way round
    q = quat.from_axis_angle(axis, 1.5 * np.pi)
    assert quat.geodesic_angle(IDENTITY, q) == pytest.approx(0.5 * np.pi)
    # against the rotation matrix: cos(angle) = (trace(R0^T R1) - 1) / 2
    for q0, q1 in zip(QUATS[0::2], QUATS[1::2], strict=True):
        r = quat.rotation_matrix(q0).T @ quat.rotation_matrix(q1)
        expected = np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))
        assert quat.geodesic_angle(q0, q1) == pytest.approx(expected, abs=1e-7)


def test_scipy_crossing_keeps_the_order_explicit():
    """rotations/from_rotations: thesis (w, x, y, z) in, scipy's scalar-last order inside, hemisphere out."""
    rng = np.random.default_rng(31)
    q = quat.hemisphere(quat.normalize(rng.standard_normal((40, 4))))
    r = quat.rotations(q)
    assert np.allclose(r.as_quat(), quat.to_pinocchio(q), atol=1e-15)
    assert np.allclose(quat.from_rotations(r), q, atol=1e-14)
    assert np.allclose(quat.from_rotations(quat.rotations(-q)), q, atol=1e-14)
    for k in range(5):  # the same rotation matrix as Eq. A.23 (written out in rotation_matrix)
        assert np.allclose(r[k].as_matrix(), quat.rotation_matrix(q[k]), atol=1e-14)
