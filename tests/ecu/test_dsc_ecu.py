"""The ECU part of DSC and backstepping (Eq. 6.45-6.52, msk.ecu.dsc_ecu) called with hand-picked arrays.

Expected values are worked out from the equations tick by tick (the filters by their exact solution
s(t + dt) = phi + (s - phi) e^(-dt/mu)); the closed loop is checked against the reduced motor model of
Eq. 4.35 (msk.model.actuator), and the ECU gains against the motor constants of Table B.3 by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from msk.ecu import dsc_ecu as d
from msk.ecu import low_level as ll

DT = 1e-3



def theta_ddot_eq_4_35(theta_dot, f, v, c_f=0.59):
    """Eq. 4.35 for the RE-25 of Table B.3, written out: (-mu_v/(r_G c_F J_T) - c_M^2/(R_A J_T)) theta_dot
    - R_S f/(r_G^2 c_F J_T) + c_M v_A/(R_A J_T r_G) [rad/s^2]."""
    jt = 14.3e-7 + 0.4e-7
    return ((-1.5e-5 / (128 * c_f * jt) - 11.5e-3 ** 2 / (0.516 * jt)) * theta_dot
            - 0.006 * f / (128 ** 2 * c_f * jt) + 11.5e-3 * v / (0.516 * jt * 128))

# K0 [N/m], b [1/m], R_S [m], g2 [rad/(s^2 V)], a_v [1/s], a_f [rad/(s^2 N)], filters mu1, mu2 [s]
P = dict(MU1=0.01, MU2=0.005, LAMBDA2=15.0, LAMBDA3=150.0, K0=5000.0, KB=40.0, RS=0.006, G2=50.0, AV=-30.0,
         AF=-0.2, LOCAL=0.0, TF=0.002, EXTRAP=0.0, DERIV=0.0)


def gains(**over):
    g = np.zeros(ll.G)
    for k, v in {**P, **over}.items():
        g[getattr(d, "G_" + k)] = v
    g[ll.G_VLIM] = 1e9
    g[ll.G_FMAX] = 100.0
    return g


def setpoint(phi1, ffw=0.0, lb=0.0, rate=0.0, seq=0.0):
    s = np.zeros(ll.S)
    s[ll.S_REF], s[d.S_FFW], s[d.S_LB], s[d.S_RATE], s[d.S_SEQ] = phi1, ffw, lb, rate, seq
    return s


def meas(f, thd):
    m = np.zeros(ll.M)
    m[ll.M_FORCE], m[ll.M_THETA_DOT] = f, thd
    return m


def test_two_dsc_ticks_by_hand():
    g, x = gains(), np.zeros(ll.X)
    # tick 1 (initialisation: s1 = phi1 = 25 N, s2 = 0): f = 20 N, theta_dot = 1.5 rad/s, FFW = 3
    k = 5000.0 + 40.0 * 20.0                     # K(f) = 5800 N/m (Eq. 6.27)
    g1 = k * 0.006                               # 34.8 N/rad
    z1 = 20.0 - 25.0                             # Eq. 6.46
    phi2 = (0.0 + 3.0 - 15.0 * z1) / g1          # Eq. 6.50, s1' = 0: 78 / 34.8 rad/s
    s2 = phi2 + (0.0 - phi2) * math.exp(-DT / 0.005)
    s2dot = (phi2 - 0.0) / 0.005                 # Eq. 6.47
    f2 = -30.0 * 1.5 + (-0.2) * 20.0             # -49 rad/s^2
    v1 = (s2dot - g1 * z1 - 150.0 * (1.5 - s2) - f2) / 50.0   # Eq. 6.52
    assert d.dsc_law(g, setpoint(25.0, ffw=3.0), meas(20.0, 1.5), x, DT) == pytest.approx(v1, rel=1e-12)
    assert x[d.X_S1] == 25.0 and x[d.X_S2] == pytest.approx(s2, rel=1e-12)
    # tick 2: a new phi1 = 30 N, f = 21 N, theta_dot = 1.6 rad/s
    k = 5000.0 + 40.0 * 21.0
    g1 = k * 0.006
    s1dot = (30.0 - 25.0) / 0.01                 # 500 N/s
    s1 = 30.0 + (25.0 - 30.0) * math.exp(-DT / 0.01)
    z1 = 21.0 - s1
    phi2b = (s1dot + 3.0 - 15.0 * z1) / g1
    s2dot = (phi2b - s2) / 0.005
    s2 = phi2b + (s2 - phi2b) * math.exp(-DT / 0.005)
    f2 = -30.0 * 1.6 - 0.2 * 21.0
    v2 = (s2dot - g1 * z1 - 150.0 * (1.6 - s2) - f2) / 50.0
    assert d.dsc_law(g, setpoint(30.0, ffw=3.0, seq=1.0), meas(21.0, 1.6), x, DT) == pytest.approx(v2, rel=1e-12)
    assert x[d.X_S1] == pytest.approx(s1, rel=1e-12) and x[d.X_S2] == pytest.approx(s2, rel=1e-12)


def test_local_length_rate_equals_the_host_feed_forward():
    """local_rate = 1: l_dot = f_dot / K(f) - R_S theta_dot (Eq. 4.32 solved for l_dot), f_dot filtered with
    a = dt / (T_F + dt); FFW = (l_dot - L(v_d + Lambda_1 dq)) - K(f) l_dot.  The same voltage as the host's
    FFW worked out by hand."""
    gl, gh = gains(LOCAL=1.0), gains()
    xl, xh = np.zeros(ll.X), np.zeros(ll.X)
    lb = 0.004                                   # L (v_d + Lambda_1 dq) [m/s]
    # tick 1: f_dot = 0 (first sample): l_dot = -0.006 * 1.5
    ldot = 0.0 / 5800.0 - 0.006 * 1.5
    ffw = (ldot - lb) - 5800.0 * ldot
    va = d.dsc_law(gl, setpoint(25.0, lb=lb), meas(20.0, 1.5), xl, DT)
    vb = d.dsc_law(gh, setpoint(25.0, ffw=ffw), meas(20.0, 1.5), xh, DT)
    assert va == pytest.approx(vb, rel=1e-12)
    # tick 2: raw f_dot = (21 - 20) / 1 ms = 1000 N/s, filtered by a = 1 / 3
    fdot = (1.0 / 3.0) * 1000.0
    k = 5000.0 + 40.0 * 21.0
    ldot = fdot / k - 0.006 * 1.6
    ffw = (ldot - lb) - k * ldot
    va = d.dsc_law(gl, setpoint(25.0, lb=lb), meas(21.0, 1.6), xl, DT)
    vb = d.dsc_law(gh, setpoint(25.0, ffw=ffw), meas(21.0, 1.6), xh, DT)
    assert va == pytest.approx(vb, rel=1e-12)
    assert xl[d.X_FDOT] == pytest.approx(fdot, rel=1e-12)
    # tick 3: raw f_dot = 500 N/s; the filter moves a third of the way from 333.3 towards it
    fdot = fdot + (1.0 / 3.0) * (500.0 - fdot)
    k = 5000.0 + 40.0 * 21.5
    ldot = fdot / k - 0.006 * 1.7
    ffw = (ldot - lb) - k * ldot
    va = d.dsc_law(gl, setpoint(25.0, lb=lb), meas(21.5, 1.7), xl, DT)
    vb = d.dsc_law(gh, setpoint(25.0, ffw=ffw), meas(21.5, 1.7), xh, DT)
    assert va == pytest.approx(vb, rel=1e-12)
    assert xl[d.X_FDOT] == pytest.approx(fdot, rel=1e-12)
    # no filter (T_F = 0): the raw difference
    g0, x0 = gains(LOCAL=1.0, TF=0.0), np.zeros(ll.X)
    d.dsc_law(g0, setpoint(25.0, lb=lb), meas(20.0, 1.5), x0, DT)
    d.dsc_law(g0, setpoint(25.0, lb=lb), meas(21.0, 1.5), x0, DT)
    assert x0[d.X_FDOT] == pytest.approx(1000.0, rel=1e-12)


def test_phi1_extrapolated_with_the_host_rate():
    ge, gp = gains(EXTRAP=1.0), gains()
    xe, xp = np.zeros(ll.X), np.zeros(ll.X)
    ticks = [  # (phi1, seq, meas) ; the extrapolated law adds rate * time since the command's first tick
        (25.0, 0.0, (20.0, 1.5), 0.0),
        (25.0, 0.0, (20.5, 1.4), 100.0 * DT),
        (25.0, 0.0, (20.7, 1.2), 100.0 * 2 * DT),
        (26.0, 1.0, (21.0, 1.0), 0.0),            # a new command: its age starts again
        (26.0, 1.0, (21.1, 0.9), 100.0 * DT),
    ]
    for phi1, seq, (f, thd), extra in ticks:
        a = d.dsc_law(ge, setpoint(phi1, ffw=2.0, rate=100.0, seq=seq), meas(f, thd), xe, DT)
        b = d.dsc_law(gp, setpoint(phi1 + extra, ffw=2.0, seq=seq), meas(f, thd), xp, DT)
        assert a == pytest.approx(b, rel=1e-12)


@pytest.mark.parametrize("deriv", [0.0, 1.0])
def test_backstepping_ticks_by_hand(deriv):
    g, x = gains(MU1=0.0, MU2=0.0, DERIV=deriv), np.zeros(ll.X)
    a = DT / (0.002 + DT)                         # the derivative filter
    p2dot = 0.0
    s2_prev = 0.0
    for phi1, f, thd, rate in ((25.0, 20.0, 1.5, 200.0), (27.0, 21.0, 1.3, 300.0)):
        k = 5000.0 + 40.0 * f
        g1 = k * 0.006
        z1 = f - phi1                                               # s1 = phi1
        s1dot = rate if deriv else 0.0                              # the host's d phi1/dt, or zero
        phi2 = (s1dot + 3.0 - 15.0 * z1) / g1
        if deriv:
            p2dot += a * ((phi2 - s2_prev) / DT - p2dot)
        s2dot = p2dot if deriv else 0.0
        want = (s2dot - g1 * z1 - 150.0 * (thd - phi2) - (-30.0 * thd - 0.2 * f)) / 50.0
        got = d.dsc_law(g, setpoint(phi1, ffw=3.0, rate=rate), meas(f, thd), x, DT)
        assert got == pytest.approx(want, rel=1e-12)
        s2_prev = phi2


def test_ecu_gains_are_the_motor_model_of_eq_4_35(sphere5):
    g = d.dsc_gains(sphere5, 15.0, 150.0, 0.01, 0.005, local_rate=False)
    # Table B.3 (RE-25, GP22HP): R_A 0.516 Ohm, c_M 11.5e-3 Nm/A, J_T 14.7e-7 kg m^2, r_G 128, c_F 0.59,
    # mu_v 1.5e-5 Nm s/rad, R_S 6 mm
    jt = 14.3e-7 + 0.4e-7
    np.testing.assert_allclose(g[:, d.G_G2], 11.5e-3 / (0.516 * jt * 128), rtol=1e-12)
    np.testing.assert_allclose(g[:, d.G_AV], -1.5e-5 / (128 * 0.59 * jt) - 11.5e-3 ** 2 / (0.516 * jt), rtol=1e-12)
    np.testing.assert_allclose(g[:, d.G_AF], -0.006 / (128 ** 2 * 0.59 * jt), rtol=1e-12)
    np.testing.assert_array_equal(g[:, ll.G_VLIM], 12.0)
    np.testing.assert_array_equal(g[:, ll.G_FMAX], 100.0)
    np.testing.assert_array_equal(g[:, d.G_K0], 5000.0)
    np.testing.assert_array_equal(g[:, d.G_RS], 0.006)
    np.testing.assert_array_equal(g[:, d.G_TF], 0.002)
    # the law then makes the reduced model's spindle acceleration the designed one (Eq. 6.52):
    # theta_ddot = s2' - g1 z1 - Lambda3 z2
    x = np.zeros(ll.X)
    f, thd = 20.0, 1.5
    v = d.dsc_law(g[0], setpoint(25.0, ffw=3.0), meas(f, thd), x, DT)
    mu = sphere5.muscles[0]
    k = 5000.0
    z1 = f - 25.0
    phi2 = (3.0 - 15.0 * z1) / (k * 0.006)
    s2 = phi2 * (1.0 - math.exp(-DT / 0.005))
    want = phi2 / 0.005 - k * 0.006 * z1 - 150.0 * (thd - s2)
    assert mu.actuator.gear_efficiency == 0.59 and mu.spindle_radius == 0.006
    got = theta_ddot_eq_4_35(thd, f, v)
    assert got == pytest.approx(want, rel=1e-9)
    assert np.all(g[:, d.G_LOCAL] == 0.0)
    gl = d.dsc_gains(sphere5, [15.0, 14.0, 13.0, 12.0, 11.0], 150.0, 0.02, 0.004, extrapolate=True, derivatives=True)
    np.testing.assert_array_equal(gl[:, d.G_LAMBDA2], [15.0, 14.0, 13.0, 12.0, 11.0])
    np.testing.assert_array_equal(gl[:, d.G_LAMBDA3], 150.0)
    np.testing.assert_array_equal(gl[:, d.G_MU1], 0.02)
    np.testing.assert_array_equal(gl[:, d.G_MU2], 0.004)
    assert np.all(gl[:, d.G_LOCAL] == 1.0) and np.all(gl[:, d.G_EXTRAP] == 1.0) and np.all(gl[:, d.G_DERIV] == 1.0)
