"""The simulator's compiled dynamics against Pinocchio (RNEA, CRBA, ABA), and the two plant paths agree."""

import numpy as np
import pinocchio as pin
import pytest

from msk import load_robot
from msk.control.gains import default_ecu_gains
from msk.ecu import low_level as ll
from msk.model.tree import tree_from_skeleton
from msk.sim.dynamics import body_inertias, mass_matrix_and_bias
from msk.sim.plant import Plant, PlantOptions


@pytest.mark.parametrize("name", ["anthrob", "sphere5", "hopper2"])
def test_mass_matrix_bias_and_forward_dynamics_match_pinocchio(name, request):
    robot = request.getfixturevalue(name) if name == "hopper2" else load_robot(name)
    sk = robot.skeleton
    t = tree_from_skeleton(sk)
    inertia = body_inertias(sk)
    g = np.array(sk.model.gravity.linear)
    m, d = sk.model, sk.model.createData()
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = pin.randomConfiguration(m, -np.ones(m.nq), np.ones(m.nq))
        v = rng.standard_normal(m.nv)
        tau = rng.standard_normal(m.nv)
        H = np.zeros((m.nv, m.nv))
        b = np.zeros(m.nv)
        mass_matrix_and_bias(t.parent, t.kind, t.idx_q, t.idx_v, t.axis, t.rot0, t.pos0, inertia, g, q, v, H, b)
        np.testing.assert_allclose(H, sk.mass_matrix(q), atol=1e-12)
        np.testing.assert_allclose(b, pin.nonLinearEffects(m, d, q, v), atol=1e-10)
        np.testing.assert_allclose(np.linalg.solve(H, tau - b), pin.aba(m, d, q, v, tau), rtol=1e-9, atol=1e-9)


def test_compiled_and_pinocchio_paths_give_the_same_run():
    robot = load_robot("anthrob")
    runs = []
    for dyn in ("compiled", "pinocchio"):
        p = Plant(robot, PlantOptions(dynamics=dyn, sensor_noise=False))
        a = robot.skeleton.neutral()
        a[-1] = 0.6
        p.reset(a, forces=3.0)
        p.configure_ecus(ll.MODE_FORCE_SS, default_ecu_gains(robot))
        p.setpoint[:, 0] = np.linspace(2.0, 12.0, 11)
        p.enabled[:] = True
        rec = p.run_ticks(1000)
        runs.append((rec.alpha, rec.f_drive, p.state.theta.copy()))
    for x, y in zip(runs[0], runs[1], strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-6, atol=1e-8)
