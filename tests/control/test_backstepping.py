"""Backstepping (Section 6.1): DSC's host law with the filters removed (mu = 0) and the controller
derivatives estimated (Section 6.1.4)."""

from __future__ import annotations

import numpy as np
import pytest
from law_fixtures import fixed_case, make, sphere5_progressive

from msk.ecu import dsc_ecu
from msk.ecu import low_level as ll


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    return sphere5_progressive(tmp_path_factory.mktemp("bs"))


def test_backstepping_runs_the_dsc_law_without_filters(robot):
    bs, dsc = make(robot, "backstepping"), make(robot, "dsc")
    assert bs.low_level_mode == ll.MODE_DSC
    g = bs.ecu_gains()
    np.testing.assert_array_equal(g[:, dsc_ecu.G_MU1], 0.0)
    np.testing.assert_array_equal(g[:, dsc_ecu.G_MU2], 0.0)
    np.testing.assert_array_equal(g[:, dsc_ecu.G_DERIV], 1.0)
    np.testing.assert_array_equal(g[:, dsc_ecu.G_LAMBDA2], 15.0)     # control.toml [backstepping]
    np.testing.assert_array_equal(g[:, dsc_ecu.G_LAMBDA3], 150.0)
    case = fixed_case(robot)
    a, b = bs.step(case.state, case.ref), dsc.step(case.state, case.ref)
    np.testing.assert_allclose(bs.torques[0], dsc.torques[0], rtol=1e-12)
    np.testing.assert_allclose(a.setpoint, b.setpoint, rtol=1e-12)
