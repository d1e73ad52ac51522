"""The ECU gains of a robot's muscles (:class:`GainSet`), and their (m x G) array as the ECUs are configured
with it (:func:`ecu_gains`, layout :mod:`msk.ecu.layout`).  Designed by :mod:`msk.control.gains`, read and
written by :mod:`msk.io.gains_toml`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from msk.core.arrays import readonly as _ro
from msk.core.errors import InputError
from msk.ecu.layout import G_FFW, G_FMAX, G_FMIN, G_K0, G_K2, G_PD_KD, G_PD_KP, G_POS_KD, G_POS_KP, G_V, G_VLIM, G
from msk.model.robot import Robot

#: Schema of the gains file (:mod:`msk.io.gains_toml`) and of the C header (:mod:`msk.ecu.c_header`).
SCHEMA = "gains/1"

Array = NDArray[np.float64]


@dataclass(frozen=True)
class MuscleGains:
    """One muscle's ECU gains (laws in the module docstring).

    ``k`` (3,) = (k_i [V/A], k_w [V s/rad], k_f [V/N]) and ``V`` [V/N]: discrete state feedback;
    ``pd_kp`` [V/N], ``pd_kd`` [V s/N], ``pd_ff`` [V/N]: PD force baseline with the Eq. 5.5 feed-forward;
    ``position_kp`` [V/rad], ``position_kd`` [V s/rad], ``position_ff`` [V/N]: actuator position PD;
    ``voltage_limit`` [V]; the design: ``zeta``, ``omega`` [rad/s], ``pole3`` [rad/s], ``poles`` [rad/s],
    ``poles_discrete``, ``operating_force`` [N], ``stiffness`` [N/m].
    """

    name: str
    k: Array
    V: float
    pd_kp: float
    pd_kd: float
    pd_ff: float
    position_kp: float
    position_kd: float
    position_ff: float
    voltage_limit: float
    zeta: float
    omega: float
    pole3: float
    poles: NDArray[np.complex128]
    poles_discrete: NDArray[np.complex128]
    operating_force: float
    stiffness: float


@dataclass(frozen=True)
class GainSet:
    """The ECU gains of every muscle of a robot, in robot.toml order, for ECU period ``period`` [s].

    Per-muscle entries are in :attr:`muscles`; the array properties stack them (rows in robot.toml order,
    read-only) for vectorised or compiled use: ``k`` (m, 3), ``V``, ``pd_kp``, ``pd_kd``, ``pd_ff``,
    ``position_kp``, ``position_kd``, ``position_ff``, ``voltage_limit`` (m,).
    ``source`` says where the gains come from (a file path, or the robot's control.toml defaults).
    """

    robot: str
    period: float
    muscles: tuple[MuscleGains, ...]
    source: str = ""

    @property
    def names(self) -> list[str]:
        return [g.name for g in self.muscles]

    def muscle(self, name: str) -> MuscleGains:
        for g in self.muscles:
            if g.name == name:
                return g
        raise InputError(f"no gains for muscle {name!r}; the gain set has {', '.join(self.names)}")

    def _stack(self, attr: str) -> Array:
        return _ro([getattr(g, attr) for g in self.muscles])

    @property
    def k(self) -> Array:
        return _ro(np.array([g.k for g in self.muscles]).reshape(len(self.muscles), 3))

    @property
    def V(self) -> Array:
        return self._stack("V")

    @property
    def pd_kp(self) -> Array:
        return self._stack("pd_kp")

    @property
    def pd_kd(self) -> Array:
        return self._stack("pd_kd")

    @property
    def pd_ff(self) -> Array:
        return self._stack("pd_ff")

    @property
    def position_kp(self) -> Array:
        return self._stack("position_kp")

    @property
    def position_kd(self) -> Array:
        return self._stack("position_kd")

    @property
    def position_ff(self) -> Array:
        return self._stack("position_ff")

    @property
    def voltage_limit(self) -> Array:
        return self._stack("voltage_limit")



def ecu_gains(robot: Robot, gain_set: GainSet) -> Array:
    """The (m x G) ECU gain array of ``gain_set`` (layout :mod:`msk.ecu.layout`), with each muscle's force
    limits [N] and voltage limit [V] from ``robot``.  The robot's default gains are
    :func:`msk.control.gains.default_ecu_gains`."""
    if gain_set.names != robot.muscle_names:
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
