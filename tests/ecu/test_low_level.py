"""The ECU laws of msk.ecu.low_level (Eq. 5.5, 5.8, 5.14-5.16, Section 5.1.1) called with hand-picked
arrays; every expected voltage is worked out by hand in the comment next to it."""

from __future__ import annotations

import numpy as np
import pytest

from msk.ecu import dsc_ecu
from msk.ecu import low_level as ll


def gains(**slots):
    g = np.zeros(ll.G)
    g[ll.G_VLIM] = 24.0
    g[ll.G_FMIN], g[ll.G_FMAX] = 1.0, 50.0
    for k, v in slots.items():
        g[getattr(ll, k)] = v
    return g


def meas(theta=1.0, theta_dot=2.0, current=0.3, force=10.0):
    m = np.zeros(ll.M)
    m[ll.M_THETA], m[ll.M_THETA_DOT], m[ll.M_CURRENT], m[ll.M_FORCE] = theta, theta_dot, current, force
    return m


def sp(ref):
    s = np.zeros(ll.S)
    s[ll.S_REF] = ref
    return s


SS = dict(G_K0=2.0, G_K1=3.0, G_K2=0.5, G_V=0.7)


@pytest.mark.parametrize(("f_ref", "volts"), [
    (20.0, -(2.0 * 0.3 + 3.0 * 2.0 + 0.5 * 10.0) + 0.7 * 20.0),   # -11.6 + 14 = 2.4 V
    (80.0, -11.6 + 0.7 * 50.0),                                  # f_ref clamped to f_max = 50 N: 23.4 V
    (-5.0, -11.6 + 0.7 * 1.0),                                   # clamped to f_min = 1 N: -10.9 V
])
def test_force_ss_law(f_ref, volts):
    x = np.zeros(ll.X)
    v = ll.force_ss_law(gains(**SS), sp(f_ref), meas(), x, 1e-3)
    assert v == pytest.approx(volts, rel=1e-12)
    assert ll.ecu_law(ll.MODE_FORCE_SS, gains(**SS), sp(f_ref), meas(), x, 1e-3) == pytest.approx(volts)


def test_force_pd_law_derivative_on_the_measurement():
    g = gains(G_FFW=0.1, G_PD_KP=0.5, G_PD_KD=0.02)
    x = np.zeros(ll.X)
    # first tick: no derivative yet: 0.1 * 20 + 0.5 * (20 - 10) = 7 V
    assert ll.force_pd_law(g, sp(20.0), meas(force=10.0), x, 1e-3) == pytest.approx(7.0, rel=1e-12)
    assert x[ll.X_PREV_ERR] == 10.0 and x[ll.X_INIT] == 1.0
    # second tick, f = 12 N: df/dt = 2 N / 1 ms = 2000 N/s: 2 + 0.5 * 8 - 0.02 * 2000 = -34 V
    assert ll.force_pd_law(g, sp(20.0), meas(force=12.0), x, 1e-3) == pytest.approx(-34.0, rel=1e-12)
    # the reference clamp: f_ref 70 -> 50 N, f = 12 N again (df = 0): 0.1 * 50 + 0.5 * 38 = 24 V
    assert ll.force_pd_law(g, sp(70.0), meas(force=12.0), x, 1e-3) == pytest.approx(24.0, rel=1e-12)
    # clamped to the voltage limit through ecu_law: 0.1 * 50 + 0.5 * 38 = 24 V, limit 20 V
    g[ll.G_VLIM] = 20.0
    assert ll.ecu_law(ll.MODE_FORCE_PD, g, sp(70.0), meas(force=12.0), x, 1e-3) == 20.0


def test_position_law():
    g = gains(G_POS_KP=4.0, G_POS_KD=0.2, G_FFW=0.1)
    # 4 (1.5 - 1.0) - 0.2 * 2 + 0.1 * 10 = 2 - 0.4 + 1 = 2.6 V
    v = ll.position_law(g, sp(1.5), meas(theta=1.0, theta_dot=2.0, force=10.0), np.zeros(ll.X), 1e-3)
    assert v == pytest.approx(2.6, rel=1e-12)
    # theta above the reference, moving backwards: 4 (0.2 - 0.5) - 0.2 (-3) + 0.1 * 4 = -1.2 + 0.6 + 0.4 = -0.2 V
    v = ll.ecu_law(ll.MODE_POSITION, g, sp(0.2), meas(theta=0.5, theta_dot=-3.0, force=4.0), np.zeros(ll.X), 1e-3)
    assert v == pytest.approx(-0.2, rel=1e-12)


def test_ecu_law_modes_and_voltage_clamp():
    g = gains(**SS)
    x = np.zeros(ll.X)
    assert ll.ecu_law(ll.MODE_VOLTAGE, g, sp(5.5), meas(), x, 1e-3) == 5.5
    assert ll.ecu_law(ll.MODE_VOLTAGE, g, sp(30.0), meas(), x, 1e-3) == 24.0
    assert ll.ecu_law(ll.MODE_VOLTAGE, g, sp(-30.0), meas(), x, 1e-3) == -24.0
    assert ll.ecu_law(ll.MODE_OFF, g, sp(5.0), meas(), x, 1e-3) == 0.0
    assert ll.ecu_law(ll.MODE_VOLTAGE, g, sp(np.nan), meas(), x, 1e-3) == 0.0


def test_ecu_law_dispatches_dsc():
    g = np.zeros(ll.G)
    g[ll.G_VLIM] = 1e6
    for slot, val in ((dsc_ecu.G_MU1, 0.01), (dsc_ecu.G_MU2, 0.005), (dsc_ecu.G_LAMBDA2, 15.0),
                      (dsc_ecu.G_LAMBDA3, 150.0), (dsc_ecu.G_K0, 5000.0), (dsc_ecu.G_RS, 0.006),
                      (dsc_ecu.G_G2, 50.0), (dsc_ecu.G_AV, -30.0), (dsc_ecu.G_AF, -0.2)):
        g[slot] = val
    s = sp(20.0)
    x1, x2 = np.zeros(ll.X), np.zeros(ll.X)
    a = ll.ecu_law(ll.MODE_DSC, g, s, meas(), x1, 1e-3)
    b = dsc_ecu.dsc_law(g, s, meas(), x2, 1e-3)
    assert a == b and a != 0.0
