"""msk.sim.hand: the simulated hand's target moves along the shortest great arc between waypoints."""

from __future__ import annotations

import numpy as np
import pytest

from msk.model import quaternion as quat
from msk.model.workspace import Workspace
from msk.sim.hand import WorkspaceHand


def test_target_follows_the_explicit_slerp_formula(anthrob):
    """Within a segment the spherical joint's target is (sin((1-s) W) a + sin(s W) b) / sin W with the
    minimum-jerk progress s, cos W = |a.b|, to 1e-12; its velocity is s' times the rotation vector."""
    hand = WorkspaceHand(anthrob, Workspace(anthrob), np.random.default_rng(3))
    hand.target(0.0)                                       # starts the first segment
    j = anthrob.skeleton.joints[0]
    assert j.is_spherical
    qa = quat.to_thesis(hand._a[j.idx_q:j.idx_q + 4])
    qb = quat.to_thesis(hand._b[j.idx_q:j.idx_q + 4])
    b = qb if qa @ qb >= 0 else -qb
    W = np.arccos(min(1.0, qa @ b))
    for frac in (0.1, 0.37, 0.5, 0.9):
        t = frac * hand._T
        s = 10 * frac ** 3 - 15 * frac ** 4 + 6 * frac ** 5
        alpha, v = hand.target(t)
        want = (np.sin((1 - s) * W) * qa + np.sin(s * W) * b) / np.sin(W)
        got = quat.to_thesis(alpha[j.idx_q:j.idx_q + 4])
        assert np.allclose(got, want, atol=1e-12)
        sd = (30 * frac ** 2 - 60 * frac ** 3 + 30 * frac ** 4) / hand._T
        assert np.allclose(np.linalg.norm(v[j.idx_v:j.idx_v + 3]), sd * 2.0 * W, atol=1e-12)


def test_fast_target_equals_scipys_slerp_bit_for_bit(anthrob, sphere5):
    """target() calls scipy's compiled rotation kernels directly; the reference path through the Slerp
    objects gives the very same bits over several segments (so a session does not change)."""
    import msk.sim.hand as hand_mod

    assert hand_mod._FAST
    for robot in (anthrob, sphere5):
        fast = WorkspaceHand(robot, Workspace(robot), np.random.default_rng(5))
        ref = WorkspaceHand(robot, Workspace(robot), np.random.default_rng(5))
        for k in range(400):
            t = 0.01 * k
            a, v = fast.target(t)
            hand_mod._FAST = False
            try:
                b, w = ref.target(t)
            finally:
                hand_mod._FAST = True
            assert a.tobytes() == b.tobytes() and v.tobytes() == w.tobytes()


def test_targets_of_a_segment_equal_target_bit_for_bit(anthrob, sphere5):
    """targets(times) (one call of scipy's kernels for all times) gives target(t)'s numbers."""
    for robot in (anthrob, sphere5):
        hand = WorkspaceHand(robot, Workspace(robot), np.random.default_rng(9), speed=0.8)
        t = 0.0
        for _ in range(6):
            a0, v0 = hand.target(t)   # starts a segment
            times = np.linspace(t + 1e-3, hand.segment_end() - 1e-3, 17)
            qa, va = hand.targets(times)
            for r, tt in enumerate(times):
                a, v = hand.target(float(tt))
                np.testing.assert_array_equal(qa[r], a)
                np.testing.assert_array_equal(va[r], v)
            t = hand.segment_end()
        with pytest.raises(ValueError):
            hand.targets(np.array([hand.segment_end() + 1.0]))


def test_segment_key_and_rotvec_equal_scipys_slerp_bit_for_bit():
    """The segment's key rotation and rotation vector, from scipy's kernels, are Slerp's own: random pairs,
    nearly equal pairs and antipodal ones (the same rotation), off unit norm."""
    from scipy.spatial.transform import Rotation, Slerp

    from msk.sim.hand import _key_and_rotvec

    rng = np.random.default_rng(11)
    for k in range(3000):
        a = rng.normal(size=4)
        b = {0: rng.normal(size=4), 1: a + 1e-7 * rng.normal(size=4), 2: -1.3 * a}[k % 3]
        r = Rotation.from_quat(np.stack([a, b]))
        slerp = Slerp([0.0, 1.0], r)
        key, w = _key_and_rotvec(a, b)
        assert key.tobytes() == np.asarray(slerp.rotations.as_quat(), dtype=float).reshape(1, 4).tobytes()
        assert w.tobytes() == (r[0].inv() * r[1]).as_rotvec().tobytes()
        assert w.reshape(1, 3).tobytes() == np.asarray(slerp.rotvecs, dtype=float).reshape(1, 3).tobytes()
