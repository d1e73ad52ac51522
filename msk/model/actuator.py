"""DC motor + gearbox + spindle actuators and the linear muscle model (thesis Section 4.2).

States of one muscle (Eq. 4.33): motor current ``i_A`` [A], spindle (actuator)
velocity ``theta_dot`` [rad/s] and muscle force ``f`` [N]; input the armature
voltage ``v_A`` [V]; the muscle's length rate ``l_dot`` [m/s] is a disturbance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Actuator:
    """Parameters of a brushed DC motor with gearbox (Eq. 4.18-4.26, Table B.3).

    resistance R_A [Ohm], inductance L_A [H], torque_constant c_M [Nm/A] (= EMF constant, Eq. 4.19-4.20),
    rotor_inertia J_M and gear_inertia J_G [kg m^2] (at the motor shaft), gear_ratio r_G [-],
    gear_efficiency c_F [-] (forward efficiency c_FF of Eq. 4.26), viscous_friction mu_v [Nm s/rad]
    (at the motor shaft), voltage_limit [V].  ``source`` says where the figures come from.
    """

    name: str
    resistance: float
    inductance: float
    torque_constant: float
    rotor_inertia: float
    gear_inertia: float
    gear_ratio: float
    gear_efficiency: float
    viscous_friction: float
    voltage_limit: float
    source: str = ""

    @property
    def total_inertia(self) -> float:
        """J_T = J_M + J_G [kg m^2] (Eq. 4.25)."""
        return self.rotor_inertia + self.gear_inertia


def efficiency(act: Actuator, current: float | Array, theta_dot: float | Array) -> float | Array:
    """Gearbox efficiency factor c_F of Eq. 4.26: c_FF when the motor drives the load (i_A w > 0), 1/c_FF when
    the load drives the motor (i_A w < 0); c_FF at i_A w = 0."""
    cff = act.gear_efficiency
    return np.where(np.asarray(current) * np.asarray(theta_dot) < 0.0, 1.0 / cff, cff)


def muscle_state_space(act: Actuator, spindle_radius: float, stiffness: float,
                       c_f: float | None = None) -> tuple[Array, Array, Array]:
    """Linear muscle model of Eq. 4.33 / 5.6: d/dt [i_A, theta_dot, f] = A x + b v_A + g l_dot.

    ``spindle_radius`` R_S [m], ``stiffness`` K [N/m] (the local K(f) of Eq. 4.34 for a non-linear spring),
    ``c_f`` the gearbox efficiency factor (default: the forward efficiency c_FF).
    Returns ``(A (3x3), b (3,), g (3,))``.
    """
    cf = act.gear_efficiency if c_f is None else c_f
    ra, la, cm = act.resistance, act.inductance, act.torque_constant
    rg, jt, mu = act.gear_ratio, act.total_inertia, act.viscous_friction
    rs, k = spindle_radius, stiffness
    a = np.array([
        [-ra / la, -cm * rg / la, 0.0],
        [cm / (rg * jt), -mu / (cf * rg * jt), -rs / (cf * rg * rg * jt)],
        [0.0, k * rs, 0.0],
    ])
    b = np.array([1.0 / la, 0.0, 0.0])
    g = np.array([0.0, 0.0, k])
    return a, b, g


def holding_voltage(act: Actuator, spindle_radius: float, force: float | Array) -> float | Array:
    """Steady-state voltage that holds a force at rest, the feed-forward of Eq. 5.5 [V]:
    v_A(0) = R_A R_S f / (c_M c_F r_G)."""
    return act.resistance * spindle_radius * np.asarray(force) / (
        act.torque_constant * act.gear_efficiency * act.gear_ratio)
