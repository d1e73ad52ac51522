"""The simulator's compiled kinematic tree against Pinocchio (placements, integration); the muscle Jacobian built
on it is checked in tests/model/test_path.py."""

import numpy as np
import pinocchio as pin
import pytest

from msk import load_robot
from msk.model.tree import forward_kinematics, integrate_config, tree_from_skeleton


@pytest.mark.parametrize("name", ["anthrob", "sphere5"])
def test_tree_matches_pinocchio(name):
    r = load_robot(name)
    m, d = r.model, r.model.createData()
    t = tree_from_skeleton(r.skeleton)
    rng = np.random.default_rng(0)
    nj = m.njoints
    for _ in range(10):
        q = pin.randomConfiguration(m, -np.ones(m.nq), np.ones(m.nq))
        v = rng.standard_normal(m.nv)
        rot, pos = np.zeros((nj, 3, 3)), np.zeros((nj, 3))
        forward_kinematics(t.parent, t.kind, t.idx_q, t.axis, t.rot0, t.pos0, q, rot, pos)
        pin.forwardKinematics(m, d, q)
        for j in range(nj):
            np.testing.assert_allclose(rot[j], d.oMi[j].rotation, atol=1e-12)
            np.testing.assert_allclose(pos[j], d.oMi[j].translation, atol=1e-12)
        out = np.zeros(m.nq)
        integrate_config(t.kind, t.idx_q, t.idx_v, q, v, 0.05, out)
        np.testing.assert_allclose(out, pin.integrate(m, q, 0.05 * v), atol=1e-12)
