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

# ---- modes -------------------------------------------------------------------------------------------
MODE_OFF = 0          # motor off (0 V)
MODE_VOLTAGE = 1      # open loop: v_A = setpoint[0]
MODE_FORCE_SS = 2     # state-space force control (Section 5.1.2): v_A = -k x + V f_ref, x = (i_A, theta_dot, f)
MODE_FORCE_PD = 3     # PD force control with the feed-forward of Eq. 5.5
MODE_POSITION = 4     # actuator position PD with the feed-forward of Eq. 5.5 (Section 5.1.1, Fig. 5.1b)
MODE_DSC = 5          # dynamic surface control phi_2, phi_3 with filters (Section 6.2); mu -> 0: backstepping

MODE_NAMES = {MODE_OFF: "off", MODE_VOLTAGE: "voltage", MODE_FORCE_SS: "force-ss", MODE_FORCE_PD: "force-pd",
              MODE_POSITION: "position", MODE_DSC: "dsc"}

# ---- array layouts -------------------------------------------------------------------------------------
G = 32  # gains per muscle
G_K0, G_K1, G_K2, G_V = 0, 1, 2, 3          # state-space force gains k (3) and pre-filter V
G_PD_KP, G_PD_KD = 4, 5                     # PD force gains [V/N], [V s/N]
G_FFW = 6                                   # Eq. 5.5 feed-forward coefficient R_A R_S / (c_M c_F r_G) [V/N]
G_POS_KP, G_POS_KD = 7, 8                   # position PD gains [V/rad], [V s/rad]
G_VLIM = 9                                  # voltage limit [V]
G_FMIN, G_FMAX = 10, 11                     # force reference clamp [N]
# 12..31: free for the high-level controllers' own low-level parts (e.g. DSC, see msk.control.dsc_ecu)
G_USER = 12

S = 8  # setpoint entries per muscle
S_REF = 0   # force reference [N] (force modes) or spindle angle reference [rad] (position mode) or voltage
# 1..7: law-specific (feed-forward terms etc.)

M = 4  # measurements per muscle
M_THETA, M_THETA_DOT, M_CURRENT, M_FORCE = 0, 1, 2, 3

X = 8  # law state per muscle
X_PREV_ERR = 0   # previous error / measurement of the PD law
X_INIT = 7  # 0 until the law ran once since it was (re)configured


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


@njit(cache=True)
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


def ecu_gains(robot, gain_set=None):  # type: ignore[no-untyped-def]
    """The (m x G) ECU gain array of a :class:`msk.control.gains.GainSet` (default: the robot's defaults,
    :func:`msk.control.gains.default_gains`), with each muscle's force limits and voltage limit."""
    if gain_set is None:
        from msk.control.gains import default_gains

        gain_set = default_gains(robot)
    if gain_set.names != robot.muscle_names:
        from msk.errors import InputError

        raise InputError(f"the gains are for muscles {', '.join(gain_set.names)}, the robot {robot.name} has "
                         f"{', '.join(robot.muscle_names)}")
    m = len(robot.muscles)
    g = np.zeros((m, G))
    g[:, G_K0:G_K2 + 1] = gain_set.k
    g[:, G_V] = gain_set.V
    g[:, G_PD_KP] = gain_set.pd_kp
    g[:, G_PD_KD] = gain_set.pd_kd
    g[:, G_FFW] = gain_set.pd_ff
    g[:, G_POS_KP] = gain_set.position_kp
    g[:, G_POS_KD] = gain_set.position_kd
    g[:, G_VLIM] = [mu.actuator.voltage_limit for mu in robot.muscles]
    g[:, G_FMIN] = 0.0
    g[:, G_FMAX] = [mu.force_max for mu in robot.muscles]
    return g


# The DSC/backstepping law lives in its own file; imported last because it uses this module's layouts.
from msk.control.dsc_ecu import dsc_law  # noqa: E402
