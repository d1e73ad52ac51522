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
from numba import njit
from numpy.typing import NDArray

from msk.control.controller import ControlContext, HostState
from msk.control.dsc import DynamicSurfaceControl
from msk.control.options import JointFrictionOptions, MuscleFrictionOptions
from msk.control.rbf import RbfBank, _update_kernel
from msk.core.errors import FaultError

Array = NDArray[np.float64]
_EMPTY2 = np.zeros((0, 0))


@njit(cache=True, error_model="numpy")
def _friction_kernel(L: Array, r: Array, v: Array, force: Array, dt: float, length_rate: bool,
                     jf_on: bool, jpar: Array, jlay: Array, jth: Array, mf_on: bool, mpar: Array, mlay: Array,
                     mth: Array, tau_f: Array, f_f: Array, tau: Array) -> int:
    """The friction terms of phi_1 (Eq. 7.9-7.15, 7.31) in one pass: the joint-friction networks on v with
    r_JF = r (Eq. 7.14) -> tau_f [Nm]; the muscle-friction networks with r_MF = -L r (Eq. 7.15), on the force
    f [N] (the thesis' input) or, with ``length_rate``, f_F = max(f, 0) mu_hat(L v) with the error
    max(f, 0) (-L r) -> f_f [N]; each bank adapted by one Euler step of Eq. 7.13/7.31 of length dt [s]
    (:func:`msk.control.rbf._update_kernel` on the bank's packed parameters, layout and weights).  Then
    tau += tau_f - L^T f_f [Nm].  Returns 0, or 1 / 2 when the joint / muscle networks' input or error is
    not finite (nothing adapted from there on)."""
    m, n = L.shape
    if jf_on:
        if not _update_kernel(v, r, dt, jpar, jlay, jth, tau_f):
            return 1
    else:
        tau_f[:] = 0.0
    if mf_on:
        e = np.empty(m)
        x = np.empty(m)
        fp = np.empty(m)
        for i in range(m):
            lr = 0.0
            lv = 0.0
            for j in range(n):
                lr += L[i, j] * r[j]
                lv += L[i, j] * v[j]
            f = force[i]
            fp[i] = 0.0 if f < 0.0 else f                  # np.maximum(f, 0): NaN stays NaN
            if length_rate:
                e[i] = -lr * fp[i]
                x[i] = lv
            else:
                e[i] = -lr
                x[i] = f
        if not _update_kernel(x, e, dt, mpar, mlay, mth, f_f):
            return 2
        if length_rate:
            for i in range(m):
                f_f[i] = fp[i] * f_f[i]
    else:
        f_f[:] = 0.0
    for j in range(n):
        s = 0.0
        for i in range(m):
            s += L[i, j] * f_f[i]
        tau[j] = tau[j] + tau_f[j] - s
    return 0


def _bank_args(bank: RbfBank | None) -> tuple[Any, ...]:
    """The arrays of :func:`msk.control.rbf._update_kernel` for ``bank`` (on), or empty ones (off)."""
    if bank is None:
        return (False, _EMPTY2, _EMPTY2, _EMPTY2)
    return (True, bank._par, bank._lay, bank._theta)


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

    def _warm_kernels(self) -> None:
        super()._warm_kernels()
        nv, m = self.nv, self.m
        off = (False, _EMPTY2, _EMPTY2, _EMPTY2)               # the banks off: no weight changes
        _friction_kernel(np.zeros((m, nv)), np.zeros(nv), np.zeros(nv), np.zeros(m), 1.0, True, *off, *off,
                         np.empty(nv), np.empty(m), np.zeros(nv))

    def friction_terms(self, state: HostState, r: np.ndarray, L: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The estimates of Eq. 7.9 (adapting the networks one step, Eq. 7.13-7.15, 7.31): the joint-friction
        torque tau_F_hat (nv,) [Nm] and the muscle-friction force f_F_hat (m,) [N]."""
        tau = np.zeros(self.nv)
        self.add_friction(state, r, L, tau)
        return self._last["tau_f"], self._last["f_f"]

    def add_friction(self, state: HostState, r: np.ndarray, L: np.ndarray, tau: np.ndarray) -> None:
        """tau += tau_F_hat - L^T f_F_hat (Eq. 7.9) in place [Nm]; the networks adapted one step
        (:func:`_friction_kernel`).  FaultError when a network's input or error is not finite."""
        tau_f, f_f = np.empty(self.nv), np.empty(self.m)
        status = _friction_kernel(np.asarray(L, dtype=float), r, np.asarray(state.v, dtype=float),
                                  np.asarray(state.force, dtype=float), float(self.host_period),
                                  self.mf_input != "force", *_bank_args(self.jf), *_bank_args(self.mf),
                                  tau_f, f_f, tau)
        if status:
            raise FaultError("nonfinite", "RBF adaptation: the input or the error signal is not finite",
                             source="rbf")
        self._last = {"tau_f": tau_f, "f_f": f_f}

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
