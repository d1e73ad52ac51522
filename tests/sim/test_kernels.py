"""The simulator's force and friction kernels (msk.sim.kernels: Eq. 4.28-4.30, 4.52, A.57, A.61, the joint
limits and the hand) called with hand-made arrays.  The expected torques come from an independent route:
the model's own laws (msk.model.friction, msk.model.spring, tested by hand values) for the friction and
the springs, scipy's Rotation for the spherical joint's cone, twist and hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from law_fixtures import rotation_error
from scipy.spatial.transform import Rotation

from msk.model.friction import JointFriction
from msk.sim import kernels as kn

JF = JointFriction(viscous=0.02, epsilon=1e-3, static=0.05, coulomb=0.04, stribeck_velocity=0.05,
                   stribeck_exponent=1.5)


def jf_array(f: JointFriction) -> np.ndarray:
    return np.array([f.viscous, f.epsilon, f.static, f.coulomb, f.stribeck_velocity, f.stribeck_exponent])


@pytest.mark.parametrize("v", [0.3, -0.3, 0.03, -0.07, 5e-4, -2e-4])
def test_stribeck_kernel_is_eq_a61(v):
    tau, g = kn._stribeck(v, *jf_array(JF))
    assert tau == pytest.approx(float(JF.torque(v)), rel=1e-12)
    assert g == pytest.approx(float(JF.torque(v)) / v, rel=1e-12)
    # Eq. A.61 at v = v_s by hand: f_c + (f_s - f_c) / e + f_v v_s
    assert kn._stribeck(0.05, *jf_array(JF))[0] == pytest.approx(0.04 + 0.01 / math.e + 0.02 * 0.05, rel=1e-12)


def _mp(m):
    mp = np.zeros((m, kn.N_MP))
    mp[:, kn.MP_RS] = 0.006
    mp[:, kn.MP_K0] = [5000.0, 3000.0, 4000.0, 2000.0][:m]
    mp[:, kn.MP_B] = [0.0, 40.0, 0.0, 10.0][:m]
    mp[:, kn.MP_L0] = 0.30
    mp[:, kn.MP_MUC] = [0.0, 0.3, 0.2, 0.25][:m]
    return mp


def _call(mp, theta, l, L, v, q, kind, idx_q, idx_v, jf, lim_lo, lim_hi, lim_axis, lim_k, lim_c,
          hand_on=False, hand_q=None, hand_v=None, hand_k=0.0, hand_c=0.0, tau_ext=None, teps=1e-3):
    m, nv = L.shape
    out = dict(f_drive=np.zeros(m), f_load=np.zeros(m), tau=np.zeros(nv), damp=np.zeros((nv, nv)))
    kn.plant_forces(mp, theta, l, L, v, q, kind, idx_q, idx_v, jf, teps, lim_lo, lim_hi, lim_axis, lim_k, lim_c,
                    hand_on, np.zeros(q.shape[0]) if hand_q is None else hand_q,
                    np.zeros(nv) if hand_v is None else hand_v, hand_k, hand_c,
                    np.zeros(nv) if tau_ext is None else tau_ext, out["f_drive"], out["f_load"], out["tau"],
                    out["damp"])
    return out


def test_muscle_forces_routing_friction_and_joint_torques_two_hinges():
    """Two hinges, four muscles: a slack one, the three regimes of the routing friction (sliding towards
    the motor, away from it, inside the linear zone)."""
    mp = _mp(4)
    v = np.array([0.4, -0.2])
    L = np.array([[0.02, 0.01], [-0.01, 0.004], [0.03, -0.02], [-1e-3, -5e-4]])
    s = -L @ v                           # sliding velocity towards the motor [m/s]
    assert s[1] > 1e-3 and s[2] < -1e-3 and abs(s[3]) < 1e-3
    theta = np.array([1.0, 2.0, 3.0, 4.0])
    l = np.array([0.29, 0.31, 0.295, 0.29])
    dx = 0.006 * theta + l - 0.30        # Eq. 4.30
    assert np.all(dx[1:] > 0)
    theta[0] = -5.0                      # muscle 0 slack
    dx[0] = 0.006 * theta[0] + l[0] - 0.30
    q = np.array([0.1, -0.2])
    kind, idx_q, idx_v = np.array([-1, 0, 0]), np.array([0, 0, 1]), np.array([0, 0, 1])
    lim_lo, lim_hi = np.array([-np.inf, -1.0, -1.0]), np.array([np.inf, 1.0, 1.0])
    out = _call(mp, theta, l, L, v, q, kind, idx_q, idx_v, jf_array(JF), lim_lo, lim_hi, np.zeros((3, 5)),
                500.0, 2.0, tau_ext=np.array([0.3, -0.1]))
    fd = np.array([0.0, 3000.0 / 40.0 * math.expm1(40.0 * dx[1]), 4000.0 * dx[2],
                   2000.0 / 10.0 * math.expm1(10 * dx[3])])
    np.testing.assert_allclose(out["f_drive"], fd, rtol=1e-12)
    # f_load = f_drive (1 - mu sat(s / eps)) (Section 6.1.4, Eq. A.57)
    fl = np.array([0.0, fd[1] * (1 - 0.3), fd[2] * (1 + 0.2), fd[3] * (1 - 0.25 * s[3] / 1e-3)])
    np.testing.assert_allclose(out["f_load"], fl, rtol=1e-12)
    # tau = tau_ext - L^T f_load - tau_F(v) (Eq. 4.52, A.61); no limit active
    want = np.array([0.3, -0.1]) - L.T @ fl - JF.torque(v)
    np.testing.assert_allclose(out["tau"], want, rtol=1e-12)
    # damping: the secant conductances |friction force / s| L L^T and tau_F(v)/v
    gs = np.array([0.0, fd[1] * 0.3 / abs(s[1]), fd[2] * 0.2 / abs(s[2]), fd[3] * 0.25 / 1e-3])
    D = sum(gs[i] * np.outer(L[i], L[i]) for i in range(4)) + np.diag(JF.torque(v) / v)
    np.testing.assert_allclose(out["damp"], D, rtol=1e-12)


def test_hinge_limits_and_hand():
    mp = _mp(1)
    theta, l, L = np.array([0.0]), np.array([0.2]), np.zeros((1, 3))          # slack, no muscle force
    v = np.array([0.1, -0.3, 0.2])
    q = np.array([1.3, -1.2, 0.5])
    kind, idx_q, idx_v = np.array([-1, 0, 0, 0]), np.array([0, 0, 1, 2]), np.array([0, 0, 1, 2])
    lim_lo, lim_hi = np.array([-np.inf, -1.0, -1.0, -1.0]), np.array([np.inf, 1.0, 1.0, 1.0])
    hq, hv = np.array([0.4, -0.1, 0.7]), np.array([0.05, 0.0, -0.1])
    none = np.zeros(6)
    out = _call(mp, theta, l, L, v, q, kind, idx_q, idx_v, none, lim_lo, lim_hi, np.zeros((4, 5)), 500.0, 2.0,
                hand_on=True, hand_q=hq, hand_v=hv, hand_k=30.0, hand_c=1.5)
    # joint 0 above its upper limit by 0.3 rad, joint 1 below its lower by 0.2 rad, joint 2 inside
    lim = np.array([-500.0 * 0.3, 500.0 * 0.2, 0.0])
    hand = 30.0 * (hq - q) + 1.5 * (hv - v)
    np.testing.assert_allclose(out["tau"], lim + hand, rtol=1e-12)
    np.testing.assert_allclose(out["damp"], np.diag([2.0 + 1.5, 2.0 + 1.5, 1.5]), rtol=1e-12)
    # joint friction present: on every velocity component
    out = _call(mp, theta, l, L, v, q, kind, idx_q, idx_v, jf_array(JF), lim_lo, lim_hi, np.zeros((4, 5)), 0.0,
                2.0)
    np.testing.assert_allclose(out["tau"], -JF.torque(v), rtol=1e-12)
    for f in (JointFriction(viscous=0.02), JointFriction(static=0.05, epsilon=1e-3, coulomb=0.0),
              JointFriction(coulomb=0.04, epsilon=1e-3)):
        out = _call(mp, theta, l, L, v, q, kind, idx_q, idx_v, jf_array(f), lim_lo, lim_hi, np.zeros((4, 5)),
                    0.0, 2.0)
        np.testing.assert_allclose(out["tau"], -f.torque(v), rtol=1e-12)


def _ball(q_xyzw, v, axis, cone, twist, hand_q=None, hand_k=0.0, hand_c=0.0, hand_v=None):
    mp = _mp(1)
    kind, idx_q, idx_v = np.array([-1, 2]), np.array([0, 0]), np.array([0, 0])
    lim_axis = np.zeros((2, 5))
    lim_axis[1, :3], lim_axis[1, 3:] = axis, twist
    return _call(mp, np.array([0.0]), np.array([0.2]), np.zeros((1, 3)), v, np.asarray(q_xyzw), kind, idx_q, idx_v,
                 np.zeros(6), np.array([-np.inf, -np.inf]), np.array([np.inf, cone]), lim_axis, 400.0, 3.0,
                 hand_on=hand_q is not None, hand_q=hand_q, hand_v=hand_v, hand_k=hand_k, hand_c=hand_c)


def test_ball_cone_limit():
    axis = np.array([0.3, -0.2, 0.9])
    axis /= np.linalg.norm(axis)
    rot = Rotation.from_rotvec([0.5, 0.3, -0.2])
    tilt = math.acos(axis @ rot.as_matrix() @ axis)             # angle between a and R a
    assert tilt > 0.4
    out = _ball(rot.as_quat(), np.zeros(3), axis, 0.4, [-3.0, 3.0])
    # restoring torque k (tilt - cone) about d x a (parent frame), expressed in the moving frame
    R = rot.as_matrix()
    d = R @ axis
    n = np.cross(d, axis)
    want = 400.0 * (tilt - 0.4) * R.T @ (n / np.linalg.norm(n))
    np.testing.assert_allclose(out["tau"], want, rtol=1e-9)
    assert np.min(np.abs(want)) > 1.0
    np.testing.assert_allclose(out["damp"], 3.0 * np.eye(3))
    # inside the cone: nothing
    out = _ball(Rotation.from_rotvec([0.2, 0.1, 0.0]).as_quat(), np.zeros(3), [0.0, 0.0, 1.0], 0.4,
                [-1.0, 1.0])
    np.testing.assert_array_equal(out["tau"], 0.0)


@pytest.mark.parametrize("angle", [0.7, -0.9])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_ball_twist_limit(angle, sign):
    """A pure twist about a general limit axis; either sign of the quaternion (the kernel wraps the angle)."""
    axis = np.array([0.3, 0.5, -0.8])
    axis /= np.linalg.norm(axis)
    rot = Rotation.from_rotvec(angle * axis)
    out = _ball(sign * rot.as_quat(), np.zeros(3), axis, 0.4, [-0.5, 0.3])
    excess = angle - (0.3 if angle > 0 else -0.5)
    np.testing.assert_allclose(out["tau"], -400.0 * excess * axis, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(out["damp"], 3.0 * np.eye(3))
    # inside the twist range: nothing
    out = _ball(sign * Rotation.from_rotvec(0.2 * axis).as_quat(), np.zeros(3), axis, 0.4, [-0.5, 0.3])
    np.testing.assert_array_equal(out["tau"], 0.0)


def test_ball_hand_impedance():
    q = Rotation.from_rotvec([0.1, -0.2, 0.15]).as_quat()
    qh = Rotation.from_rotvec([-0.05, 0.1, 0.3]).as_quat()
    v, hv = np.array([0.2, -0.1, 0.4]), np.array([0.0, 0.3, -0.2])
    for qh_sign in (1.0, -1.0):                                 # either sign of the hand's quaternion
        out = _ball(q, v, [0.0, 0.0, 1.0], 3.0, [-3.0, 3.0], hand_q=qh_sign * qh, hand_k=20.0, hand_c=0.5,
                    hand_v=hv)
        want = 20.0 * 2.0 * rotation_error(q, qh) + 0.5 * (hv - v)
        np.testing.assert_allclose(out["tau"], want, rtol=1e-9)
        np.testing.assert_allclose(out["damp"], 0.5 * np.eye(3))
