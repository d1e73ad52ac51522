"""Low-level (ECU) control laws, compiled: what each muscle's ECU runs at 1 kHz in its On state (Fig. B.1).

One law per mode, all with the same shape so that the emulated ECUs of the simulator (and the CAN ECU
emulation) run them unchanged:

    voltage = ecu_law(mode, gains[i], setpoint[i], meas[i], state[i], dt)

* ``gains`` (G,) per muscle, configured once (the MuscleInitMsg parameters), layout ``G_*`` below;
* ``setpoint`` (S,) per muscle, sent by the host every high-level period, layout ``S_*``;
* ``meas`` (M,) per muscle, the ECU's own sensors this tick: spindle angle theta [rad] (encoder),
  its rate theta_dot [rad/s] (encoder difference), motor current i_A [A], force f [N];
* ``state`` (X,) per muscle, the law's memory (filters, previous values), updated in place.

The returned voltage is clamped to the actuator's voltage limit ``gains[G_VLIM]``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from msk.ecu.dsc_ecu import dsc_law
from msk.ecu.layout import (  # noqa: F401  (re-exported: the layout is part of the laws' interface)
    G_FFW,
    G_FMAX,
    G_FMIN,
    G_K0,
    G_K1,
    G_K2,
    G_PD_KD,
    G_PD_KP,
    G_POS_KD,
    G_POS_KP,
    G_USER,
    G_V,
    G_VLIM,
    M_CURRENT,
    M_FORCE,
    M_THETA,
    M_THETA_DOT,
    MODE_DSC,
    MODE_FORCE_PD,
    MODE_FORCE_SS,
    MODE_NAMES,
    MODE_OFF,
    MODE_POSITION,
    MODE_VOLTAGE,
    S_REF,
    X_INIT,
    X_PREV_ERR,
    G,
    M,
    S,
    X,
)


@njit(cache=True)
def _clamp(v: float, lim: float) -> float:
    if v > lim:
        return lim
    if v < -lim:
        return -lim
    return v


@njit(cache=True)
def force_ss_law(gains, setpoint, meas, state, dt):  # type: ignore[no-untyped-def]
    """State-space force control with pre-filter (Eq. 5.8, 5.14-5.16, discrete gains of Eq. 5.13):
    v_A = -k^T x + V f_ref with x = (i_A [A], theta_dot [rad/s], f [N]); returns v_A [V]."""
    f_ref = min(max(setpoint[S_REF], gains[G_FMIN]), gains[G_FMAX])
    return (-(gains[G_K0] * meas[M_CURRENT] + gains[G_K1] * meas[M_THETA_DOT] + gains[G_K2] * meas[M_FORCE])
            + gains[G_V] * f_ref)


@njit(cache=True)
def force_pd_law(gains, setpoint, meas, state, dt):  # type: ignore[no-untyped-def]
    """PD force control with the steady-state feed-forward of Eq. 5.5 (Fig. 5.3a):
    v_A = FFW(f_ref) + k_p e - k_d df/dt, e = f_ref - f [N], FFW = R_A R_S f_ref / (c_M c_F r_G) [V].
    The derivative acts on the measured force (no kick on reference steps), as msk tune-force designs it."""
    f_ref = min(max(setpoint[S_REF], gains[G_FMIN]), gains[G_FMAX])
    f = meas[M_FORCE]
    df = 0.0 if state[X_INIT] == 0.0 else (f - state[X_PREV_ERR]) / dt
    state[X_PREV_ERR] = f
    state[X_INIT] = 1.0
    return gains[G_FFW] * f_ref + gains[G_PD_KP] * (f_ref - f) - gains[G_PD_KD] * df


@njit(cache=True)
def position_law(gains, setpoint, meas, state, dt):  # type: ignore[no-untyped-def]
    """Actuator position PD with disturbance feed-forward (Section 5.1.1, Fig. 5.1b, Eq. 5.5):
    v_A = k_p (theta_ref - theta) - k_d theta_dot + R_A R_S f / (c_M c_F r_G); angles [rad], v_A [V]."""
    e = setpoint[S_REF] - meas[M_THETA]
    return gains[G_POS_KP] * e - gains[G_POS_KD] * meas[M_THETA_DOT] + gains[G_FFW] * meas[M_FORCE]


@njit(cache=True, inline="always")
def ecu_law(mode, gains, setpoint, meas, state, dt):  # type: ignore[no-untyped-def]
    """Run the low-level law of ``mode`` for one muscle and one ECU tick of ``dt`` [s]; returns v_A [V],
    clamped to the voltage limit."""
    if mode == MODE_FORCE_SS:
        v = force_ss_law(gains, setpoint, meas, state, dt)
    elif mode == MODE_FORCE_PD:
        v = force_pd_law(gains, setpoint, meas, state, dt)
    elif mode == MODE_POSITION:
        v = position_law(gains, setpoint, meas, state, dt)
    elif mode == MODE_DSC:
        v = dsc_law(gains, setpoint, meas, state, dt)
    elif mode == MODE_VOLTAGE:
        v = setpoint[S_REF]
    else:
        v = 0.0
    if not np.isfinite(v):
        return 0.0
    return _clamp(v, gains[G_VLIM])
