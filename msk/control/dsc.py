"""Dynamic surface control (thesis Section 6.2): phi_1 on the host, the filters and phi_2, phi_3 on the
ECUs (:mod:`msk.ecu.dsc_ecu`), the feed-forward of Eq. 6.44 sent from the host."""

from __future__ import annotations

from typing import Any, cast

import numpy as np

from msk.control.controller import Command, ControlContext, Controller, HostState
from msk.control.options import DscOptions
from msk.ecu import low_level as ll
from msk.ecu.dsc_ecu import S_FFW, S_LB, S_RATE, S_SEQ, dsc_gains


class DynamicSurfaceControl(Controller):
    """DSC (Eq. 6.21 on the host; Eq. 6.45-6.52 on the ECUs), gains from control.toml [backstepping]/[dsc]."""

    name = "dsc"
    low_level_mode = ll.MODE_DSC
    description = "dynamic surface control (Section 6.2)"
    filtered = True

    def __init__(self, ctx: ControlContext) -> None:
        super().__init__(ctx)
        bs = self.params.require("backstepping")
        self.Kd = np.asarray(bs.Kd, dtype=float)
        self.Lambda1 = np.asarray(bs.Lambda1, dtype=float)
        self.Lambda2 = np.asarray(bs.Lambda2, dtype=float)
        self.Lambda3 = np.asarray(bs.Lambda3, dtype=float)
        if self.filtered:
            d = self.params.require("dsc")
            self.mu1, self.mu2 = np.asarray(d.mu1, dtype=float), np.asarray(d.mu2, dtype=float)
        else:
            self.mu1 = self.mu2 = np.zeros(self.m)
        opts = cast(DscOptions, self.options)
        self.local_rate = opts.ecu_length_rate
        # phi_1 extrapolated between host updates with its backward-difference rate: without it the filter
        # derivative (phi_1 - s1)/mu_1 kicks at every 5 ms step (measured on sphere5: mean ||dv|| 0.022
        # rad/s held, 0.0013 rad/s extrapolated; ||dq|| unchanged at 0.0005 rad)
        self.extrapolate = opts.extrapolate
        self.derivatives = opts.derivatives
        self.k0 = np.array([mu.spring.stiffness for mu in self.robot.muscles])
        self.kb = np.array([mu.spring.hardening for mu in self.robot.muscles])
        self._phi1_prev: np.ndarray | None = None

    def ecu_gains(self) -> np.ndarray:
        return dsc_gains(self.robot, self.Lambda2, self.Lambda3, self.mu1, self.mu2, local_rate=self.local_rate,
                         extrapolate=self.extrapolate, derivatives=self.derivatives)

    def friction_terms(self, state: HostState, r: np.ndarray, L: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joint-friction torque and muscle-friction force estimates added to phi_1 (Eq. 7.9); none here."""
        return np.zeros(self.nv), np.zeros(self.m)

    def step(self, state: HostState, ref: Any) -> Command:
        """phi_1 of Eq. 6.21 (with the optional friction terms of Eq. 7.9) and the feed-forward of Eq. 6.44.

        tau_ref = H [a_d + Lambda_1 (v_d - v)] + C(alpha, v) [v_d + Lambda_1 dq] + tau_G - K_d r [Nm],
        r = v - v_d - Lambda_1 dq, phi_1 = the force distribution of Eq. 5.28 for tau_ref [N].
        """
        sk = self.sk
        a = state.alpha
        v = state.v
        dq = sk.error(a, ref.alpha)
        r = v - ref.v - self.Lambda1 * dq
        H = sk.mass_matrix(a)
        C = sk.coriolis_matrix(a, v)
        vr = ref.v + self.Lambda1 * dq
        tau = H @ (ref.a + self.Lambda1 * (ref.v - v)) + C @ vr + sk.gravity(a) - self.Kd * r
        L = self.kin.jacobian(a)
        tau_f, f_f = self.friction_terms(state, r, L)
        tau = tau + tau_f - L.T @ f_f
        sol = self.distributor.solve(L, tau)
        phi1 = sol.f
        ldot = L @ v
        kf = self.k0 + self.kb * np.maximum(state.force, 0.0)
        sp = np.zeros((self.m, ll.S))
        sp[:, ll.S_REF] = phi1
        sp[:, S_LB] = L @ vr
        sp[:, S_FFW] = L @ r - kf * ldot
        if self._phi1_prev is not None:
            sp[:, S_RATE] = (phi1 - self._phi1_prev) / self.host_period
        sp[:, S_SEQ] = float(self._k)
        self._k += 1
        self._phi1_prev = phi1
        return Command(sp, phi1.copy(), bool(sol.fallback_used), {"r": r, "dq": dq})
