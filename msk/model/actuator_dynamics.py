"""Time stepping of one muscle actuator: DC motor + gearbox + spindle (thesis Eq. 4.18-4.28, 4.33, 4.35).

The kernel :func:`actuator_step` advances the actuator state ``(i_A, theta, theta_dot)`` by one time step
``dt`` [s] under an armature voltage ``v_A`` [V] and a load force ``f`` [N] on the spindle, both held
constant over the step (the actuator torque is ``tau_act = R_S f``, Eq. 4.28).  It is compiled with numba
(``@njit(cache=True)``) and takes scalars only, so the simulator can call it per muscle from its own
compiled loop; :func:`actuator_params` collects the scalar parameters of a robot.toml muscle.

Models
------
``full_model = True``: the motor with inductance, Eq. 4.25 with ``tau_act = R_S f``::

    d/dt [i_A, theta_dot] = [[-R_A/L_A,      -c_M r_G/L_A       ],  [i_A      ]   [ v_A / L_A              ]
                             [c_M/(r_G J_T), -mu_v/(c_F r_G J_T)]] . [theta_dot] + [ -R_S f/(c_F r_G^2 J_T) ]
    d/dt theta = theta_dot

``full_model = False``: the reduced model without inductance, Eq. 4.35 (the current is algebraic,
``i_A = (v_A - c_M r_G theta_dot) / R_A``)::

    theta_ddot = (-mu_v/(r_G c_F J_T) - c_M^2/(R_A J_T)) theta_dot
                 - R_S f/(r_G^2 c_F J_T) + c_M v_A/(R_A J_T r_G)

Gearbox efficiency (Eq. 4.26): ``c_F = c_FF`` while the motor drives the load (``i_A theta_dot > 0``) and
``1/c_FF`` while the load drives the motor (``i_A theta_dot < 0``); ``c_FF`` at ``i_A theta_dot = 0`` (a
stalled motor holding a load, the case of Eq. 5.5).

Integration scheme
------------------
With ``c_F`` evaluated at the start of the step, the model is linear with constant inputs over the step,
and the kernel uses its *exact* solution: the closed-form exponential of the 2x2 (full model) or 1x1
(reduced model) system matrix, and the exact integral of ``theta_dot`` for ``theta``.  This is the
zero-order-hold solution; it is exact for held inputs, unconditionally stable and L-stable (the 60 us
electrical mode decays as ``exp(-dt R_A/L_A)``, i.e. to ~1e-7 in one 1 ms step, where explicit Euler
would diverge).  The only approximations are that ``c_F`` switches at step boundaries (a sign change of
``i_A theta_dot`` inside a step takes effect at the next step) and that ``f`` is held: callers that let
``f`` depend on ``theta`` (a spring) re-evaluate it between steps, explicitly.  Near a stall under load the
switching of ``c_F`` makes ``theta_dot`` chatter around zero by a small amount, as the model of Eq. 4.26
itself does.  Voltage saturation is not part of the kernel: the ECU (the caller) clamps ``v_A``.
"""

from __future__ import annotations

import math

import numba

from msk.model.actuator import Actuator


@numba.njit(cache=True)
def gearbox_efficiency(c_FF: float, i_A: float, theta_dot: float) -> float:
    """c_F of Eq. 4.26: c_FF if i_A theta_dot >= 0 (motor drives, or stalled), 1/c_FF if i_A theta_dot < 0."""
    if i_A * theta_dot < 0.0:
        return 1.0 / c_FF
    return c_FF


@numba.njit(cache=True)
def _expm2(a11: float, a12: float, a21: float, a22: float, t: float) -> tuple[float, float, float, float]:
    """exp(A t) of a real 2x2 matrix, in closed form and without overflow for stiff, well-separated modes."""
    m = 0.5 * (a11 + a22)
    det = a11 * a22 - a12 * a21
    disc = m * m - det
    if disc > 0.0:
        d = math.sqrt(disc)
        if d * t > 0.5:
            # distinct real eigenvalues l1 > l2: exp(At) = (e1 (A - l2 I) - e2 (A - l1 I)) / (l1 - l2)
            l1 = m + d
            l2 = m - d
            e1 = math.exp(l1 * t)
            e2 = math.exp(l2 * t)
            s = 1.0 / (2.0 * d)
            c0 = (e2 * l1 - e1 * l2) * s
            c1 = (e1 - e2) * s
            return c0 + c1 * a11, c1 * a12, c1 * a21, c0 + c1 * a22
        x = d * t
        c = math.cosh(x)
        sh = t * (math.sinh(x) / x if x > 1e-8 else 1.0)
    elif disc < 0.0:
        w = math.sqrt(-disc)
        x = w * t
        c = math.cos(x)
        sh = t * (math.sin(x) / x if x > 1e-8 else 1.0)
    else:
        c = 1.0
        sh = t
    em = math.exp(m * t)
    # exp(At) = e^{mt} (c I + sh (A - m I))
    return (em * (c + sh * (a11 - m)), em * sh * a12, em * sh * a21, em * (c + sh * (a22 - m)))


@numba.njit(cache=True, inline="always")
def actuator_step(R_A: float, L_A: float, c_M: float, J_T: float, r_G: float, c_FF: float, mu_v: float,
                  R_S: float, full_model: bool, i_A: float, theta: float, theta_dot: float, v_A: float,
                  f: float, dt: float) -> tuple[float, float, float]:
    """Advance one actuator by ``dt`` [s] under held voltage ``v_A`` [V] and held load force ``f`` [N].

    Parameters: R_A [Ohm], L_A [H], c_M [Nm/A], J_T = J_M + J_G [kg m^2], r_G [-], c_FF (forward gearbox
    efficiency) [-], mu_v [Nm s/rad], spindle radius R_S [m]; ``full_model`` selects Eq. 4.25/4.33 (with
    inductance) or Eq. 4.35 (without; ``i_A`` is then algebraic and the input ``i_A`` is ignored).
    State: current i_A [A], spindle angle theta [rad], spindle velocity theta_dot [rad/s].
    Returns the state ``(i_A, theta, theta_dot)`` at ``t + dt`` (exact solution with c_F of Eq. 4.26 taken
    at the start of the step; see the module docstring).
    """
    if full_model:
        c_F = gearbox_efficiency(c_FF, i_A, theta_dot)
        a11 = -R_A / L_A
        a12 = -c_M * r_G / L_A
        a21 = c_M / (r_G * J_T)
        a22 = -mu_v / (c_F * r_G * J_T)
        u1 = v_A / L_A
        u2 = -R_S * f / (c_F * r_G * r_G * J_T)
        det = a11 * a22 - a12 * a21  # > 0 for c_M > 0
        # steady state of the held inputs: x_ss = -A^-1 u
        i_ss = -(a22 * u1 - a12 * u2) / det
        w_ss = -(-a21 * u1 + a11 * u2) / det
        e11, e12, e21, e22 = _expm2(a11, a12, a21, a22, dt)
        di0 = i_A - i_ss
        dw0 = theta_dot - w_ss
        i1 = i_ss + e11 * di0 + e12 * dw0
        w1 = w_ss + e21 * di0 + e22 * dw0
        # integral of x over the step: x_ss dt + A^-1 (x(dt) - x(0))
        theta1 = theta + w_ss * dt + (-a21 * (i1 - i_A) + a11 * (w1 - theta_dot)) / det
        return i1, theta1, w1
    i0 = (v_A - c_M * r_G * theta_dot) / R_A
    c_F = gearbox_efficiency(c_FF, i0, theta_dot)
    alpha = -mu_v / (r_G * c_F * J_T) - c_M * c_M / (R_A * J_T)
    u = -R_S * f / (r_G * r_G * c_F * J_T) + c_M * v_A / (R_A * J_T * r_G)
    w_ss = -u / alpha
    w1 = w_ss + math.exp(alpha * dt) * (theta_dot - w_ss)
    theta1 = theta + w_ss * dt + (w1 - theta_dot) / alpha
    i1 = (v_A - c_M * r_G * w1) / R_A
    return i1, theta1, w1


@numba.njit(cache=True)
def actuator_derivatives(R_A: float, L_A: float, c_M: float, J_T: float, r_G: float, c_FF: float, mu_v: float,
                         R_S: float, i_A: float, theta_dot: float, v_A: float,
                         f: float) -> tuple[float, float, float]:
    """Right-hand side of the full model (Eq. 4.25, 4.26, 4.28): ``(di_A/dt, dtheta/dt, dtheta_dot/dt)``."""
    c_F = gearbox_efficiency(c_FF, i_A, theta_dot)
    di = (v_A - R_A * i_A - c_M * r_G * theta_dot) / L_A
    dw = c_M * i_A / (r_G * J_T) - mu_v * theta_dot / (c_F * r_G * J_T) - R_S * f / (c_F * r_G * r_G * J_T)
    return di, theta_dot, dw


def actuator_params(act: Actuator, spindle_radius: float) -> tuple[float, ...]:
    """The scalar parameters ``(R_A, L_A, c_M, J_T, r_G, c_FF, mu_v, R_S)`` of :func:`actuator_step`."""
    return (float(act.resistance), float(act.inductance), float(act.torque_constant),
            float(act.total_inertia), float(act.gear_ratio), float(act.gear_efficiency),
            float(act.viscous_friction), float(spindle_radius))


def stall_current(act: Actuator, spindle_radius: float, force: float) -> float:
    """Current [A] that holds ``force`` [N] at rest: i_A = R_S f / (c_M c_FF r_G) (the current of Eq. 5.5)."""
    return float(spindle_radius * force / (act.torque_constant * act.gear_efficiency * act.gear_ratio))


def steady_velocity(act: Actuator, spindle_radius: float, voltage: float, force: float) -> float:
    """Steady spindle velocity [rad/s] under constant ``voltage`` [V] and load ``force`` [N] while the motor
    drives the load (c_F = c_FF; valid when the result and the current are both positive).  Setting
    ``theta_ddot = 0`` in Eq. 4.35:
    theta_dot = (c_M v_A/(R_A J_T r_G) - R_S f/(r_G^2 c_F J_T)) / (mu_v/(r_G c_F J_T) + c_M^2/(R_A J_T))."""
    jt, rg, cm = act.total_inertia, act.gear_ratio, act.torque_constant
    ra, cf = act.resistance, act.gear_efficiency
    num = cm * voltage / (ra * jt * rg) - spindle_radius * force / (rg * rg * cf * jt)
    den = act.viscous_friction / (rg * cf * jt) + cm * cm / (ra * jt)
    return float(num / den)


__all__ = ["actuator_derivatives", "actuator_params", "actuator_step", "gearbox_efficiency", "stall_current",
           "steady_velocity"]
