"""Adaptive DSC (Eq. 7.9, 7.13-7.15): phi_1's torque gains tau_F_hat - L^T f_F_hat, the networks adapt with
r_JF = r and r_MF = -L r.  The networks are given known weights; the expected torque is DSC's Eq. 6.21
(Pinocchio) plus the network outputs, the expected weight change the Euler step of Eq. 7.13 worked out from
the Gaussians by hand."""

from __future__ import annotations

import numpy as np
import pytest
from law_fixtures import dynamics, fixed_case, make, rotation_error, sphere5_progressive

from msk.control.rbf import equidistant_centres, log_spaced_centres, widths_from_spacing


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    return sphere5_progressive(tmp_path_factory.mktemp("adaptive"))


def gaussians(kind, x):
    """Phi of Eq. 7.10 by hand for the networks of sphere5's control.toml (defaults of msk.io.control_toml):
    u = clip(2 (x - lo) / (hi - lo) - 1), exp(-(u - c)^2 / w^2)."""
    lo, hi, c = {"jf": (-2.0, 2.0, log_spaced_centres(15)),             # joint velocity +-2 rad/s
                 "rate": (-0.02, 0.02, log_spaced_centres(15)),         # length rate +-0.02 m/s
                 "force": (0.0, 100.0, equidistant_centres(11))}[kind]  # force 0..force_max
    w = widths_from_spacing(c)
    u = np.clip(2.0 * (np.asarray(x) - lo) / (hi - lo) - 1.0, -1.0, 1.0)
    return np.exp(-((u[:, None] - c[None, :]) ** 2) / w[None, :] ** 2)


def dsc_torque(robot, ctl, case):
    st, ref = case.state, case.ref
    dq = rotation_error(st.alpha, ref.alpha)
    r = st.v - ref.v - ctl.Lambda1 * dq
    H, C, g = dynamics(robot, st.alpha, st.v)
    return H @ (ref.a + ctl.Lambda1 * (ref.v - st.v)) + C @ (ref.v + ctl.Lambda1 * dq) + g - ctl.Kd * r, r


@pytest.mark.parametrize("mf_input", ["length-rate", "force"])
def test_friction_terms_enter_phi1_as_eq_7_9(robot, mf_input):
    ctl = make(robot, "dsc-adaptive", options={"mf_input": mf_input})
    case = fixed_case(robot)
    st = case.state
    rng = np.random.default_rng(3)
    wj = rng.normal(0.0, 0.02, ctl.jf.weights.shape)
    wm = (rng.normal(0.0, 0.05, ctl.mf.weights.shape) if mf_input == "length-rate"
          else rng.uniform(0.1, 0.5, ctl.mf.weights.shape))
    ctl.jf.weights, ctl.mf.weights = wj, wm
    if mf_input == "length-rate":                      # f_F_hat = f mu_hat(l_dot), |mu_hat| <= mu_max = 0.6
        np.testing.assert_array_equal(ctl.mf.lower, -0.6)
        np.testing.assert_array_equal(ctl.mf.upper, 0.6)
        np.testing.assert_array_equal(ctl.mf.sigma, 0.1)
    L = ctl.kin.jacobian(st.alpha)
    tau_f = np.sum(wj * gaussians("jf", st.v), axis=1)
    if mf_input == "length-rate":
        f_f = st.force * np.sum(wm * gaussians("rate", L @ st.v), axis=1)
    else:
        f_f = np.sum(wm * gaussians("force", st.force), axis=1)
    assert np.min(np.abs(tau_f)) > 1e-4 and np.min(np.abs(f_f)) > 1e-3
    # inside the bounds of Eq. 7.31: no sigma-modification in this step
    assert np.all(np.abs(tau_f) < 0.06)
    if mf_input == "force":
        assert np.all((f_f > 0.0) & (f_f < 15.0))
    else:
        assert np.all(np.abs(f_f / st.force) < 0.6)
    ctl.step(st, case.ref)
    tau0, r = dsc_torque(robot, ctl, case)
    np.testing.assert_allclose(ctl.torques[0], tau0 + tau_f - L.T @ f_f, rtol=1e-9, atol=1e-12)
    # Eq. 7.13, one explicit Euler step of the host period, no sigma-modification inside the bounds
    dt = 5e-3
    gj = abs(-0.05)                                    # |Gamma_JF| (module docstring of msk.control.adaptive)
    np.testing.assert_allclose(ctl.jf.weights, wj - dt * gj * r[:, None] * gaussians("jf", st.v),
                               rtol=1e-10, atol=1e-15)
    e = -(L @ r)
    if mf_input == "length-rate":
        want = wm - dt * 5.0 * (e * st.force)[:, None] * gaussians("rate", L @ st.v)
    else:
        want = wm - dt * 80.0 * e[:, None] * gaussians("force", st.force)
    np.testing.assert_allclose(ctl.mf.weights, want, rtol=1e-10, atol=1e-15)


def test_joint_only_and_muscle_only_variants(robot):
    case = fixed_case(robot)
    jf = make(robot, "dsc-jf")
    mf = make(robot, "dsc-mf")
    assert jf.mf is None and mf.jf is None
    assert jf.jf.gamma[0] == 0.05                      # the magnitude of the printed -0.05
    printed = make(robot, "dsc-jf", options={"printed_gamma_sign": True})
    assert printed.jf.gamma[0] == -0.05
    w = np.full(jf.jf.weights.shape, 0.01)
    jf.jf.weights = w
    jf.step(case.state, case.ref)
    tau0, _ = dsc_torque(robot, jf, case)
    np.testing.assert_allclose(jf.torques[0], tau0 + np.sum(w * gaussians("jf", case.state.v), axis=1),
                               rtol=1e-9)
    s = jf.summary()
    assert s["joint_friction_weights_max"] == pytest.approx(np.max(np.abs(jf.jf.weights)))
