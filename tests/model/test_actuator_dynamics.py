"""Contracts of the actuator kernel (msk.model.actuator_dynamics): Eq. 4.25/4.26/4.35 stepped exactly."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest
import scipy.linalg

from msk import load_robot
from msk.model.actuator import efficiency, holding_voltage
from msk.model.actuator_dynamics import (
    actuator_derivatives,
    actuator_params,
    actuator_step,
    gearbox_efficiency,
    stall_current,
    steady_velocity,
)


@pytest.fixture(scope="module")
def muscle():
    return load_robot("sphere5").muscles[0]  # Table B.3


@pytest.fixture(scope="module")
def params(muscle):
    return actuator_params(muscle.actuator, muscle.spindle_radius)


def run(params, full, x, v, f, dt, n):
    for _ in range(n):
        x = actuator_step(*params, full, *x, v, f, dt)
    return x


def test_efficiency_sign_logic(muscle):
    cff = muscle.actuator.gear_efficiency
    cases = [((1.0, 2.0), cff), ((-1.0, -2.0), cff),            # motor drives the load
             ((1.0, -2.0), 1 / cff), ((-1.0, 2.0), 1 / cff),    # the load drives the motor
             ((0.0, 2.0), cff), ((1.0, 0.0), cff), ((0.0, 0.0), cff)]  # stalled: forward efficiency
    for (i, w), want in cases:
        assert gearbox_efficiency(cff, i, w) == pytest.approx(want)
        assert float(efficiency(muscle.actuator, i, w)) == pytest.approx(want)  # same rule as the model layer


def test_switching_used_in_the_step(params, muscle):
    """A back-driven motor (i_A > 0, theta_dot < 0) accelerates with c_F = 1/c_FF (Eq. 4.26)."""
    i, w, v, f, h = 0.3, -2.0, 0.5, 40.0, 1e-10
    _, _, w1 = actuator_step(*params, True, i, 0.0, w, v, f, h)
    _, _, dw = actuator_derivatives(*params, i, w, v, f)
    assert (w1 - w) / h == pytest.approx(dw, rel=1e-4)
    act = muscle.actuator
    rg, jt, rs = act.gear_ratio, act.total_inertia, muscle.spindle_radius
    cf = 1.0 / act.gear_efficiency
    want = (act.torque_constant * i / (rg * jt) - act.viscous_friction * w / (cf * rg * jt)
            - rs * f / (cf * rg**2 * jt))
    assert dw == pytest.approx(want)


def test_step_is_exact_for_held_inputs(params, muscle):
    """No sign change of i_A theta_dot: one 1 ms step equals the exact solution (expm of the 3x3 system)."""
    act = muscle.actuator
    x0 = (stall_current(act, muscle.spindle_radius, 10.0), 0.0, 0.1)  # (i_A, theta, theta_dot): driving
    v, f, dt = 6.0, 10.0, 1e-3
    i1, th1, w1 = actuator_step(*params, True, *x0, v, f, dt)
    ra, la, cm, jt, rg, cff, mu, rs = params
    # states (i_A, theta_dot, theta, 1): the affine system as one linear one
    a = np.zeros((4, 4))
    a[0, :] = [-ra / la, -cm * rg / la, 0.0, v / la]
    a[1, :] = [cm / (rg * jt), -mu / (cff * rg * jt), 0.0, -rs * f / (cff * rg * rg * jt)]
    a[2, 1] = 1.0
    want = scipy.linalg.expm(a * dt) @ np.array([x0[0], x0[2], x0[1], 1.0])
    assert [i1, w1, th1] == pytest.approx(want[:3], rel=1e-10, abs=1e-12)
    # and many small steps give the same
    fine = run(params, True, x0, v, f, dt / 1000, 1000)
    assert fine == pytest.approx((i1, th1, w1), rel=1e-9, abs=1e-12)


@numba.njit(cache=False)
def _rk4(params, x, v_first, v_second, t_switch, f, h, n):  # an independent reference integrator
    a, b, c, d, e, g, mu, rs = params
    i, th, w = x
    for k in range(n):
        v = v_first if k * h < t_switch else v_second
        k1 = actuator_derivatives(a, b, c, d, e, g, mu, rs, i, w, v, f)
        k2 = actuator_derivatives(a, b, c, d, e, g, mu, rs, i + 0.5 * h * k1[0], w + 0.5 * h * k1[2], v, f)
        k3 = actuator_derivatives(a, b, c, d, e, g, mu, rs, i + 0.5 * h * k2[0], w + 0.5 * h * k2[2], v, f)
        k4 = actuator_derivatives(a, b, c, d, e, g, mu, rs, i + h * k3[0], w + h * k3[2], v, f)
        i += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        th += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        w += h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
    return i, th, w


def test_matches_a_fine_integrator_through_switching(params):
    """A voltage reversal under load (the gearbox switches twice): 1e-5 s kernel steps agree with RK4 at
    1e-7 s on the same right-hand side."""
    f, t_end = 20.0, 0.1
    ref = _rk4(params, (0.0, 0.0, 0.0), 8.0, -8.0, 0.05, f, 1e-7, int(round(t_end / 1e-7)))
    x = (0.0, 0.0, 0.0)
    for k in range(int(round(t_end / 1e-5))):
        x = actuator_step(*params, True, *x, 8.0 if k * 1e-5 < 0.05 else -8.0, f, 1e-5)
    assert x[1] == pytest.approx(ref[1], rel=1e-3, abs=1e-5)
    assert x[2] == pytest.approx(ref[2], rel=1e-3, abs=1e-3)
    assert x[0] == pytest.approx(ref[0], rel=1e-3, abs=1e-3)


@pytest.mark.parametrize("full", [True, False])
def test_steady_state_under_constant_voltage_and_load(params, muscle, full):
    act = muscle.actuator
    x = run(params, full, (stall_current(act, muscle.spindle_radius, 10.0), 0.0, 0.0), 6.0, 10.0, 1e-3, 1000)
    w_ss = steady_velocity(act, muscle.spindle_radius, 6.0, 10.0)
    assert x[2] == pytest.approx(w_ss, rel=1e-9)
    i_ss = (6.0 - act.torque_constant * act.gear_ratio * w_ss) / act.resistance
    assert x[0] == pytest.approx(i_ss, rel=1e-9)


@pytest.mark.parametrize("full", [True, False])
@pytest.mark.parametrize("start", ["stall", "rest"])
def test_stall_holds_the_force_with_the_voltage_of_eq_5_5(params, muscle, full, start):
    act = muscle.actuator
    f = 40.0
    v = float(holding_voltage(act, muscle.spindle_radius, f))
    i0 = stall_current(act, muscle.spindle_radius, f) if start == "stall" else 0.0
    i, theta, w = run(params, full, (i0, 0.0, 0.0), v, f, 1e-3, 2000)
    assert i == pytest.approx(v / act.resistance, rel=1e-9)
    assert i == pytest.approx(stall_current(act, muscle.spindle_radius, f), rel=1e-9)
    assert abs(w) < 1e-9
    assert abs(theta) < 1e-3  # at most the transient of the first milliseconds


def test_full_and_reduced_models_agree_for_slow_inputs(params, muscle):
    dt, n = 1e-3, 2000
    act = muscle.actuator
    w0 = steady_velocity(act, muscle.spindle_radius, 4.0, 10.0)  # start in the steady state of both models
    i0 = (4.0 - act.torque_constant * act.gear_ratio * w0) / act.resistance
    xs = {True: (i0, 0.0, w0), False: (i0, 0.0, w0)}
    worst_w, worst_th = 0.0, 0.0
    for k in range(n):
        t = k * dt
        v = 4.0 + 1.0 * math.sin(math.pi * t)   # slow enough that the motor keeps driving (no c_F switch)
        f = 10.0 + 2.0 * math.sin(0.5 * math.pi * t)
        for full in (True, False):
            xs[full] = actuator_step(*params, full, *xs[full], v, f, dt)
        worst_w = max(worst_w, abs(xs[True][2] - xs[False][2]))
        worst_th = max(worst_th, abs(xs[True][1] - xs[False][1]))
    assert worst_w < 1e-3 * 2.5   # velocities are 2..3.5 rad/s
    assert worst_th < 1e-3 * abs(xs[True][1])


@pytest.mark.parametrize("full", [True, False])
def test_stable_at_1ms_where_explicit_euler_diverges(params, muscle, full):
    act = muscle.actuator
    x = (0.0, 0.0, 0.0)
    peak_i = 0.0
    for k in range(5000):  # +-12 V square wave at 2 Hz under a 30 N load
        v = 12.0 if (k // 250) % 2 == 0 else -12.0
        x = actuator_step(*params, full, *x, v, 30.0, 1e-3)
        peak_i = max(peak_i, abs(x[0]))
        assert all(math.isfinite(c) for c in x)
    assert peak_i <= 2 * 12.0 / act.resistance  # the stall current bounds it (back-EMF can double it)
    # explicit Euler at the same step blows up within a few steps (the 60 us electrical mode)
    y = np.zeros(3)
    for _ in range(30):
        di, dth, dw = actuator_derivatives(*params, y[0], y[2], 12.0, 30.0)
        y = y + 1e-3 * np.array([di, dth, dw])
    assert not np.all(np.abs(y) < 1e6)
