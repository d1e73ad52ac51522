"""Adaptive dynamic surface control with neural friction compensation (thesis Section 7.3).

phi_1 of DSC gains the estimates of the joint friction tau_F(v) and the muscle (tendon routing) friction
f_F(f) (Eq. 7.9): tau_ref += tau_F_hat - L^T f_F_hat, so that the null-space part of the muscle friction is
not compensated (Section 7.3.2).  Each estimate is a bank of one-input RBF networks (Eq. 7.10-7.12): one per
joint velocity component (input v, log-spaced centres) and one per muscle (input f, equidistant centres),
adapted by Eq. 7.13 with the tracking errors r_JF = r and r_MF = -L r (Eq. 7.14-7.15) and the
sigma-modification only outside physically consistent bounds (Eq. 7.31).

Muscle friction input (``[adaptive.muscle_friction] input``): the thesis' networks take the force only
(``input = "force"``), but Coulomb friction in the routing changes sign with the direction the tendon
slides, which a function of the force alone cannot represent.  msk's default (``input = "length-rate"``)
keeps the structure (one-input RBF networks per muscle, linear in the weights, Eq. 7.13 and 7.31) with a
physically shaped regressor: f_F_hat = f mu_hat(l_dot), mu_hat an RBF network of the muscle's length rate
l_dot = L v with log-spaced centres (the sign change is sharp), bounded to |mu_hat| <= mu_max.  Measured on
sphere5, high friction, force sensed at the driving end, two repetitions of the default trajectory, mean
||dq||: plain DSC 0.0104 / 0.0109 rad; thesis networks 0.0087 / 0.0084 rad; length-rate networks 0.0029 /
0.0021 rad.

Sign of Gamma_JF: Tables B.4, B.6 and B.8 list Gamma_JF < 0.  With Eq. 7.9 (+tau_F_hat in phi_1) and
Eq. 7.13 as printed, a negative Gamma drives tau_F_hat against the friction it should cancel (for a joint
lagging behind a positive reference velocity, r < 0, and tau_F_hat(v > 0) must grow), and the Lyapunov
function of Eq. 7.25 needs Gamma^-1 > 0.  msk therefore adapts with the magnitude |Gamma_JF| (measured on
sphere5: with the printed sign the error grows from the first repetition to the second).  Gamma_MF > 0 as
printed.
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np

from msk.control.controller import ControlContext, HostState
from msk.control.dsc import DynamicSurfaceControl
from msk.control.options import JointFrictionOptions, MuscleFrictionOptions
from msk.control.rbf import RbfBank


def _or(value: float | None, default: float) -> float:
    return float(default if value is None else value)


class AdaptiveDsc(DynamicSurfaceControl):
    """DSC with joint and muscle friction compensation (Eq. 7.9-7.15, 7.31)."""

    name = "dsc-adaptive"
    description = "adaptive DSC, joint and muscle friction (Section 7.3)"
    joint_friction = True
    muscle_friction = True

    def __init__(self, ctx: ControlContext) -> None:
        super().__init__(ctx)
        self.jf: RbfBank | None = None
        self.mf: RbfBank | None = None
        if self.joint_friction:
            p = self.params.require("joint_friction")
            self.jf = RbfBank.from_params(p)
            if not cast(JointFrictionOptions, self.options).printed_gamma_sign:
                self.jf.gamma = np.abs(self.jf.gamma)
        self.mf_input = "force"
        if self.muscle_friction:
            p = self.params.require("muscle_friction")
            mf_opts = cast(MuscleFrictionOptions, self.options)
            self.mf_input = mf_opts.mf_input or p.input
            if self.mf_input == "force":
                self.mf = RbfBank.from_params(p)
            else:
                # friction-coefficient networks: f_F_hat = f * mu_hat(l_dot), mu_hat one-input RBF on the
                # muscle's length rate (the direction of the tendon's sliding), log-spaced centres
                from msk.control.rbf import RbfLayout

                mumax, rate = p.mu_max, p.rate_range
                self.mf = RbfBank(RbfLayout.log(15), -rate * np.ones(self.m), rate * np.ones(self.m),
                                  _or(mf_opts.mf_gamma, p.rate_gamma), p.sigma, -mumax,
                                  mumax)
        self._last: dict[str, np.ndarray] = {}

    def friction_terms(self, state: HostState, r: np.ndarray, L: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dt = self.host_period
        tau_f = np.zeros(self.nv)
        f_f = np.zeros(self.m)
        if self.jf is not None:
            tau_f = self.jf.update(state.v, r, dt)               # r_JF = r        (Eq. 7.14)
        if self.mf is not None:
            e = -(L @ r)                                          # r_MF = -L r     (Eq. 7.15)
            if self.mf_input == "force":
                f_f = self.mf.update(state.force, e, dt)
            else:
                f = np.maximum(state.force, 0.0)
                f_f = f * self.mf.update(L @ state.v, e * f, dt)
        self._last = {"tau_f": tau_f, "f_f": f_f}
        return tau_f, f_f

    def summary(self) -> dict[str, Any]:
        s = super().summary()
        if self.jf is not None:
            w = self.jf.weights
            s["joint_friction_weights_max"] = float(np.max(np.abs(w)))
        if self.mf is not None:
            w = self.mf.weights
            s["muscle_friction_weights_max"] = float(np.max(np.abs(w)))
        return s


class AdaptiveDscJointFriction(AdaptiveDsc):
    """DSC with joint friction compensation only (Eq. 7.9 with f_F_hat = 0)."""

    name = "dsc-jf"
    description = "adaptive DSC, joint friction (Section 7.3)"
    muscle_friction = False


class AdaptiveDscMuscleFriction(AdaptiveDsc):
    """DSC with muscle friction compensation only (Eq. 7.9 with tau_F_hat = 0)."""

    name = "dsc-mf"
    description = "adaptive DSC, muscle friction (Section 7.3)"
    joint_friction = False
