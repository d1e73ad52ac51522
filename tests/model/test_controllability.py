"""msk.model.controllability: the one-pose test of Section 4.4 on Jacobians whose answer is known by hand."""

from __future__ import annotations

import numpy as np

from msk.model.controllability import pose_controllable


def test_antagonist_pairs_are_controllable_and_one_missing_is_not():
    # two joints, each with a flexor and an extensor: f = (1, 1, 1, 1) produces no torque, rank 2
    L = np.array([[0.02, 0.0], [-0.02, 0.0], [0.0, 0.01], [0.0, -0.01]])
    assert pose_controllable(L) == (True, "")
    ok, why = pose_controllable(L[[0, 2, 3]])  # no extensor of joint 0: it can only be flexed
    assert not ok and "no all-positive force" in why
    ok, why = pose_controllable(L[:, [0]][:1])  # one muscle for one joint: it pulls one way only
    assert not ok


def test_too_few_muscles_or_a_rank_deficient_jacobian():
    ok, why = pose_controllable(np.array([[0.02, 0.01], [-0.02, -0.01]]))  # both rows parallel: rank 1
    assert not ok and "rank(L^T) < 2" in why
    ok, why = pose_controllable(np.array([[0.02, 0.0]]))
    assert not ok and "1 muscles for 2" in why
    # three muscles at 120 degrees in a plane: controllable (a positive null vector (1, 1, 1))
    a = np.radians([90.0, 210.0, 330.0])
    assert pose_controllable(0.02 * np.column_stack([np.cos(a), np.sin(a)]))[0]
