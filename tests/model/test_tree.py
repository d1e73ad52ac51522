"""The simulator's compiled kinematic tree against Pinocchio (placements, point Jacobians, integration)."""

import numpy as np
import pinocchio as pin
import pytest

from msk import load_robot
from msk.model.tree import forward_kinematics, integrate_config, point_jacobian, tree_from_skeleton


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
        pin.computeJointJacobians(m, d, q)
        for j in range(nj):
            np.testing.assert_allclose(rot[j], d.oMi[j].rotation, atol=1e-12)
            np.testing.assert_allclose(pos[j], d.oMi[j].translation, atol=1e-12)
        for j in range(1, nj):
            x = pos[j] + rot[j] @ rng.uniform(-0.1, 0.1, 3)
            jac = np.zeros((3, m.nv))
            point_jacobian(t.parent, t.kind, t.idx_v, t.axis, rot, pos, j, x, jac)
            jw = pin.getJointJacobian(m, d, j, pin.ReferenceFrame.WORLD)
            np.testing.assert_allclose(jac, jw[:3] - pin.skew(x) @ jw[3:], atol=1e-12)
        out = np.zeros(m.nq)
        integrate_config(t.kind, t.idx_q, t.idx_v, q, v, 0.05, out)
        np.testing.assert_allclose(out, pin.integrate(m, q, 0.05 * v), atol=1e-12)
