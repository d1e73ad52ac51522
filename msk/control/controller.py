"""The one shape of every high-level controller, and the registry that finds them by name.

A controller has two parts (thesis Section 3.5, 6.1.4): the low-level law every muscle's ECU runs at 1 kHz
(``low_level_mode`` + :meth:`ecu_gains`, see :mod:`msk.ecu.low_level`) and the high-level step the host
runs every 5 ms (:meth:`step`), which turns the host's state estimate and the reference into per-muscle
setpoints.  Adding a controller is adding a file with a subclass and a line in :data:`REGISTRY`
(:mod:`msk.control.options`, with the options it declares).
"""

from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, Protocol, cast

import numpy as np

from msk.control.force_distribution import ForceDistributor
from msk.control.options import REGISTRY, ControllerOptions, controller_spec
from msk.ecu import low_level as ll
from msk.io.control_toml import ControlParams
from msk.model.robot import Robot


class MuscleKinematics(Protocol):
    """What a controller needs of the muscle kinematics: the fitted model of msk fit-jacobian or the exact
    path model (``--jacobian geometric``)."""

    def lengths(self, alpha: np.ndarray) -> np.ndarray: ...

    def jacobian(self, alpha: np.ndarray) -> np.ndarray: ...


@dataclass
class HostState:
    """The host's estimate at a control tick: alpha (nq), v (nv) [rad/s], per muscle theta [rad], theta_dot
    [rad/s], force [N] as the ECUs report them."""

    t: float
    alpha: np.ndarray
    v: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray
    force: np.ndarray


@dataclass
class Command:
    """The result of a high-level step: the setpoints (m x S) for the ECUs, the force reference [N] for
    the log (NaN where the controller has none), whether the force distribution fell back, extras."""

    setpoint: np.ndarray
    force_ref: np.ndarray
    qp_fallback: bool = False
    info: dict[str, Any] = field(default_factory=dict)


@dataclass
class ControlContext:
    """Everything a controller is built from.  ``options``: the controller's options by name (see
    :mod:`msk.control.options`; values typed or as strings from the command line), checked against the
    options the controller declares; the controller never changes this mapping."""

    robot: Robot
    params: ControlParams
    kinematics: MuscleKinematics
    gains: Any = None          # msk.control.gains.GainSet for the low-level force/position laws
    options: dict[str, Any] = field(default_factory=dict)


class Controller(ABC):
    """Base class of the high-level controllers (see module docstring)."""

    name: str = ""
    options: ControllerOptions
    low_level_mode: int = ll.MODE_FORCE_SS
    #: needs the nominal acceleration for the observer (gamma_0 of Eq. 8.2)
    description: str = ""

    def __init__(self, ctx: ControlContext) -> None:
        self.ctx = ctx
        self.robot = ctx.robot
        self.sk = ctx.robot.skeleton
        self.params = ctx.params
        self.kin = ctx.kinematics
        self.m = len(ctx.robot.muscles)
        self.nv = self.sk.nv
        self.host_period = ctx.params.host_period
        self.f_min = np.array([mu.force_min for mu in ctx.robot.muscles])
        self.f_max = np.array([mu.force_max for mu in ctx.robot.muscles])
        self.options = self.options_type().parse(ctx.options, self.name or type(self).__name__)
        fd = ctx.params.force_distribution
        self.distributor = ForceDistributor(self.f_min, self.f_max, weights=self.options.weights,
                                            solver=fd.solver, warm_start=fd.warm_start)
        self._k = 0

    @classmethod
    def options_type(cls) -> type[ControllerOptions]:
        """The options this controller declares (its :data:`REGISTRY` entry; the common ones if unregistered)."""
        return REGISTRY[cls.name].options if cls.name in REGISTRY else ControllerOptions

    def ecu_gains(self) -> np.ndarray:
        """The (m x G) parameters of the low-level law (default: the force/position laws of tune-force)."""
        from msk.control.gains import default_ecu_gains
        from msk.ecu.gainset import ecu_gains

        if self.ctx.gains is None:
            return default_ecu_gains(self.robot)
        return ecu_gains(self.robot, self.ctx.gains)

    def reset(self, state: HostState) -> None:  # noqa: B027 - optional hook, most controllers keep no state
        """Called once before the first step."""

    @abstractmethod
    def step(self, state: HostState, ref: Any) -> Command:
        """One high-level period: ``ref`` is a :class:`msk.control.trajectory.Reference`."""

    def summary(self) -> dict[str, Any]:
        """Figures for the run summary (QP fallbacks, adaptive weights ...)."""
        st = self.distributor.stats
        return {"qp_solves": st.solves, "qp_fallbacks": st.fallbacks}


def controller_class(name: str) -> type[Controller]:
    """The controller class registered as ``name``; InputError listing the valid names otherwise."""
    mod, _, cls = controller_spec(name).target.partition(":")
    return cast(type[Controller], getattr(importlib.import_module(mod), cls))


def make_controller(name: str, ctx: ControlContext) -> Controller:
    return controller_class(name)(ctx)
