"""The motor model of Eq. 4.18-4.35 (msk.model.actuator, the closed forms of msk.model.actuator_dynamics):
the state space of Eq. 4.33 against the full model's right-hand side, the reduced model against the
full one with the current at steady state, the holding voltage and current and the steady velocity by hand,
and the exact step against scipy's matrix exponential."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from msk.model import actuator_dynamics as ad
from msk.model.actuator import (
    Actuator,
    efficiency,
    holding_voltage,
    muscle_state_space,
)

# Table B.3 RE-25 / GP22HP 128:1
A = Actuator("re25", resistance=0.516, inductance=3.08e-5, torque_constant=11.5e-3, rotor_inertia=14.3e-7,
             gear_inertia=0.4e-7, gear_ratio=128.0, gear_efficiency=0.59, viscous_friction=1.5e-5,
             voltage_limit=12.0)
RS, K = 0.006, 5000.0
JT = 14.7e-7


def theta_ddot_eq_4_35(theta_dot, f, v, c_f=0.59):
    """Eq. 4.35 for the RE-25 of Table B.3, written out: (-mu_v/(r_G c_F J_T) - c_M^2/(R_A J_T)) theta_dot
    - R_S f/(r_G^2 c_F J_T) + c_M v_A/(R_A J_T r_G) [rad/s^2]."""
    jt = 14.3e-7 + 0.4e-7
    return ((-1.5e-5 / (128 * c_f * jt) - 11.5e-3 ** 2 / (0.516 * jt)) * theta_dot
            - 0.006 * f / (128 ** 2 * c_f * jt) + 11.5e-3 * v / (0.516 * jt * 128))


def test_properties():
    assert A.total_inertia == pytest.approx(JT, rel=1e-12)


def test_efficiency_switch():
    assert efficiency(A, 1.0, 2.0) == 0.59
    assert efficiency(A, -1.0, 2.0) == pytest.approx(1.0 / 0.59)
    assert efficiency(A, 0.0, 2.0) == 0.59
    np.testing.assert_allclose(efficiency(A, np.array([1.0, -1.0]), np.array([-1.0, -1.0])), [1 / 0.59, 0.59])


@pytest.mark.parametrize("cf", [None, 1.0 / 0.59])
def test_state_space_is_the_full_model(cf):
    """A x + b v_A + g l_dot of Eq. 4.33 = (di/dt, d theta_dot/dt) of Eq. 4.25 and df/dt = K (R_S theta_dot
    + l_dot) of Eq. 4.32, at a state where the motor drives (cf None) or is driven (cf = 1/c_FF)."""
    a, b, g = muscle_state_space(A, RS, K, c_f=cf)
    i_a, thd, f, v, ldot = (0.8, 3.0, 20.0, 6.0, -0.01) if cf is None else (-0.8, 3.0, 20.0, 2.0, 0.02)
    x = np.array([i_a, thd, f])
    got = a @ x + b * v + g * ldot
    di, _, dw = ad.actuator_derivatives(0.516, 3.08e-5, 11.5e-3, JT, 128.0, 0.59, 1.5e-5, RS, i_a, thd, v, f)
    # by hand (Eq. 4.18-4.25): L di/dt = v - R i - c_M r_G w; J_T w' = c_M i / r_G - mu_v w / (c_F r_G)
    # - R_S f / (c_F r_G^2)
    cff = 0.59 if cf is None else cf
    di_h = (v - 0.516 * i_a - 11.5e-3 * 128 * thd) / 3.08e-5
    dw_h = (11.5e-3 * i_a / 128 - 1.5e-5 * thd / (cff * 128) - RS * f / (cff * 128 ** 2)) / JT
    np.testing.assert_allclose(got, [di_h, dw_h, K * (RS * thd + ldot)], rtol=1e-12)
    assert di == pytest.approx(di_h, rel=1e-12) and dw == pytest.approx(dw_h, rel=1e-12)


def test_reduced_model_is_the_full_one_at_steady_current():
    thd, f, v = 2.0, 15.0, 8.0
    i_ss = (v - 11.5e-3 * 128 * thd) / 0.516                  # L di/dt = 0
    _, _, dw = ad.actuator_derivatives(0.516, 3.08e-5, 11.5e-3, JT, 128.0, 0.59, 1.5e-5, RS, i_ss, thd, v, f)
    assert theta_ddot_eq_4_35(thd, f, v) == pytest.approx(dw, rel=1e-12)
    # driven motor: c_F = 1 / c_FF
    i2 = -1.0
    v2 = 0.516 * i2 + 11.5e-3 * 128 * thd
    _, _, dw3 = ad.actuator_derivatives(0.516, 3.08e-5, 11.5e-3, JT, 128.0, 0.59, 1.5e-5, RS, i2, thd, v2, f)
    assert theta_ddot_eq_4_35(thd, f, v2, c_f=1 / 0.59) == pytest.approx(dw3, rel=1e-12)
    assert dw3 != pytest.approx(dw, rel=1e-3)          # the efficiency switch shows


def test_holding_voltage_current_and_steady_velocity_by_hand():
    # R_A R_S f / (c_M c_FF r_G) = 0.516 * 0.006 * 50 / (11.5e-3 * 0.59 * 128) = 0.17830... V
    assert float(holding_voltage(A, RS, 50.0)) == pytest.approx(0.1548 / 0.8684800, rel=1e-12)
    assert ad.stall_current(A, RS, 50.0) == pytest.approx(0.3 / 0.86848, rel=1e-12)
    w = ad.steady_velocity(A, RS, 6.0, 20.0)
    # at that velocity the reduced model is at rest
    assert theta_ddot_eq_4_35(w, 20.0, 6.0) == pytest.approx(0.0, abs=1e-9 * 6.0 / (0.516 * JT))
    assert w > 0
    p = ad.actuator_params(A, RS)
    assert p == (0.516, 3.08e-5, 11.5e-3, pytest.approx(JT), 128.0, 0.59, 1.5e-5, RS)


@pytest.mark.parametrize(("i0", "w0", "v", "f"), [(0.1, 1.0, 6.0, 20.0), (-0.5, 2.0, -3.0, 30.0),
                                                  (0.0, 0.0, 0.2, 50.0), (0.3, 2.0, 2.0, 10.0)])
def test_exact_step_against_expm(i0, w0, v, f):
    """Full model: the step of actuator_step = the zero-order-hold solution by scipy's expm of the
    augmented (i, theta, theta_dot, 1) system, c_F fixed at the start of the step."""
    dt = 1e-3
    cf = 1.0 / 0.59 if i0 * w0 < 0 else 0.59
    M = np.zeros((4, 4))
    M[0, :] = [-0.516 / 3.08e-5, 0.0, -11.5e-3 * 128 / 3.08e-5, v / 3.08e-5]
    M[1, 2] = 1.0
    M[2, :] = [11.5e-3 / (128 * JT), 0.0, -1.5e-5 / (cf * 128 * JT), -RS * f / (cf * 128 ** 2 * JT)]
    x1 = expm(M * dt) @ np.array([i0, 0.3, w0, 1.0])
    got = ad.actuator_step(0.516, 3.08e-5, 11.5e-3, JT, 128.0, 0.59, 1.5e-5, RS, True, i0, 0.3, w0, v, f, dt)
    np.testing.assert_allclose(got, x1[:3], rtol=1e-7, atol=1e-9)
    # reduced model: theta_dot' = alpha theta_dot + u, exact over dt; i algebraic
    i_r = (v - 11.5e-3 * 128 * w0) / 0.516
    cf = 1.0 / 0.59 if i_r * w0 < 0 else 0.59
    alpha = -1.5e-5 / (128 * cf * JT) - 11.5e-3 ** 2 / (0.516 * JT)
    u = -RS * f / (128 ** 2 * cf * JT) + 11.5e-3 * v / (0.516 * JT * 128)
    sol = solve_ivp(lambda t, y: [y[1], alpha * y[1] + u], (0, dt), [0.3, w0], rtol=1e-12, atol=1e-12)
    th1, w1 = sol.y[:, -1]
    got = ad.actuator_step(0.516, 3.08e-5, 11.5e-3, JT, 128.0, 0.59, 1.5e-5, RS, False, i0, 0.3, w0, v, f, dt)
    np.testing.assert_allclose(got, [(v - 11.5e-3 * 128 * w1) / 0.516, th1, w1], rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("a", [
    [[-3.0, 1.0], [-2.0, -0.5]],          # complex pair
    [[-1.0, 4.0], [-4.0, -1.0]],          # complex, fast rotation
    [[-2.0, 0.3], [0.1, -1.0]],           # distinct real, close
    [[-500.0, -20.0], [3.0, -0.2]],       # distinct real, far apart (the motor's case)
    [[-1.0, 1.0], [0.0, -1.0]],           # repeated
    [[-1.0, 1e-10], [-1e-10, -1.0]],      # complex, tiny imaginary part (the sin(x)/x -> 1 branch)
    [[-1.0, 1e-10], [1e-10, -1.0]],       # real, nearly repeated (the sinh(x)/x -> 1 branch)
])
@pytest.mark.parametrize("t", [1e-3, 0.3, 2.0])
def test_closed_form_matrix_exponential(a, t):
    got = np.array(ad._expm2(a[0][0], a[0][1], a[1][0], a[1][1], t)).reshape(2, 2)
    np.testing.assert_allclose(got, expm(np.array(a) * t), rtol=1e-9, atol=1e-14)
