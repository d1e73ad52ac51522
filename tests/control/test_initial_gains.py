"""msk.control.initial_gains: the rules of `msk robot init-control`, checked against values worked out by
hand on a double pendulum of two equal links, two muscles per hinge (H_22 = I_c + m l_c^2 for the lower link,
H_11 at most I_c + m l_c^2 + I_c + m (l^2 + l_c^2 + 2 l l_c)).  (A one-DoF robot trips a numba typing error
in msk.model.path's Jacobian, so the tiny robot has two.)"""

from __future__ import annotations

import math

import numpy as np
import pytest

from msk.control.initial_gains import initial_gains
from msk.io.control_toml import load_control_params
from msk.model.robot import load_robot

M, LC, IC = 0.8, 0.2, 2.0e-3          # link mass [kg], centre of mass below the hinge [m], inertia [kg m^2]
R_A, C_M, J_M, J_G, R_G, V = 1.5, 8.0e-3, 6.0e-8, 1.0e-8, 90, 24.0
K, R_S = 2500.0, 0.005
L1 = 0.3                              # upper link length [m]
H22 = IC + M * LC ** 2
H11_MAX = H22 + IC + M * (L1 ** 2 + LC ** 2 + 2 * L1 * LC)

MJCF = f"""<mujoco model="pend1">
  <compiler angle="radian"/>
  <option gravity="0 0 -9.81"/>
  <worldbody>
    <body name="link" pos="0 0 0.5">
      <joint name="hinge" type="hinge" axis="0 1 0" limited="true" range="-1.0 1.0"/>
      <inertial pos="0 0 -{LC}" mass="{M}" diaginertia="{IC} {IC} 1e-4"/>
      <body name="link2" pos="0 0 -{L1}">
        <joint name="hinge2" type="hinge" axis="0 1 0" limited="true" range="-1.0 1.0"/>
        <inertial pos="0 0 -{LC}" mass="{M}" diaginertia="{IC} {IC} 1e-4"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _toml(static: float) -> str:
    muscles = ""
    for i, (x, j, y) in enumerate(((0.04, "", 0.0), (-0.04, "", 0.0), (0.04, "2", 0.0), (-0.04, "2", 0.0))):
        muscles += f"""
[[muscles]]
name = "m{i}"
joints = ["hinge{j}"]
actuator = "motor"
spindle_radius = {R_S}
stiffness = {K}
force_min = 1.0
force_max = 50.0
origin = {{ body = "{'base' if not j else 'link'}", point = [{x}, {y}, {0.55 if not j else -0.25}] }}
insertion = {{ body = "link{j}", point = [{x / 2}, 0.0, -0.1] }}
ecu = {{ node = {1 + i // 2}, channel = {i % 2} }}
"""
    return f"""name = "pend1"
skeleton = "pend1.xml"

[actuators.motor]
resistance = {R_A}
inductance = 5.0e-5
torque_constant = {C_M}
rotor_inertia = {J_M}
gear_inertia = {J_G}
gear_ratio = {R_G}
gear_efficiency = 0.7
viscous_friction = 1.0e-6
voltage_limit = {V}

[friction]
default = "low"

[friction.low]
joint = {{ viscous = 0.01, static = {static}, coulomb = {static / 2} }}
muscle = {{ coulomb = 0.2 }}

[sensors]
joints.hinge = {{ rate = 50.0, latency = 0.002, noise = 0.003 }}
joints.hinge2 = {{ rate = 1000.0, noise = 0.001, velocity = true, velocity_noise = 0.01 }}
""" + muscles


@pytest.fixture
def pend(tmp_path):
    def make(static: float = 0.0):
        (tmp_path / "pend1.xml").write_text(MJCF)
        (tmp_path / "robot.toml").write_text(_toml(static))
        return load_robot(tmp_path / "robot.toml")
    return make


def _sig2(x: float) -> float:
    return float(f"{x:.2g}")


def test_the_robot_figures_are_the_pendulums(pend):
    ig = initial_gains(pend(), poses=50)
    f = ig.figures
    assert f.H_rest[0, 0] == pytest.approx(H11_MAX, rel=1e-9)        # the neutral pose: both links straight
    assert f.H_diag_max[0] == pytest.approx(H11_MAX, rel=1e-9)        # the neutral pose is among the samples
    assert f.H_diag_max[1] == pytest.approx(H22, rel=1e-9)
    assert f.H_diag_min[1] == pytest.approx(H22, rel=1e-9)
    assert f.H_diag_min[0] > H11_MAX - 2 * M * L1 * LC * (1 - math.cos(1.0)) - 1e-9
    assert f.tau_G_rest == pytest.approx([0.0, 0.0], abs=1e-12)
    assert f.tau_G_max[1] <= M * 9.81 * LC + 1e-9
    assert f.motor_pole == pytest.approx(C_M ** 2 / (R_A * (J_M + J_G)), rel=1e-9)
    assert f.force_rate == pytest.approx(K * R_S * V / (C_M * R_G), rel=1e-9)


def test_the_dsc_chain_follows_its_rules(pend):
    ig = initial_gains(pend(), poses=50)
    T_host = ig.value("periods.host")
    assert ig.value("periods.ecu") == 1e-3
    mu1 = ig.value("dsc.mu1")
    assert mu1 == pytest.approx(4 * T_host)
    assert ig.value("dsc.mu2") == pytest.approx(mu1 / 2)
    omega = _sig2(0.057 * K * R_S * V / (C_M * R_G))
    assert ig.value("force_control.omega") == omega
    lam2 = _sig2(min(omega, 1 / (3 * mu1)))
    assert ig.value("backstepping.Lambda2") == lam2
    lam1 = _sig2(lam2 / 1.5)
    assert ig.value("backstepping.Lambda1") == lam1
    pole = C_M ** 2 / (R_A * (J_M + J_G))
    assert ig.value("backstepping.Lambda3") == [_sig2(min(pole, 500.0))] * 4
    # no friction: critically damped, Kd = Lambda1 H (below the host-period cap 0.5 H / T_host)
    assert ig.value("backstepping.Kd") == [_sig2(lam1 * H11_MAX), _sig2(lam1 * H22)]
    assert all(c.ok for c in ig.checks), [c.text for c in ig.checks]


def test_static_friction_raises_kd_to_hold_the_target_error(pend):
    lam1 = initial_gains(pend(), poses=20).value("backstepping.Lambda1")
    ig = initial_gains(pend(static=0.2), poses=20, error_target=0.01)
    floor = 0.2 / (lam1 * 0.01)
    assert floor > lam1 * H22
    assert ig.value("backstepping.Kd")[1] == _sig2(min(floor, 0.5 * H22 / ig.value("periods.host")))


def test_periods_come_from_the_bus_load(pend):
    from msk.deploy.busload import bus_load

    r = pend()
    ig = initial_gains(r, poses=10)
    T = ig.value("periods.host")
    assert bus_load(r, 1 / T)["load_worst"] <= 0.7
    assert T == 2e-3 or bus_load(r, 1 / (T - 1e-3))["load_worst"] > 0.7


def test_observer_for_the_slow_sensor(pend):
    ig = initial_gains(pend(), poses=10)
    assert ig.value("observer.joints") == ["hinge"]     # hinge2's 1 kHz sensor reports its velocity
    assert ig.value("observer.h1") == 50.0          # the sensor's 50 Hz
    w_ref = ig.value("backstepping.Lambda1") / 7
    assert ig.value("observer.h2") == _sig2(50.0 * w_ref)
    assert ig.value("trajectory.P") == _sig2(w_ref ** 2)


def test_friction_bounds_from_the_presets(pend):
    ig = initial_gains(pend(static=0.02), poses=10)
    assert ig.value("adaptive.joint_friction.bound") == [-0.01, 0.01]       # the preset's coulomb
    assert ig.value("adaptive.muscle_friction.bound_fraction") == [0.0, 0.2]


def test_the_reader_accepts_the_result(pend, tmp_path):
    import tomli_w

    r = pend(static=0.01)
    ig = initial_gains(r, poses=10)
    p = tmp_path / "control.toml"
    p.write_text(tomli_w.dumps(ig.toml()))
    params = load_control_params(r, p)
    assert np.allclose(params.backstepping.Kd, ig.value("backstepping.Kd"))
    assert params.observer is not None and params.observer.joints == ("hinge",)
    assert params.host_period == ig.value("periods.host")


def test_every_gain_has_a_unit_and_a_rule(anthrob):
    ig = initial_gains(anthrob, poses=20)
    assert ig.gains
    for g in ig.gains:
        assert g.unit and len(g.rule) > 10, g
    # the Anthrob's heavy shoulder axes: critically damped, Kd = Lambda1 max H_ii
    lam1 = ig.value("backstepping.Lambda1")
    assert ig.value("backstepping.Kd")[0] == _sig2(lam1 * ig.figures.H_diag_max[0])
