"""The extended Stribeck law of Eq. A.61 (msk.model.friction) against hand-worked values; its slope by a
finite difference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from msk.model.friction import JointFriction

# Table B.3 "high"-like figures, with delta_s = 1.5 so that an exponent change shows
F = JointFriction(viscous=0.02, epsilon=1e-3, static=0.05, coulomb=0.04, stribeck_velocity=0.05,
                  stribeck_exponent=1.5)


@pytest.mark.parametrize("v", [0.02, 0.05, 0.3, -0.02, -0.3])
def test_stribeck_outside_the_linear_zone(v):
    # sgn(v) (f_c + (f_s - f_c) exp(-|v / v_s|^delta)) + f_v v
    strib = 0.04 + 0.01 * math.exp(-(abs(v) / 0.05) ** 1.5)
    want = math.copysign(strib, v) + 0.02 * v
    assert float(F.torque(v)) == pytest.approx(want, rel=1e-12)


def test_stribeck_hand_numbers():
    # v = 0.05 = v_s: 0.04 + 0.01 / e + 0.001 = 0.0446787944 Nm
    assert float(F.torque(0.05)) == pytest.approx(0.04 + 0.01 / math.e + 0.001, rel=1e-12)
    assert float(F.torque(0.05)) == pytest.approx(0.0446787944117, rel=1e-9)
    # inside the zone |v| < epsilon: f_s v / epsilon
    assert float(F.torque(5e-4)) == pytest.approx(0.05 * 0.5, rel=1e-12)
    assert float(F.torque(-2e-4)) == pytest.approx(-0.05 * 0.2, rel=1e-12)
    np.testing.assert_allclose(F.torque([0.05, -5e-4]), [0.0446787944117, -0.025], rtol=1e-9)


@pytest.mark.parametrize("v", [-0.2, -0.04, 0.01, 0.06, 0.4, 5e-4])
def test_slope_is_the_derivative(v):
    h = 1e-7
    fd = (float(F.torque(v + h)) - float(F.torque(v - h))) / (2 * h)
    assert float(F.slope(v)) == pytest.approx(fd, rel=1e-5)
