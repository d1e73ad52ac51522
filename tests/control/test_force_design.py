"""Contracts of the force-controller design (msk.control.force_design), judged on sphere5 (Table B.3)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from msk import load_robot
from msk.control import force_design as fd
from msk.control import step_response as sr
from msk.core.errors import DesignError
from msk.model.spring import Spring

T = 1e-3


@pytest.fixture(scope="module")
def m1():
    return load_robot("sphere5").muscle("m1")


@pytest.fixture(scope="module")
def default_design(m1):
    problem = fd.build_force_design(m1, T, fd.PoleSpec(1.1, 14.0, -3000.0))
    return fd.solve_force_design(problem)


def test_continuous_model_is_eq_4_33_with_table_b3(m1):
    R_A, L_A, c_M, J_T, r_G, c_F = 0.516, 3.08e-5, 11.5e-3, 14.3e-7 + 0.4e-7, 128, 0.59
    mu_v, R_S, K = 1.5e-5, 0.006, 5000.0
    A = np.array([[-R_A / L_A, -c_M * r_G / L_A, 0.0],
                  [c_M / (r_G * J_T), -mu_v / (c_F * r_G * J_T), -R_S / (c_F * r_G**2 * J_T)],
                  [0.0, K * R_S, 0.0]])
    model = fd.build_muscle_model(m1)
    np.testing.assert_allclose(model.A, A, rtol=1e-14)
    np.testing.assert_allclose(model.b, [1 / L_A, 0, 0], rtol=1e-14)
    np.testing.assert_allclose(model.g, [0, 0, K], rtol=1e-14)
    np.testing.assert_array_equal(model.c, [0, 0, 1])
    assert not model.A.flags.writeable


def test_progressive_spring_is_linearised_at_the_operating_force(m1):
    m = dataclasses.replace(m1, spring=Spring(5000.0, hardening=50.0))
    model = fd.build_muscle_model(m, operating_force=20.0)
    assert model.stiffness == pytest.approx(5000.0 + 50.0 * 20.0)  # K(f) = K0 + b f (Eq. 4.34)
    assert model.A[2, 1] == pytest.approx(6000.0 * m.spindle_radius)
    dx = m.spring.expansion(20.0)  # the same as dg/d(dx) at the operating point
    assert model.stiffness == pytest.approx(float(m.spring.stiffness_at(dx)), rel=1e-12)


def test_discrete_model_is_the_exact_zoh(m1):
    model = fd.build_muscle_model(m1)
    ad, bd = fd.discretize_zoh(model.A, model.b, T)
    # Eq. 5.11-5.12 (A is invertible for this muscle)
    ad_ref = scipy.linalg.expm(model.A * T)
    bd_ref = np.linalg.solve(model.A, (ad_ref - np.eye(3)) @ model.b)
    np.testing.assert_allclose(ad, ad_ref, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(bd, bd_ref, rtol=1e-8, atol=1e-14)
    # an independent implementation
    ad2, bd2, *_ = scipy.signal.cont2discrete((model.A, model.b[:, None], model.c[None, :], 0.0), T, "zoh")
    np.testing.assert_allclose(ad, ad2, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(bd, bd2[:, 0], rtol=1e-10, atol=1e-14)


def test_zoh_works_for_a_singular_matrix():
    ad, bd = fd.discretize_zoh([[0.0, 1.0], [0.0, 0.0]], [0.0, 1.0], 0.1)  # double integrator, A^-1 undefined
    np.testing.assert_allclose(ad, [[1.0, 0.1], [0.0, 1.0]], atol=1e-15)
    np.testing.assert_allclose(bd, [0.005, 0.1], atol=1e-15)
    with pytest.raises(DesignError, match="positive"):
        fd.discretize_zoh([[0.0]], [1.0], 0.0)


def test_poles_of_eq_5_9_and_5_13():
    p = fd.PoleSpec(0.5, 10.0, -50.0).continuous()
    np.testing.assert_allclose(p, [-5 + 10 * math.sqrt(0.75) * 1j, -5 - 10 * math.sqrt(0.75) * 1j, -50])
    p = fd.PoleSpec(1.25, 8.0, -100.0).continuous()  # zeta > 1: two real poles
    np.testing.assert_allclose(p[:2], [-10 + 6, -10 - 6])
    np.testing.assert_allclose(fd.discrete_poles(p, T), np.exp(p * T))


def test_closed_loop_has_exactly_the_requested_poles_and_unit_dc_gain(m1):
    model = fd.build_muscle_model(m1)
    specs = (fd.PoleSpec(1.1, 14.0, -3000.0), fd.PoleSpec(0.7, 40.0, -400.0), fd.PoleSpec(1.0, 25.0, -9000))
    for spec in specs:
        sf = fd.design_state_feedback(model, T, spec)
        want = np.sort_complex(np.exp(spec.continuous() * T))
        got = np.sort_complex(np.linalg.eigvals(sf.Ad - np.outer(sf.bd, sf.k)))
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-9)
        # unit DC gain of the discrete closed loop with the pre-filter
        dc = model.c @ np.linalg.solve(np.eye(3) - sf.closed_loop, sf.bd) * sf.V
        assert dc == pytest.approx(1.0, abs=1e-6)
        assert sf.dc_gain() == pytest.approx(1.0, abs=1e-6)
        # V is Eq. 5.15-5.16 (discrete form) too; Mx is the steady state per newton (holding current, rest)
        mx, mu, v = fd.prefilter_eq_5_15(sf.Ad, sf.bd, model.c, sf.k)
        assert v == pytest.approx(sf.V, rel=1e-9)
        assert mx[2] == pytest.approx(1.0) and abs(mx[1]) < 1e-12
        assert mu == pytest.approx(fd.feedforward_gain(m1.actuator, m1.spindle_radius), rel=1e-9)  # Eq. 5.5


def test_ackermann_matches_place_poles(m1):
    model = fd.build_muscle_model(m1)
    ad, bd = fd.discretize_zoh(model.A, model.b, T)
    pd = np.exp(np.array([-10 + 5j, -10 - 5j, -500.0]) * T)
    k = fd.ackermann(ad, bd, pd)
    ref = scipy.signal.place_poles(ad, bd[:, None], pd).gain_matrix[0]
    np.testing.assert_allclose(k, ref, rtol=1e-7)
    rng = np.random.default_rng(4)
    for n in (2, 3, 4, 5):
        a = rng.normal(size=(n, n))
        b = rng.normal(size=n)
        poles = -np.arange(1, n + 1) * 0.7
        if n >= 3:
            poles = poles.astype(complex)
            poles[:2] = [-0.5 + 1j, -0.5 - 1j]
        k = fd.ackermann(a, b, poles)
        ref = scipy.signal.place_poles(a, b[:, None], poles).gain_matrix[0]
        np.testing.assert_allclose(k, ref, rtol=1e-8, atol=1e-10)


def test_uncontrollable_model_is_rejected(m1):
    slack = dataclasses.replace(m1, spring=Spring(0.0))  # K = 0: the force does not respond to the motor
    model = fd.build_muscle_model(slack)
    with pytest.raises(DesignError, match="not controllable"):
        fd.design_state_feedback(model, T, fd.PoleSpec(1.0, 10.0, -100.0))
    with pytest.raises(DesignError, match="not controllable"):
        fd.ackermann(np.diag([-1.0, -2.0]), [1.0, 0.0], [-3.0, -4.0])


@pytest.mark.parametrize("spec, match", [
    (fd.PoleSpec(1.0, 10.0, 100.0), "pole3 100"),
    (fd.PoleSpec(-0.2, 10.0, -100.0), "zeta"),
    (fd.PoleSpec(0.0, 10.0, -100.0), "zeta"),
    (fd.PoleSpec(1.0, -5.0, -100.0), "omega"),
    (fd.PoleSpec(1.0, 1e-12, -100.0), "discrete pole"),
])
def test_bad_poles_are_rejected(m1, spec, match):
    model = fd.build_muscle_model(m1)
    with pytest.raises(DesignError, match=match):
        fd.design_state_feedback(model, T, spec)


def test_bad_period_is_rejected(m1):
    for period in (0.0, -1e-3, math.nan):
        with pytest.raises(DesignError, match="period"):
            fd.build_force_design(m1, period, fd.PoleSpec(1.0, 10.0, -100.0))


def test_state_feedback_rises_at_least_as_fast_as_pd_with_the_same_peak_voltage(default_design):
    """The acceptance criterion of Fig. 5.3 on the 5 -> 80 N step."""
    ss, pd = default_design.steps["large"].figures, default_design.pd_steps["large"].figures
    assert pd.peak_command == pytest.approx(ss.peak_command, rel=1e-5)  # same peak (commanded) voltage
    assert pd.peak_voltage == pytest.approx(ss.peak_voltage)            # both clamp at 12 V
    assert ss.rise_time <= pd.rise_time
    assert ss.settling_time <= pd.settling_time
    small_ss, small_pd = default_design.steps["small"].figures, default_design.pd_steps["small"].figures
    assert small_ss.rise_time <= small_pd.rise_time
    assert abs(small_ss.steady_state_error) < 0.05 and small_ss.overshoot < 1.0
    assert default_design.warnings == ()


def test_fast_design_warns_about_saturation_naming_the_pole(m1):
    d = fd.solve_force_design(fd.build_force_design(m1, T, fd.PoleSpec(1.0, 40.0, -3000.0)))
    assert len(d.warnings) == 1
    assert "12 V limit" in d.warnings[0] and "--omega" in d.warnings[0]


def test_nonlinear_step_starts_in_steady_state_and_respects_the_limit(m1, default_design):
    r = default_design.steps["large"]
    assert r.force[0] == pytest.approx(5.0)
    assert np.max(np.abs(r.voltage)) <= m1.actuator.voltage_limit + 1e-12
    sf = default_design.state_feedback
    hold = fd.feedforward_gain(m1.actuator, m1.spindle_radius) * 5.0
    i0 = r.current[0]  # the first command equals the holding voltage of the initial force plus V df
    v0 = -(sf.k[0] * i0 + sf.k[1] * 0.0 + sf.k[2] * 5.0) + sf.V * 80.0
    assert r.command[0] == pytest.approx(v0)
    assert -(sf.k[0] * i0 + sf.k[2] * 5.0) + sf.V * 5.0 == pytest.approx(hold, rel=1e-9)


def test_step_figures_of_a_first_order_response():
    tau = 0.1
    t = np.linspace(0.0, 2.0, 200001)
    f = 5.0 + 75.0 * (1.0 - np.exp(-t / tau))
    v = np.where(t < 0.05, 12.0, 3.0)
    figs = sr.step_figures(t, f, v, v, 5.0, 80.0, 12.0)
    assert figs.rise_time == pytest.approx(tau * math.log(9.0), rel=1e-4)
    assert figs.settling_time == pytest.approx(tau * math.log(50.0), rel=1e-4)
    assert figs.overshoot == 0.0
    assert figs.peak_voltage == 12.0
    assert abs(figs.steady_state_error) < 1e-6
    t10, t90 = tau * math.log(1 / 0.9), tau * math.log(10)
    assert figs.saturated_fraction == pytest.approx((0.05 - t10) / (t90 - t10), rel=1e-3)


def test_position_pd_gains(m1):
    g = fd.position_pd_gains(m1, T, 1.0, 100.0)
    act = m1.actuator
    jt, rg, cm = act.total_inertia, act.gear_ratio, act.torque_constant
    ra, cf = act.resistance, act.gear_efficiency
    alpha = act.viscous_friction / (rg * cf * jt) + cm**2 / (ra * jt)
    beta = cm / (ra * jt * rg)
    assert beta * g.kp == pytest.approx(100.0**2)
    assert alpha + beta * g.kd == pytest.approx(2 * 100.0)
    assert g.ff == pytest.approx(fd.feedforward_gain(act, m1.spindle_radius))
    assert np.max(np.abs(g.poles_discrete)) < 1.0
    with pytest.raises(DesignError, match="damping"):
        fd.position_pd_gains(m1, T, 0.5, 50.0)  # 2 zeta omega < alpha: needs kd < 0


def test_default_design_is_robust_to_model_errors(m1, default_design):
    """The default poles (pole3 far left) keep the loop stable for +-20 % R_A, K x0.5..x2 and either gearbox
    efficiency of Eq. 4.26 (the reason for pole3 = -3000 rad/s in control.toml)."""
    from msk.model.actuator import muscle_state_space

    act = m1.actuator
    k = default_design.state_feedback.k
    for r_scale in (0.8, 1.2):
        for k_scale in (0.5, 2.0):
            for c_f in (act.gear_efficiency, 1.0 / act.gear_efficiency):
                a, b, _ = muscle_state_space(dataclasses.replace(act, resistance=act.resistance * r_scale),
                                             m1.spindle_radius, m1.spring.stiffness * k_scale, c_f)
                ad, bd = fd.discretize_zoh(a, b, T)
                assert np.max(np.abs(np.linalg.eigvals(ad - np.outer(bd, k)))) < 1.0


def test_test_steps_are_scaled_to_each_muscles_range(m1):
    sixty = dataclasses.replace(m1, force_min=2.0, force_max=60.0)
    assert fd.design_steps(sixty) == {"small": (5.0, 10.0), "large": (5.0, 54.0)}
    strong = dataclasses.replace(m1, force_min=2.0, force_max=200.0)
    assert fd.design_steps(strong) == {"small": (5.0, 10.0), "large": (5.0, 80.0)}
    weak = dataclasses.replace(m1, force_min=0.5, force_max=8.0)  # 5 N would be most of its range
    steps = fd.design_steps(weak)
    assert steps["large"] == (0.8, pytest.approx(7.2))
    assert 0.8 < steps["small"][1] < steps["large"][1]


def test_a_60_n_muscle_is_never_asked_for_80_n(m1):
    sixty = dataclasses.replace(m1, force_min=2.0, force_max=60.0)
    problem = fd.build_force_design(sixty, 1e-3, fd.PoleSpec(1.0, 12.0, -3000.0))
    design = fd.solve_force_design(problem)
    assert design.steps["large"].f1 == 54.0
    assert design.pd_steps["large"].f1 == 54.0
    assert max(design.steps["large"].force) < 60.0


@pytest.mark.parametrize("value, now, text", [(11.97, 12.0, "11.97"), (8.4, 12.0, "8.4"), (11.6, 12.0, "11.6"),
                                              (-2104.0, -3000.0, "-2100")])
def test_a_suggested_pole_is_never_printed_as_the_current_one(value, now, text):
    assert fd._suggestion(value, now) == text
    assert fd._suggestion(value, now) != f"{now:g}"


# ---- the design's numbers against an independent route (scipy.signal.cont2discrete, hand values) -------
def test_pole_spec_and_discrete_poles_by_hand():
    p = fd.PoleSpec(1.1, 14.0, -3000.0).continuous()
    r = 14.0 * math.sqrt(1.1 ** 2 - 1.0)                      # over-damped: two real poles
    np.testing.assert_allclose(p, [-15.4 + r, -15.4 - r, -3000.0], rtol=1e-12)
    p = fd.PoleSpec(0.5, 20.0, -100.0).continuous()           # -10 +- 20 sqrt(0.75) j
    np.testing.assert_allclose(p, [-10 + 20j * math.sqrt(0.75), -10 - 20j * math.sqrt(0.75), -100.0], rtol=1e-12)
    np.testing.assert_allclose(fd.discrete_poles([-10.0, -3000.0], 1e-3), [math.exp(-0.01), math.exp(-3.0)],
                               rtol=1e-12)


def test_design_against_cont2discrete(m1):
    """Ad, bd by scipy's cont2discrete (zoh), the closed loop's poles by numpy.linalg.eigvals, the
    pre-filter's unit DC gain by a long simulation of the discrete loop."""
    model = fd.build_muscle_model(m1)
    # Eq. 4.33 by hand for sphere5's m1 (Table B.3): K = 5000 N/m (linear spring)
    jt = 14.3e-7 + 0.4e-7
    a_hand = np.array([[-0.516 / 3.08e-5, -11.5e-3 * 128 / 3.08e-5, 0.0],
                       [11.5e-3 / (128 * jt), -1.5e-5 / (0.59 * 128 * jt), -0.006 / (0.59 * 128 ** 2 * jt)],
                       [0.0, 5000.0 * 0.006, 0.0]])
    np.testing.assert_allclose(model.A, a_hand, rtol=1e-12)
    np.testing.assert_allclose(model.b, [1 / 3.08e-5, 0.0, 0.0], rtol=1e-12)
    np.testing.assert_allclose(model.g, [0.0, 0.0, 5000.0], rtol=1e-12)
    assert model.operating_force == pytest.approx(0.5 * (2.0 + 100.0))
    for T_ in (1e-3, 2e-3):
        spec = fd.PoleSpec(1.1, 14.0, -3000.0)
        sf = fd.design_state_feedback(model, T_, spec)
        ad, bd, *_ = scipy.signal.cont2discrete((a_hand, np.array([[1 / 3.08e-5], [0.0], [0.0]]), np.eye(3),
                                                 np.zeros((3, 1))), T_, method="zoh")
        np.testing.assert_allclose(sf.Ad, ad, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(sf.bd, bd[:, 0], rtol=1e-9, atol=1e-12)
        acl = ad - np.outer(bd[:, 0], sf.k)
        want = np.sort_complex(np.exp(spec.continuous() * T_))
        np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(acl)), want, rtol=1e-6, atol=1e-9)
        x = np.zeros(3)
        for _ in range(int(round(3.0 / T_))):
            x = acl @ x + bd[:, 0] * sf.V * 10.0
        assert x[2] == pytest.approx(10.0, rel=1e-6)             # 10 N reference, 10 N force


def test_progressive_spring_operating_point(m1):
    prog = dataclasses.replace(m1, spring=Spring(3000.0, 40.0))
    model = fd.build_muscle_model(prog, operating_force=20.0)
    assert model.stiffness == pytest.approx(3000.0 + 40.0 * 20.0)
    assert model.A[2, 1] == pytest.approx(3800.0 * 0.006) and model.g[2] == pytest.approx(3800.0)
    model = fd.build_muscle_model(prog)                            # default: the middle of 2..100 N
    assert model.stiffness == pytest.approx(3000.0 + 40.0 * 51.0)


def test_position_gains_discrete_poles_against_cont2discrete(m1):
    g = fd.position_pd_gains(m1, T, 1.0, 100.0)
    jt = 14.3e-7 + 0.4e-7
    beta = 11.5e-3 / (0.516 * jt * 128)
    alpha = 1.5e-5 / (128 * 0.59 * jt) + 11.5e-3 ** 2 / (0.516 * jt)
    assert g.kp == pytest.approx(100.0 ** 2 / beta, rel=1e-12)
    assert g.kd == pytest.approx((2 * 100.0 - alpha) / beta, rel=1e-12)
    # full model (i, theta_dot, theta), force compensated, v = -kd theta_dot - kp theta
    a = np.array([[-0.516 / 3.08e-5, -11.5e-3 * 128 / 3.08e-5, 0.0],
                  [11.5e-3 / (128 * jt), -1.5e-5 / (0.59 * 128 * jt), 0.0],
                  [0.0, 1.0, 0.0]])
    ad, bd, *_ = scipy.signal.cont2discrete((a, np.array([[1 / 3.08e-5], [0.0], [0.0]]), np.eye(3),
                                             np.zeros((3, 1))), T, method="zoh")
    want = np.linalg.eigvals(ad - bd @ np.array([[0.0, g.kd, g.kp]]))
    np.testing.assert_allclose(np.sort_complex(g.poles_discrete), np.sort_complex(want), rtol=1e-7, atol=1e-10)
    # allow_overdamped: kd = 0 and the back-EMF's damping, zeta = alpha / (2 omega)
    o = fd.position_pd_gains(m1, T, 0.5, 50.0, allow_overdamped=True)
    assert o.kd == 0.0 and o.zeta == pytest.approx(alpha / 100.0, rel=1e-12)
    assert o.kp == pytest.approx(50.0 ** 2 / beta, rel=1e-12)


def test_baseline_gains_and_step_window(m1):
    ff = 0.516 * 0.006 / (11.5e-3 * 0.59 * 128)               # Eq. 5.5 [V/N]
    assert fd.feedforward_gain(m1.actuator, m1.spindle_radius) == pytest.approx(ff, rel=1e-12)
    pd = fd.pd_force_gains(m1, 0.3, 0.002)
    assert (pd.kp, pd.kd) == (0.3, 0.002) and pd.ff == pytest.approx(ff, rel=1e-12)
    # 20 time constants of the slowest pole, within 1.5 .. 10 s
    slow = 14.0 * (1.1 - math.sqrt(1.1 ** 2 - 1.0))
    assert fd._step_duration(fd.PoleSpec(1.1, 14.0, -3000.0)) == pytest.approx(20.0 / slow, rel=1e-12)
    assert fd._step_duration(fd.PoleSpec(0.5, 5.0, -3000.0)) == pytest.approx(20.0 / 2.5, rel=1e-12)
    assert fd._step_duration(fd.PoleSpec(1.0, 3.0, -3.5)) == pytest.approx(20.0 / 3.0, rel=1e-12)
    assert fd._step_duration(fd.PoleSpec(1.0, 5.0, -2.5)) == pytest.approx(8.0, rel=1e-12)
    assert fd._step_duration(fd.PoleSpec(1.0, 100.0, -3000.0)) == 1.5
    assert fd._step_duration(fd.PoleSpec(1.0, 1.0, -3000.0)) == 10.0


def test_controllability_matrix_by_hand():
    a = np.array([[1.0, 2.0], [3.0, 4.0]])
    b = np.array([1.0, -1.0])
    np.testing.assert_array_equal(fd.controllability_matrix(a, b), [[1.0, -1.0], [-1.0, -1.0]])
    assert fd.controllability_ratio(np.diag([1.0, 2.0]), [1.0, 0.0]) == 0.0
    assert fd.controllability_ratio(np.diag([1.0, 2.0]), [1.0, 1.0]) > 0.1


def test_design_steps_by_hand(m1):
    # force_max 8 N: top 0.9 * 8 = 7.2 N, start max(0.5, min(5, 0.8)) = 0.8 N, small step to the lesser of
    # 0.8 + 5 and halfway to the top, 0.8 + 0.5 (7.2 - 0.8) = 4.0 N
    weak = dataclasses.replace(m1, force_min=0.5, force_max=8.0)
    steps = fd.design_steps(weak)
    assert steps["small"] == (0.8, pytest.approx(4.0)) and steps["large"] == (0.8, pytest.approx(7.2))
    # force_max 20 N: top 18 N, start 2 N (force_min), small step 2 -> 7 N (5 N up, below halfway = 10 N)
    mid = dataclasses.replace(m1, force_min=2.0, force_max=20.0)
    assert fd.design_steps(mid) == {"small": (2.0, 7.0), "large": (2.0, 18.0)}
