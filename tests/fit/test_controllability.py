"""msk.fit.controllability: Section 4.4's two conditions."""

from __future__ import annotations

import numpy as np

from msk.fit.controllability import positive_nullspace_margin, tendon_controllability


def test_antagonistic_pair_is_controllable():
    L = np.array([[0.02], [-0.03]])          # one joint, flexor and extensor
    assert positive_nullspace_margin(L) > 0.5


def test_muscles_pulling_one_way_are_not():
    L = np.array([[0.02], [0.03]])
    assert positive_nullspace_margin(L) == 0.0


def test_shares_and_example():
    good = np.array([[0.02, 0.0], [-0.02, 0.01], [0.0, -0.02], [0.01, 0.02]])
    one_way = np.array([[0.02, 0.01], [0.01, 0.02], [0.02, 0.02], [0.01, 0.01]])
    rank_def = np.array([[0.02, 0.0], [-0.02, 0.0], [0.01, 0.0], [-0.01, 0.0]])
    J = np.stack([good, good, one_way, rank_def])
    A = np.arange(4.0)[:, None] * np.ones((4, 3))
    r = tendon_controllability(J, A)
    assert r.n_poses == 4
    assert np.isclose(r.share_rank_deficient, 0.25)
    assert np.isclose(r.share_no_positive_nullspace, 0.25)
    assert np.isclose(r.share_uncontrollable, 0.5)
    assert r.example is not None and not r.example["controllable"]
    assert r.example["alpha"][0] in (2.0, 3.0)
    d = r.to_dict()
    assert d["share_uncontrollable"] == 0.5 and "example" in d


def test_no_poses():
    r = tendon_controllability(np.zeros((0, 3, 2)), np.zeros((0, 2)))
    assert r.n_poses == 0 and r.example is None
