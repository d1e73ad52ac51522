"""Computed force control (Eq. 5.35 into Eq. 5.30, distribution of Eq. 5.28) on a fixed state of sphere5,
the torque by Pinocchio's RNEA called directly."""

from __future__ import annotations

import numpy as np
import pytest
from law_fixtures import expected_cfc_torque, fixed_case, make, sphere5_progressive

from msk.ecu import low_level as ll


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    return sphere5_progressive(tmp_path_factory.mktemp("cfc"))


def test_cfc_torque_and_force_reference(robot):
    P, D = np.array([300.0, 250.0, 100.0]), np.array([30.0, 20.0, 10.0])
    ctl = make(robot, "cfc", overrides={"cfc.P": P.tolist(), "cfc.D": D.tolist()})
    assert ctl.low_level_mode == ll.MODE_FORCE_SS
    case = fixed_case(robot)
    cmd = ctl.step(case.state, case.ref)
    tau, dq = expected_cfc_torque(robot, P, D, case)
    np.testing.assert_allclose(ctl.torques[0], tau, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(cmd.info["dq"], dq, rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(cmd.setpoint[:, ll.S_REF], cmd.force_ref)
    L = ctl.kin.jacobian(case.state.alpha)
    assert not cmd.qp_fallback
    np.testing.assert_allclose(-L.T @ cmd.force_ref, tau, atol=1e-6)
    assert np.all(cmd.force_ref >= 2.0 - 1e-9)
