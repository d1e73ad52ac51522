"""The low-level part of backstepping and dynamic surface control, as each muscle's ECU runs it at 1 kHz
(Sections 6.1.2-6.1.3 and 6.2; the phi_2, phi_3 of Eq. 6.32, 6.38 / 6.50, 6.52 with the filters of
Eq. 6.45-6.47).

Per muscle, with the host's phi_1 [N] (the filtered force reference of the skeleton level):

    s1' = (phi_1 - s1) / mu_1                                   (Eq. 6.45, 6.47)
    z1  = f - s1                                                (Eq. 6.46)
    phi_2 = g1^-1 [ s1' + L r - Lambda_2 z1 - f1 ]              (Eq. 6.50)   g1 = K(f) R_S, f1 = K(f) l_dot
    s2' = (phi_2 - s2) / mu_2
    z2  = theta_dot - s2
    phi_3 = g2^-1 [ s2' - g1 z1 - Lambda_3 z2 - f2 ]             (Eq. 6.52)   v_A = phi_3
    g2 = c_M / (R_A J_T r_G),  f2 = (-mu_v/(r_G c_F J_T) - c_M^2/(R_A J_T)) theta_dot - R_S f/(r_G^2 c_F J_T)

Backstepping (Section 6.1.4) is the same law with mu -> 0: s_i = phi_i and the controller derivatives
set to zero, as the thesis did ("the two controller derivatives were set to zero").

The host sends the feed-forward of Eq. 6.44, FFW = L r - f1, in one of two forms:

* ``local_rate = 0``: FFW itself (``setpoint[S_FFW]``), held for the whole host period;
* ``local_rate = 1`` (default): the ECU refreshes what it can measure at 1 kHz (the hint of the issue and
  Section 6.1.4's distribution argument): the muscle's length rate from its own force and spindle rate,
  l_dot = f_dot / K(f) - R_S theta_dot (Eq. 4.32 solved for l_dot, f_dot by a filtered difference), so that
  f1 = K(f) l_dot and L r = l_dot - L (v_d + Lambda_1 dq); the host sends only L (v_d + Lambda_1 dq)
  (``setpoint[S_LB]``), which changes slowly.

Units: forces [N], rates [N/s], angles [rad], voltages [V].
"""

from __future__ import annotations

import numpy as np
from numba import njit

from msk.ecu import layout as ll
from msk.ecu.layout import G_USER, M_FORCE, M_THETA_DOT, S_REF, X_INIT

# gains (slots after G_USER)
G_MU1, G_MU2, G_LAMBDA2, G_LAMBDA3, G_K0, G_KB, G_RS, G_G2, G_AV, G_AF, G_LOCAL, G_TF, G_EXTRAP, G_DERIV = (
    G_USER + i for i in range(14))
# setpoints
S_LB = 1      # L (v_d + Lambda_1 dq) [m/s] (local_rate = 1)
S_FFW = 2     # L r - f1 [mixed, Eq. 6.44] (local_rate = 0)
S_RATE = 3    # d phi_1 / dt estimate [N/s], for extrapolation between host updates
S_SEQ = 4     # host period counter: a new value marks a new host command
# state
X_S1, X_S2, X_FPREV, X_FDOT, X_SEQ, X_AGE, X_P2DOT = 0, 1, 2, 3, 4, 5, 6


@njit(cache=True)
def dsc_law(gains, setpoint, meas, state, dt):  # type: ignore[no-untyped-def]
    """phi_2 and phi_3 of DSC (Eq. 6.50, 6.52) or of backstepping (mu = 0); returns v_A [V]."""
    f = meas[M_FORCE]
    thd = meas[M_THETA_DOT]
    mu1, mu2 = gains[G_MU1], gains[G_MU2]
    k = gains[G_K0] + gains[G_KB] * max(f, 0.0)          # K(f), Eq. 6.27
    rs = gains[G_RS]
    g1 = k * rs
    if state[X_INIT] == 0.0:
        state[X_S1] = setpoint[S_REF]
        state[X_S2] = 0.0
        state[X_FPREV] = f
        state[X_FDOT] = 0.0
        state[X_SEQ] = setpoint[S_SEQ]
        state[X_AGE] = 0.0
        state[X_INIT] = 1.0
    # time since the host's latest command (for the optional extrapolation of phi_1)
    if setpoint[S_SEQ] != state[X_SEQ]:
        state[X_SEQ] = setpoint[S_SEQ]
        state[X_AGE] = 0.0
    phi1 = setpoint[S_REF] + gains[G_EXTRAP] * setpoint[S_RATE] * state[X_AGE]
    state[X_AGE] += dt
    # the muscle's length rate from the ECU's own sensors (Eq. 4.32 solved for l_dot)
    fdot_raw = (f - state[X_FPREV]) / dt
    state[X_FPREV] = f
    tf = gains[G_TF]
    a = dt / (tf + dt) if tf > 0.0 else 1.0
    state[X_FDOT] += a * (fdot_raw - state[X_FDOT])
    if gains[G_LOCAL] != 0.0:
        ldot = state[X_FDOT] / k - rs * thd
        ffw = (ldot - setpoint[S_LB]) - k * ldot
    else:
        ffw = setpoint[S_FFW]
    # first filter (exact discretisation of Eq. 6.45 over dt), its derivative by Eq. 6.47
    if mu1 > 0.0:
        s1dot = (phi1 - state[X_S1]) / mu1
        state[X_S1] += (1.0 - np.exp(-dt / mu1)) * (phi1 - state[X_S1])
    else:
        state[X_S1] = phi1
        # backstepping: the derivative of phi_1, set to zero (Section 6.1.4) or the host's estimate
        s1dot = setpoint[S_RATE] if gains[G_DERIV] != 0.0 else 0.0
    z1 = f - state[X_S1]
    phi2 = (s1dot + ffw - gains[G_LAMBDA2] * z1) / g1
    if mu2 > 0.0:
        s2dot = (phi2 - state[X_S2]) / mu2
        state[X_S2] += (1.0 - np.exp(-dt / mu2)) * (phi2 - state[X_S2])
    else:
        if gains[G_DERIV] != 0.0:
            # numerical derivative of phi_2 at the ECU rate, low-pass filtered with time constant G_TF
            d2 = (phi2 - state[X_S2]) / dt
            state[X_P2DOT] += a * (d2 - state[X_P2DOT])
            s2dot = state[X_P2DOT]
        else:
            s2dot = 0.0
        state[X_S2] = phi2
    z2 = thd - state[X_S2]
    f2 = gains[G_AV] * thd + gains[G_AF] * f
    return (s2dot - g1 * z1 - gains[G_LAMBDA3] * z2 - f2) / gains[G_G2]


def dsc_gains(robot, lambda2, lambda3, mu1, mu2, local_rate: bool = True, force_rate_filter: float = 0.002,
              extrapolate: bool = True, derivatives: bool = False):  # type: ignore[no-untyped-def]
    """The (m x G) ECU gains of the DSC/backstepping law for ``robot``: ``lambda2``, ``lambda3`` [1/s] and
    ``mu1``, ``mu2`` [s] per muscle (mu = 0: backstepping), the motor constants of Eq. 6.36 from robot.toml.

    The flags default as the controllers' options do (:class:`msk.control.options.DscOptions`):
    ``local_rate`` and ``extrapolate`` on, ``derivatives`` off."""
    m = len(robot.muscles)
    g = np.zeros((m, ll.G))
    for i, mu in enumerate(robot.muscles):
        a = mu.actuator
        jt, rg, cm, ra, cf = a.total_inertia, a.gear_ratio, a.torque_constant, a.resistance, a.gear_efficiency
        g[i, G_MU1] = np.broadcast_to(mu1, (m,))[i]
        g[i, G_MU2] = np.broadcast_to(mu2, (m,))[i]
        g[i, G_LAMBDA2] = np.broadcast_to(lambda2, (m,))[i]
        g[i, G_LAMBDA3] = np.broadcast_to(lambda3, (m,))[i]
        g[i, G_K0] = mu.spring.stiffness
        g[i, G_KB] = mu.spring.hardening
        g[i, G_RS] = mu.spindle_radius
        g[i, G_G2] = cm / (ra * jt * rg)
        g[i, G_AV] = -a.viscous_friction / (rg * cf * jt) - cm * cm / (ra * jt)
        g[i, G_AF] = -mu.spindle_radius / (rg * rg * cf * jt)
        g[i, G_LOCAL] = 1.0 if local_rate else 0.0
        g[i, G_TF] = force_rate_filter
        g[i, G_EXTRAP] = 1.0 if extrapolate else 0.0
        g[i, G_DERIV] = 1.0 if derivatives else 0.0
        g[i, ll.G_VLIM] = a.voltage_limit
        g[i, ll.G_FMAX] = mu.force_max
    return g
