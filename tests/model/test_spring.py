"""The spring laws of Eq. 4.29-4.34, 6.27 (msk.model.spring): hand values, the derivative by a finite
difference, the inverse by round trip, the compiled scalar copy against the array law."""

from __future__ import annotations

import math

import pytest

from msk.model.spring import Spring, spring_force

LIN = Spring(5000.0)
PROG = Spring(3000.0, 40.0)


def test_hand_values():
    assert float(LIN.force(0.002)) == pytest.approx(10.0, rel=1e-12)           # 5000 * 2 mm
    assert float(LIN.force(-0.001)) == 0.0                                      # slack
    # K0 / b (e^(b dx) - 1) = 75 (e^0.2 - 1) = 16.6052063... N at dx = 5 mm
    assert float(PROG.force(0.005)) == pytest.approx(75.0 * (math.exp(0.2) - 1.0), rel=1e-12)
    assert float(PROG.force(-0.005)) == 0.0
    assert float(PROG.stiffness_at(0.005)) == pytest.approx(3000.0 * math.exp(0.2), rel=1e-12)
    assert float(PROG.stiffness_at(-0.001)) == 0.0
    assert float(LIN.stiffness_at(0.001)) == 5000.0
    assert float(PROG.stiffness_at_force(20.0)) == pytest.approx(3000.0 + 40.0 * 20.0)
    assert float(PROG.stiffness_at_force(-3.0)) == 3000.0
    assert float(PROG.expansion(75.0 * (math.exp(0.2) - 1.0))) == pytest.approx(0.005, rel=1e-12)
    assert float(LIN.expansion(10.0)) == pytest.approx(0.002, rel=1e-12)
    assert float(LIN.expansion(-1.0)) == 0.0
    assert LIN.kind == "linear" and PROG.kind == "progressive"


@pytest.mark.parametrize("s", [LIN, PROG])
@pytest.mark.parametrize("dx", [1e-4, 0.003, 0.02])
def test_stiffness_is_the_derivative_and_linear_in_force(s, dx):
    h = 1e-8
    fd = (float(s.force(dx + h)) - float(s.force(dx - h))) / (2 * h)
    assert float(s.stiffness_at(dx)) == pytest.approx(fd, rel=1e-6)
    assert float(s.stiffness_at_force(s.force(dx))) == pytest.approx(fd, rel=1e-6)   # K(f) = K0 + b f
    assert float(s.expansion(s.force(dx))) == pytest.approx(dx, rel=1e-10)


@pytest.mark.parametrize("dx", [-0.01, 0.0, 1e-4, 0.004, 0.03])
def test_compiled_copy(dx):
    for s in (LIN, PROG):
        assert spring_force(s.stiffness, s.hardening, dx) == pytest.approx(float(s.force(dx)), rel=1e-14, abs=0)
    assert spring_force(3000.0, 40.0, 0.005) == pytest.approx(75.0 * (math.exp(0.2) - 1.0), rel=1e-12)
    assert spring_force(5000.0, 0.0, 0.002) == pytest.approx(10.0, rel=1e-12)
