"""Computed motor position (Eq. 5.33-5.34): theta_ref from the CFC force reference through the progressive
spring, with the length feed-forward."""

from __future__ import annotations

import numpy as np
import pytest
from law_fixtures import HARDENING, expected_cfc_torque, fixed_case, make, sphere5_progressive

from msk.ecu import low_level as ll


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    return sphere5_progressive(tmp_path_factory.mktemp("cmp"))


def test_cmp_spindle_reference(robot):
    P, D = np.array([300.0, 250.0, 100.0]), np.array([30.0, 20.0, 10.0])
    ctl = make(robot, "cmp", overrides={"cfc.P": P.tolist(), "cfc.D": D.tolist()})
    assert ctl.low_level_mode == ll.MODE_POSITION
    case = fixed_case(robot)
    st = case.state
    cmd = ctl.step(st, case.ref)
    tau, _ = expected_cfc_torque(robot, P, D, case)
    np.testing.assert_allclose(ctl.torques[0], tau, rtol=1e-9, atol=1e-12)
    L = ctl.kin.jacobian(st.alpha)
    rs = 0.006                                           # sphere5's spindles [m]
    k = 5000.0 + HARDENING * st.force                    # K(f) [N/m]
    T = 5e-3
    want = st.theta + (cmd.force_ref - st.force) / (rs * k) - (L @ st.v) * T / rs
    np.testing.assert_allclose(cmd.setpoint[:, ll.S_REF], want, rtol=1e-12)
    # both corrections are visible at this state
    assert np.min(np.abs((cmd.force_ref - st.force) / (rs * k))) > 1e-6
    assert np.min(np.abs((L @ st.v) * T / rs)) > 1e-6
