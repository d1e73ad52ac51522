"""DSC's host law (Eq. 6.21, 6.44) on a fixed state of sphere5 against Pinocchio called directly."""

from __future__ import annotations

import numpy as np
import pytest
from law_fixtures import HARDENING, dynamics, fixed_case, make, rotation_error, sphere5_progressive

from msk.ecu import dsc_ecu
from msk.ecu import low_level as ll


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    return sphere5_progressive(tmp_path_factory.mktemp("dsc"))


def expected_dsc(robot, ctl, case):
    """tau_ref of Eq. 6.21 and r, dq, worked out with Pinocchio and scipy."""
    st, ref = case.state, case.ref
    lam1, kd = ctl.Lambda1, ctl.Kd
    dq = rotation_error(st.alpha, ref.alpha)
    r = st.v - ref.v - lam1 * dq
    H, C, g = dynamics(robot, st.alpha, st.v)
    tau = H @ (ref.a + lam1 * (ref.v - st.v)) + C @ (ref.v + lam1 * dq) + g - kd * r
    return tau, r, dq




@pytest.mark.parametrize("name", ["dsc", "backstepping"])
def test_phi1_torque_is_eq_6_21(robot, name):
    ctl = make(robot, name, overrides={"Kd": [2.0, 1.5, 0.7], "Lambda1": [15.0, 11.0, 7.0]})
    case = fixed_case(robot)
    cmd = ctl.step(case.state, case.ref)
    tau, r, dq = expected_dsc(robot, ctl, case)
    np.testing.assert_allclose(ctl.torques[0], tau, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(cmd.info["r"], r, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(cmd.info["dq"], dq, rtol=1e-9, atol=1e-14)
    # each term matters at this state (a dropped term changes tau by more than the tolerance)
    H, C, g = dynamics(robot, case.state.alpha, case.state.v)
    for term in (C @ (case.ref.v + ctl.Lambda1 * dq), ctl.Kd * r, g):
        assert np.linalg.norm(term) > 1e-4 * np.linalg.norm(tau)


def test_feed_forward_setpoints_are_eq_6_44(robot):
    ctl = make(robot, "dsc", overrides={"Kd": [2.0, 1.5, 0.7], "Lambda1": [15.0, 11.0, 7.0]})
    case = fixed_case(robot)
    st = case.state
    cmd = ctl.step(st, case.ref)
    _, r, dq = expected_dsc(robot, ctl, case)
    L = ctl.kin.jacobian(st.alpha)
    sp = cmd.setpoint
    k0 = np.array([mu.spring.stiffness for mu in robot.muscles])
    kf = k0 + HARDENING * st.force                     # K(f) of Eq. 6.27, every force > 0 here
    np.testing.assert_allclose(sp[:, ll.S_REF], cmd.force_ref)
    np.testing.assert_allclose(sp[:, dsc_ecu.S_LB], L @ (case.ref.v + ctl.Lambda1 * dq), rtol=1e-12)
    np.testing.assert_allclose(sp[:, dsc_ecu.S_FFW], L @ r - kf * (L @ st.v), rtol=1e-12)
    assert sp[0, dsc_ecu.S_SEQ] == 0.0 and np.all(sp[:, dsc_ecu.S_RATE] == 0.0)
    # the next host period: the counter advances and the rate is the backward difference of phi_1
    phi1 = cmd.force_ref.copy()
    st2 = type(st)(st.t + ctl.host_period, st.alpha, st.v * 1.3, st.theta, st.theta_dot, st.force * 1.1)
    cmd2 = ctl.step(st2, case.ref)
    np.testing.assert_allclose(cmd2.setpoint[:, dsc_ecu.S_RATE], (cmd2.force_ref - phi1) / 5e-3, rtol=1e-9)
    assert np.all(cmd2.setpoint[:, dsc_ecu.S_SEQ] == 1.0)
    # the torque handed to the distribution is balanced by the forces (feasible here: no fallback)
    assert not cmd.qp_fallback
    np.testing.assert_allclose(-L.T @ cmd.force_ref, ctl.torques[0], atol=1e-6)


def test_dsc_ecu_gains(robot):
    ctl = make(robot, "dsc", overrides={"Lambda2": 12.0, "Lambda3": 140.0})
    g = ctl.ecu_gains()
    assert g.shape == (5, ll.G)
    np.testing.assert_array_equal(g[:, dsc_ecu.G_MU1], 0.01)      # control.toml [dsc]
    np.testing.assert_array_equal(g[:, dsc_ecu.G_MU2], 0.005)
    np.testing.assert_array_equal(g[:, dsc_ecu.G_LAMBDA2], 12.0)
    np.testing.assert_array_equal(g[:, dsc_ecu.G_LAMBDA3], 140.0)
    np.testing.assert_array_equal(g[:, dsc_ecu.G_KB], HARDENING)
    np.testing.assert_array_equal(g[:, dsc_ecu.G_EXTRAP], 1.0)
    np.testing.assert_array_equal(g[:, dsc_ecu.G_DERIV], 0.0)
    np.testing.assert_array_equal(g[:, dsc_ecu.G_LOCAL], 1.0)


def test_a_subclass_that_overrides_friction_terms_only_is_still_used(robot):
    """Eq. 7.9 through the friction_terms hook alone (as before add_friction): tau_ref += tau_F - L^T f_F."""
    from msk.control.dsc import DynamicSurfaceControl

    case = fixed_case(robot)
    ctl = make(robot, "dsc")
    tau_f, f_f = np.array([0.01, -0.02, 0.005]), np.linspace(0.1, 0.3, ctl.m)

    class WithFriction(DynamicSurfaceControl):
        def friction_terms(self, state, r, L):  # type: ignore[no-untyped-def]
            return tau_f, f_f
    ctl.__class__ = WithFriction
    ctl.step(case.state, case.ref)
    tau_plain, _, _ = expected_dsc(robot, ctl, case)
    L = ctl.kin.jacobian(case.state.alpha)
    np.testing.assert_allclose(ctl.torques[0], tau_plain + tau_f - L.T @ f_f, rtol=1e-9, atol=1e-12)
    assert np.linalg.norm(tau_f - L.T @ f_f) > 1e-3 * np.linalg.norm(tau_plain)
