"""Friction models of thesis Appendix A.5 and Section 7.1-7.2, and the presets of Table B.3.

* Joint friction: the extended Stribeck model of Eq. A.61, per joint velocity
  component (a spherical joint's three moving-frame components each get the
  same law).
* Muscle (tendon routing) friction: Coulomb friction proportional to the
  transmitted force (Eq. A.57 with f_n proportional to f, Section 6.1.4):
  |f_drive - f_load| = mu_c f, opposing the tendon's sliding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class JointFriction:
    """Extended Stribeck model (Eq. A.61).

    viscous f_v [Nm s/rad], epsilon [rad/s] (half width of the linear zone around zero),
    static f_s [Nm], coulomb f_c [Nm], stribeck_velocity v_s [rad/s], stribeck_exponent delta_s [-].
    Table B.3 gives no delta_s; msk uses 2 (the Gaussian Stribeck curve) by default.
    """

    viscous: float = 0.0
    epsilon: float = 1e-5
    static: float = 0.0
    coulomb: float = 0.0
    stribeck_velocity: float = 0.05
    stribeck_exponent: float = 2.0

    def torque(self, v: ArrayLike) -> Array:
        """Friction torque [Nm] opposing the joint velocity v [rad/s], Eq. A.61.

        |v| < epsilon: f_s v / epsilon (the linear transition of the extended model);
        otherwise sgn(v) (f_c + (f_s - f_c) exp(-|v/v_s|^delta_s)) + f_v v.
        """
        vv = np.asarray(v, dtype=float)
        a = np.abs(vv)
        strib = self.coulomb + (self.static - self.coulomb) * np.exp(-(a / self.stribeck_velocity)
                                                                     ** self.stribeck_exponent)
        outside = np.sign(vv) * strib + self.viscous * vv
        inside = self.static * vv / self.epsilon
        return np.where(a < self.epsilon, inside, outside)

    def slope(self, v: ArrayLike) -> Array:
        """d(torque)/dv [Nm s/rad], used by the simulator's linearly implicit step."""
        vv = np.asarray(v, dtype=float)
        a = np.abs(vv)
        vs, ds = self.stribeck_velocity, self.stribeck_exponent
        e = np.exp(-(a / vs) ** ds)
        d_out = self.viscous - (self.static - self.coulomb) * e * ds * (a / vs) ** (ds - 1.0) / vs
        return np.where(a < self.epsilon, self.static / self.epsilon, d_out)


@dataclass(frozen=True)
class MuscleFriction:
    """Coulomb friction in the tendon routing, proportional to the transmitted force: mu_c [-] (Table B.3)."""

    coulomb: float = 0.0


@dataclass(frozen=True)
class FrictionPreset:
    """A named set of joint and muscle friction parameters (``[friction.NAME]`` in robot.toml)."""

    name: str
    joint: JointFriction
    muscle: MuscleFriction
