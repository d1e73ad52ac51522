"""Computed motor velocity (Eq. 5.27): theta_ref = theta - R_S^-1 L (v_d + P dq) T."""

from __future__ import annotations

import numpy as np
import pytest
from law_fixtures import fixed_case, make, rotation_error, sphere5_progressive

from msk.ecu import low_level as ll


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    return sphere5_progressive(tmp_path_factory.mktemp("cmv"))


def test_cmv_spindle_reference(robot):
    ctl = make(robot, "cmv")                  # control.toml [cmv] P = 10
    assert ctl.low_level_mode == ll.MODE_POSITION
    case = fixed_case(robot)
    st, ref = case.state, case.ref
    cmd = ctl.step(st, ref)
    dq = rotation_error(st.alpha, ref.alpha)
    v_cmd = ref.v + 10.0 * dq
    L = ctl.kin.jacobian(st.alpha)
    want = st.theta - (L @ v_cmd) * 5e-3 / 0.006
    np.testing.assert_allclose(cmd.setpoint[:, ll.S_REF], want, rtol=1e-12)
    np.testing.assert_allclose(cmd.info["dq"], dq, rtol=1e-9, atol=1e-14)
    assert np.all(np.isnan(cmd.force_ref))
