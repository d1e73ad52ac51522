"""Computed motor position control (thesis Section 5.2.3): the force reference of CFC turned into spindle
angle references through the spring (Eq. 5.33) with the length feed-forward of Eq. 5.34, on the ECUs'
actuator position control (Section 5.1.1)."""

from __future__ import annotations

from typing import Any

import numpy as np

from msk.control.cfc import ComputedForceControl
from msk.control.controller import Command, HostState
from msk.ecu import low_level as ll


class ComputedMotorPosition(ComputedForceControl):
    """CMP: theta_ref = theta + (R_S K(f))^-1 (f_ref - f) - R_S^-1 L v T [rad] (Eq. 5.33-5.34).

    The sign of the feed-forward follows Eq. 4.48: a shortening muscle (l_dot = L v < 0) needs the spindle
    to wind (theta_dot = -l_dot / R_S > 0)."""

    name = "cmp"
    low_level_mode = ll.MODE_POSITION
    description = "computed motor position (Section 5.2.3, Eq. 5.33-5.34)"

    def __init__(self, ctx) -> None:  # type: ignore[no-untyped-def]
        super().__init__(ctx)
        self.rs = np.array([mu.spindle_radius for mu in self.robot.muscles])
        self.k0 = np.array([mu.spring.stiffness for mu in self.robot.muscles])
        self.kb = np.array([mu.spring.hardening for mu in self.robot.muscles])

    def step(self, state: HostState, ref: Any) -> Command:
        tau, dq = self.torque(state, ref)
        L = self.kin.jacobian(state.alpha)
        sol = self.distributor.solve(L, tau)
        k = self.k0 + self.kb * np.maximum(state.force, 0.0)
        theta_ref = state.theta + (sol.f - state.force) / (self.rs * k) - (L @ state.v) * self.host_period / self.rs
        sp = np.zeros((self.m, ll.S))
        sp[:, ll.S_REF] = theta_ref
        return Command(sp, sol.f.copy(), bool(sol.fallback_used), {"dq": dq})
