"""Computed motor velocity control (thesis Section 5.2.1): the muscle Jacobian alone turns a joint velocity
command into spindle angle references (Eq. 5.27) for the ECUs' actuator position control; no dynamics."""

from __future__ import annotations

from typing import Any

import numpy as np

from msk.control.controller import Command, ControlContext, Controller, HostState
from msk.ecu import low_level as ll


class ComputedMotorVelocity(Controller):
    """CMV: the joint velocity command v_cmd = v_d + P dq [rad/s] (P from control.toml [cmv], default the
    [trajectory] P) and theta_ref = theta - R_S^-1 L v_cmd T [rad] (Eq. 5.27; the sign as in Eq. 4.48:
    a shortening muscle winds its spindle).  The spring's expansion is neglected (Section 5.2.1)."""

    name = "cmv"
    low_level_mode = ll.MODE_POSITION
    description = "computed motor velocity (Section 5.2.1, Eq. 5.27)"

    def __init__(self, ctx: ControlContext) -> None:
        super().__init__(ctx)
        gains = self.params.cmv if self.params.cmv is not None else self.params.require("trajectory")
        self.P = np.array(gains.P, dtype=float)
        self.rs = np.array([mu.spindle_radius for mu in self.robot.muscles])

    def step(self, state: HostState, ref: Any) -> Command:
        dq = self.sk.error(state.alpha, ref.alpha)
        v_cmd = ref.v + self.P * dq
        L = self.kin.jacobian(state.alpha)
        theta_ref = state.theta - (L @ v_cmd) * self.host_period / self.rs
        sp = np.zeros((self.m, ll.S))
        sp[:, ll.S_REF] = theta_ref
        return Command(sp, np.full(self.m, np.nan), False, {"dq": dq})
