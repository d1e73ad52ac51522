"""Computed force control (thesis Section 5.2.2, 5.3): computed-torque control with the force distribution,
on the ECUs' state-space force control (Section 5.1.2)."""

from __future__ import annotations

from typing import Any

import numpy as np

from msk.control.controller import Command, ControlContext, Controller, HostState
from msk.ecu import low_level as ll


class ComputedForceControl(Controller):
    """CFC for trajectory tracking: the reference acceleration of Eq. 5.35,
    v = a_d + D (v_d - v) + P dq, the torque of Eq. 5.30, tau = H v + C v + tau_G [Nm], and the force
    reference f_ref from the force distribution of Eq. 5.28 [N]; gains from control.toml [cfc]."""

    name = "cfc"
    low_level_mode = ll.MODE_FORCE_SS
    description = "computed force control (Section 5.2.2, Eq. 5.30, 5.35)"

    def __init__(self, ctx: ControlContext) -> None:
        super().__init__(ctx)
        g = self.params.require("cfc")
        self.P, self.D = np.asarray(g.P, dtype=float), np.asarray(g.D, dtype=float)

    def torque(self, state: HostState, ref: Any) -> tuple[np.ndarray, np.ndarray]:
        """Eq. 5.35 into Eq. 5.30: the torque [Nm] and the error dq (moving frame)."""
        sk = self.sk
        dq = sk.error(state.alpha, ref.alpha)
        acc = ref.a + self.D * (ref.v - state.v) + self.P * dq
        tau = sk.mass_matrix(state.alpha) @ acc + sk.coriolis(state.alpha, state.v) + sk.gravity(state.alpha)
        return tau, dq

    def step(self, state: HostState, ref: Any) -> Command:
        tau, dq = self.torque(state, ref)
        sol = self.distributor.solve(self.kin.jacobian(state.alpha), tau)
        sp = np.zeros((self.m, ll.S))
        sp[:, ll.S_REF] = sol.f
        return Command(sp, sol.f.copy(), bool(sol.fallback_used), {"dq": dq})
