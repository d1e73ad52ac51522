"""Physics of the simulated plant by invariants: energy, exact geometry, Eq. 5.5, slack tendons, statics,
determinism and faults."""

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from scipy.optimize import nnls

from msk import load_robot
from msk.control.gains import default_ecu_gains
from msk.core.errors import FaultError
from msk.ecu import low_level as ll
from msk.model.actuator import holding_voltage
from msk.model.path import MusclePaths
from msk.sim.plant import Plant, PlantOptions

REPO = Path(__file__).resolve().parents[2]


def _energy(robot, state):
    m, d = robot.model, robot.model.createData()
    return (pin.computeKineticEnergy(m, d, state.alpha, state.v)
            + pin.computePotentialEnergy(m, d, state.alpha))


def _slack(plant):
    plant.state.theta[:] = -50.0  # tendons far from taut: no muscle force anywhere


@pytest.mark.parametrize("substeps", [1, 10])
def test_passive_skeleton_conserves_energy(anthrob, substeps):
    """No friction, no muscle force, no joint stops: the skeleton's energy drifts little over 2 s and less with
    a finer step (semi-implicit Euler).  Measured drift, relative to the kinetic energy scale: printed."""
    p = Plant(anthrob, PlantOptions(friction="none", limit_stiffness=0.0, substeps=substeps, sensor_noise=False))
    a = anthrob.skeleton.neutral()
    a[-1] = 0.8
    p.reset(a, v=np.array([0.8, -0.5, 0.3, 1.0]))
    _slack(p)
    p._forces()
    e0 = _energy(anthrob, p.state)
    k0 = pin.computeKineticEnergy(anthrob.model, anthrob.model.createData(), p.state.alpha, p.state.v)
    es = []
    for _ in range(20):
        p.run_ticks(100)
        es.append(_energy(anthrob, p.state))
    drift = np.max(np.abs(np.array(es) - e0)) / k0
    print(f"energy drift over 2 s, {substeps} substep(s): {drift:.2e} of the initial kinetic energy")
    assert np.all(p.f_drive == 0.0)
    assert drift < (3e-2 if substeps == 1 else 3e-3)  # first order in the step: 2.3e-2 and 2.3e-3 measured


def test_plant_geometry_is_the_exact_path_model(anthrob, sphere5):
    # leg9: sphere and cylinder obstacles on moving bodies, muscles across one or both joints; arm2: a
    # cylinder on the upper arm for a muscle spanning only the elbow
    extra = [load_robot(REPO / "benchmarks" / "robots" / "leg9"),
             load_robot(REPO / "docs" / "examples" / "arm2" / "robot.toml")]
    for robot in (anthrob, sphere5, *extra):
        p = Plant(robot)
        mp = MusclePaths(robot)
        for _ in range(5):
            a = robot.skeleton.normalize(pin.randomConfiguration(robot.model, -np.ones(robot.model.nq),
                                                                 np.ones(robot.model.nq)))
            l1, L1 = p.lengths_and_jacobian(a)
            l2, L2, _ = mp.reference_lengths_and_jacobian(a)   # Pinocchio's frame Jacobians
            np.testing.assert_allclose(l1, l2, atol=1e-12)
            np.testing.assert_allclose(L1, L2, atol=1e-12)


def test_constant_voltage_steady_state_matches_eq_5_5(sphere5):
    """With the link held still, a constant voltage winds each tendon until the spring force balances the stalled
    motor: f = c_M c_F r_G v / (R_A R_S), i.e. Eq. 5.5 read backwards."""
    p = Plant(sphere5, PlantOptions(sensor_noise=False, friction="none"))
    a = sphere5.skeleton.neutral()
    f_target = np.array([10.0, 20.0, 5.0, 15.0, 8.0])
    # the stalled motor winds the spring with a time constant (c_M r_G)^2 c_F / (R_A K R_S^2) ~ 14 s: start
    # 1 % off the target and wait three time constants
    p.reset(a, forces=0.99 * f_target)
    p.set_hand(a, stiffness=2000.0, damping=20.0)
    volts = np.array([holding_voltage(mu.actuator, mu.spindle_radius, f)
                      for mu, f in zip(sphere5.muscles, f_target, strict=True)])
    p.configure_ecus(ll.MODE_VOLTAGE)
    p.setpoint[:, 0] = volts
    p.enabled[:] = True
    p.run_ticks(40000)
    np.testing.assert_allclose(p.f_drive, f_target, rtol=2e-3)
    assert np.all(np.abs(p.state.theta_dot) < 1e-3)


def test_slack_muscle_pulls_nothing(sphere5):
    p = Plant(sphere5, PlantOptions(sensor_noise=False))
    p.reset(sphere5.skeleton.neutral(), forces=3.0)
    assert np.allclose(p.f_drive, 3.0)
    p.state.theta[0] -= 0.5  # unwind muscle 0 by 3 mm: slack
    p._forces()
    assert p.f_drive[0] == 0.0 and p.f_load[0] == 0.0
    assert np.all(p.f_drive[1:] > 0)


def test_holds_a_pose_against_gravity_with_inverse_statics(anthrob):
    """Forces from inverse statics (-L^T f = tau_G, f >= f_min by non-negative least squares, no QP) and the
    ECUs holding the corresponding spindle angles keep the abducted arm where it is."""
    sk = anthrob.skeleton
    q = np.array([-np.sin(0.25), 0.0, 0.0, np.cos(0.25)])  # 0.5 rad abduction
    a = np.concatenate([q, [0.6]])
    p = Plant(anthrob, PlantOptions(sensor_noise=False))
    l, L = p.lengths_and_jacobian(a)
    tau_g = sk.gravity(a)
    fmin = np.full(len(anthrob.muscles), 3.0)
    y, res = nnls(-L.T, tau_g + L.T @ fmin)
    f = fmin + y
    assert res < 1e-6
    np.testing.assert_allclose(-L.T @ f, tau_g, atol=1e-6)
    p.reset(a, forces=f)

    p.configure_ecus(ll.MODE_POSITION, default_ecu_gains(anthrob))
    p.setpoint[:, 0] = p.state.theta
    p.enabled[:] = True
    dev = []
    for _ in range(10):
        p.run_ticks(100)
        dev.append(np.linalg.norm(sk.error(p.state.alpha, a)))
    assert max(dev) < 0.02


def test_same_seed_same_result(anthrob):
    from msk.sim.backend import SimBackend

    def run(seed):
        be = SimBackend(anthrob, seed=seed)
        be.start(forces=2.0)
        be.configure(ll.MODE_FORCE_SS, default_ecu_gains(anthrob))
        be.command(np.full(11, 2.0))
        out = [np.concatenate([m.alpha, m.force, m.theta]) for m in (be.step() for _ in range(40))]
        be.shutdown()
        return np.array(out)

    a, b, c = run(7), run(7), run(8)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_diverging_state_is_a_fault_not_nan(sphere5):
    p = Plant(sphere5, PlantOptions(velocity_bound=1.0))
    p.reset(sphere5.skeleton.neutral())
    p.tau_ext[:] = [5.0, 0.0, 0.0]
    with pytest.raises(FaultError) as e:
        p.run_ticks(2000)
    assert e.value.kind == "diverged"
    assert np.all(np.isfinite(p.state.v))


def test_progressive_spring_force_and_steady_state(tmp_path):
    """A progressive spring (f = K0/b (exp(b dx) - 1), Eq. 4.29) in the plant: the tendon force follows the
    law for the stretch the plant holds, and the stalled motor still balances it as Eq. 5.5 says."""
    import shutil

    src = load_robot("sphere5").directory
    for f in ("robot.toml", "sphere5.xml", "control.toml"):
        shutil.copy(src / f, tmp_path / f)
    text = (tmp_path / "robot.toml").read_text()
    text = text.replace('ecu = { node = 1, channel = 0 }',
                        'ecu = { node = 1, channel = 0 }\nspring = { kind = "progressive", hardening = 60.0 }', 1)
    (tmp_path / "robot.toml").write_text(text)
    robot = load_robot(tmp_path / "robot.toml")
    mu = robot.muscles[0]
    assert mu.spring.kind == "progressive"
    p = Plant(robot, PlantOptions(sensor_noise=False, friction="none"))
    a = robot.skeleton.neutral()
    p.reset(a, forces=20.0)
    dx = mu.spindle_radius * p.state.theta[0] + p.l[0] - p.l0[0]
    np.testing.assert_allclose(p.f_drive[0], 5000.0 / 60.0 * np.expm1(60.0 * dx), rtol=1e-12)
    np.testing.assert_allclose(p.f_drive[0], 20.0, rtol=1e-12)
    p.set_hand(a, stiffness=2000.0, damping=20.0)
    p.configure_ecus(ll.MODE_VOLTAGE)
    p.setpoint[:, 0] = holding_voltage(mu.actuator, mu.spindle_radius, 20.0)
    p.enabled[:] = True
    p.run_ticks(3000)
    np.testing.assert_allclose(p.f_drive[0], 20.0, rtol=2e-3)


def test_a_slip_lengthens_the_tendon_at_once(anthrob):
    """slip: l0 grows by dl, so a taut linear tendon loses K dl of its force (Eq. 4.29-4.30), nothing else."""
    p = Plant(anthrob, PlantOptions(sensor_noise=False))
    p.reset(anthrob.skeleton.neutral(), forces=20.0)
    i = anthrob.muscle_names.index("triceps")
    K = anthrob.muscles[i].spring.stiffness
    l0 = p.l0
    p.slip(i, 0.004)
    np.testing.assert_allclose(p.f_drive[i], 20.0 - K * 0.004, rtol=1e-12)
    assert p.l0[i] == pytest.approx(l0[i] + 0.004, abs=1e-15)
    others = np.arange(p.m) != i
    np.testing.assert_allclose(p.f_drive[others], 20.0, rtol=1e-12)
    p.slip(i, 0.010)  # more than the stretch f/K: slack, no force
    assert p.f_drive[i] == 0.0 and p.f_load[i] == 0.0


def test_a_ruptured_tendon_pulls_nothing_and_its_motor_spins_free(anthrob):
    """rupture: no force at either end, for good; under a held voltage V the unloaded motor runs up to its
    no-load speed, the steady state of Eq. 4.25-4.28 with f = 0 worked out by hand: i_A = (V - c_M r_G w) / R_A
    and c_F c_M i_A = mu_V w give the spindle speed w = c_F c_M V / (mu_V R_A + c_F c_M^2 r_G)."""
    p = Plant(anthrob, PlantOptions(sensor_noise=False, friction="none"))
    a = anthrob.skeleton.neutral()
    p.reset(a, forces=10.0)
    p.set_hand(a, stiffness=2000.0, damping=20.0)
    i = anthrob.muscle_names.index("biceps")
    p.rupture(i)
    assert p.ruptured[i] and p.f_drive[i] == 0.0 and p.f_load[i] == 0.0
    assert p.f_drive[np.arange(p.m) != i].min() > 9.0
    V = 6.0
    p.configure_ecus(ll.MODE_VOLTAGE)
    p.setpoint[:, 0] = 0.0
    p.setpoint[i, 0] = V
    p.enabled[:] = False
    p.enabled[i] = True
    p.run_ticks(2000)
    act = anthrob.muscles[i].actuator
    cF, cM, rG, RA, muV = act.gear_efficiency, act.torque_constant, act.gear_ratio, act.resistance, \
        act.viscous_friction
    w = cF * cM * V / (muV * RA + cF * cM * cM * rG)
    assert p.state.theta_dot[i] == pytest.approx(w, rel=1e-6)
    assert p.f_drive[i] == 0.0 and p.f_load[i] == 0.0
    # a reset keeps it broken
    p.reset(a, forces=10.0)
    assert p.f_drive[i] == 0.0
