"""benchmarks/mjcf_tendons.py: the MJCF of an msk robot has MuJoCo tendons as long as msk's muscle paths.

MuJoCo is a benchmark-only extra (pyproject.toml ``bench``); without it the test is skipped.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

mujoco = pytest.importorskip("mujoco")


@pytest.mark.parametrize("name", ["anthrob", "sphere5", str(ROOT / "benchmarks" / "robots" / "leg9")])
def test_tendon_lengths_equal_msks_paths(name):
    from mjcf_tendons import robot_to_mjcf

    from msk import load_robot
    from msk.model.workspace import Workspace
    from msk.sim.plant import Plant

    robot = load_robot(name)
    model = mujoco.MjModel.from_xml_string(robot_to_mjcf(robot))
    data = mujoco.MjData(model)
    assert model.ntendon == len(robot.muscles) and model.nu == len(robot.muscles)
    plant = Plant(robot)
    wrapped = np.zeros(len(robot.muscles), dtype=bool)
    for a in Workspace(robot).sample(np.random.default_rng(0), 100):
        for j in robot.skeleton.joints:
            adr = model.jnt_qposadr[model.joint(j.name).id]
            if j.is_spherical:
                x, y, z, w = a[j.idx_q:j.idx_q + 4]
                data.qpos[adr:adr + 4] = [w, x, y, z]        # MuJoCo's ball joint: w first
            else:
                data.qpos[adr] = a[j.idx_q]
        mujoco.mj_fwdPosition(model, data)
        plant._geometry(a)
        wrapped |= plant._wstatus > 0
        assert np.allclose(data.ten_length, plant.l, rtol=0, atol=1e-9)
    assert wrapped.any() or not any(mu.wrap for mu in robot.muscles)   # the wraps were exercised


def test_leg9_is_a_valid_robot():
    from msk import load_robot

    r = load_robot(ROOT / "benchmarks" / "robots" / "leg9" / "robot.toml")
    kinds = {w.kind for mu in r.muscles for w in mu.wrap}
    assert len(r.muscles) == 9 and kinds == {"sphere", "cylinder"}
    assert [j.kind for j in r.skeleton.joints] == ["spherical", "revolute"]
