"""Workspace sampling, swing-twist decomposition and coverage cells."""

from pathlib import Path

import numpy as np

from msk import load_robot
from msk.model import quaternion as quat
from msk.model.workspace import Workspace, swing_twist

REPO = Path(__file__).resolve().parents[2]


def test_swing_twist_recovers_its_parts():
    rng = np.random.default_rng(1)
    a = np.array([0.0, 0.0, 1.0])
    for _ in range(50):
        tilt = rng.uniform(0, 1.2)
        phi = rng.uniform(0, 2 * np.pi)
        psi = rng.uniform(-1.0, 1.0)
        q = quat.product(quat.from_axis_angle([np.cos(phi), np.sin(phi), 0.0], tilt), quat.from_axis_angle(a, psi))
        sw, tw = swing_twist(q, a)
        assert abs(tw - psi) < 1e-9
        assert abs(np.linalg.norm(sw) - tilt) < 1e-9
        assert abs(sw @ a) < 1e-12


def test_samples_lie_in_the_workspace_and_cells_are_in_range():
    r = load_robot("anthrob")
    ws = Workspace(r)
    rng = np.random.default_rng(2)
    poses = ws.sample(rng, 300)
    assert all(ws.contains(p, margin=1e-9) for p in poses)
    cells = {ws.cell(p) for p in poses}
    assert len(cells) > 100
    assert 0 < ws.n_cells
    # the shoulder's tilt stays within its cone: quaternions stay far from w = 0 (hemisphere flip)
    w = poses[:, 3]
    assert np.all(w >= np.cos(0.5 * (1.1 + 0.6)) - 1e-9)


def test_bin_is_numpy_clip_then_int():
    """Workspace cells bin with int(np.clip(x, 0, n - 1)) written without numpy scalars: same integers."""
    import pytest

    from msk.model.workspace import _bin

    xs = [-3.2, -0.0, 0.0, 1e-300, 0.49, 1.0, 2.999999, 3.0, 3.5, 11.0, 1e9]
    for n in (1, 4, 12):
        for x in xs:
            assert _bin(x, n) == int(np.clip(x, 0, n - 1))
    with pytest.raises(ValueError):
        _bin(float("nan"), 4)


def _poses(robot, ws, seed):
    """3000 poses sampled in the workspace, 3000 random ones mostly outside it, and the neutral pose."""
    sk = robot.skeleton
    rng = np.random.default_rng(seed)
    return np.vstack([ws.sample(rng, 3000),
                      [sk.normalize(sk.neutral() + rng.standard_normal(sk.nq)) for _ in range(3000)],
                      [sk.neutral()]])


def test_cell_equals_its_swing_twist_reference(anthrob, sphere5):
    """cell() (the compiled cells() of one pose) gives cell_reference()'s index (swing_twist and the bins)
    for poses all over the workspace and outside it."""
    for robot in (anthrob, sphere5):
        ws = Workspace(robot)
        poses = _poses(robot, ws, 4)
        assert [ws.cell(a) for a in poses] == [ws.cell_reference(a) for a in poses]


def test_cells_of_many_poses_are_the_reference_cell_of_each(anthrob, sphere5):
    """cells() over the rows gives cell_reference()'s index for each pose (inside, outside, at the neutral
    pose, a quaternion with w < 0), on robots with a ball joint and with hinges only; a NaN raises ValueError."""
    import pytest

    for robot in (anthrob, sphere5, load_robot(REPO / "docs" / "examples" / "arm2" / "robot.toml")):
        ws = Workspace(robot)
        sk = robot.skeleton
        poses = _poses(robot, ws, 5)
        flipped = poses.copy()
        for j in sk.joints:
            if j.is_spherical:
                flipped[:, j.idx_q:j.idx_q + 4] *= -1.0
        for p in (poses, flipped):
            got = ws.cells(p)
            assert got.dtype == np.int64
            assert got.tolist() == [ws.cell_reference(a) for a in p]
        bad = poses[:3].copy()
        bad[1, 0] = np.nan
        with pytest.raises(ValueError):
            ws.cells(bad)


def test_sample_equals_its_quaternion_reference(anthrob, sphere5):
    """The written-out sample() gives the reference path's poses bit for bit and draws the same numbers."""
    for robot in (anthrob, sphere5):
        ws = Workspace(robot)
        for shrink in (1.0, 0.6):
            a, b = np.random.default_rng(8), np.random.default_rng(8)
            assert ws.sample(a, 500, shrink).tobytes() == ws.sample(b, 500, shrink, fast=False).tobytes()
            assert a.random() == b.random()
