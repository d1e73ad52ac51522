"""msk.control.gains: the force loops a gains file closes are checked before they reach an ECU."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from msk.control.force_design import build_muscle_model, discretize_zoh
from msk.control.gains import check_force_loops, default_gains, force_loop_radius
from msk.core.errors import InputError


@pytest.mark.parametrize("name", ["anthrob", "sphere5", "hopper2"])
def test_the_designed_gains_close_stable_force_loops(name, request):
    robot = request.getfixturevalue(name)
    gains = default_gains(robot)
    for mg in gains.muscles:
        assert 0.0 < force_loop_radius(mg, robot.muscle(mg.name), gains.period) < 1.0
    check_force_loops(gains, robot, "designed")


def test_the_radius_is_that_of_the_zoh_loop_worked_by_hand(sphere5):
    """Against the closed loop built here from Eq. 4.33 and the ZOH of Eq. 5.10-5.12: with k = 0 the loop is
    the open plant (its poles are exp(eig(A) T)), and a design's own poles are where they were placed."""
    gains = default_gains(sphere5)
    mg = gains.muscles[0]
    m = sphere5.muscle(mg.name)
    model = build_muscle_model(m, mg.operating_force)
    open_poles = np.exp(np.linalg.eigvals(model.A) * gains.period)
    zero = dataclasses.replace(mg, k=np.zeros(3))
    assert force_loop_radius(zero, m, gains.period) == pytest.approx(np.abs(open_poles).max(), rel=1e-9)
    ad, bd = discretize_zoh(model.A, model.b, gains.period)
    placed = np.abs(np.linalg.eigvals(ad - np.outer(bd, mg.k))).max()
    assert force_loop_radius(mg, m, gains.period) == pytest.approx(placed, rel=1e-12)


@pytest.mark.parametrize("scale", [1e30, -1.0, 200.0])
def test_a_feedback_that_destabilises_a_loop_is_refused_naming_the_muscle(anthrob, scale):
    gains = default_gains(anthrob)
    bad = dataclasses.replace(gains.muscles[3], k=np.asarray(gains.muscles[3].k) * scale)
    gains = dataclasses.replace(gains, muscles=(*gains.muscles[:3], bad, *gains.muscles[4:]))
    with pytest.raises(InputError, match=rf"gains.toml: muscle {bad.name}: .*unstable.*msk tune-force"):
        check_force_loops(gains, anthrob, "gains.toml")


def test_msk_run_refuses_an_unstable_gains_file_with_exit_2(tmp_path, run_msk):
    import tomllib

    import tomli_w

    from msk.io.gains_toml import gains_toml
    from msk.model.robot import load_robot

    robot = load_robot("sphere5")
    doc = tomllib.loads(gains_toml(default_gains(robot), robot))
    doc["muscles"][1]["k"] = [x * 1e30 for x in doc["muscles"][1]["k"]]
    path = tmp_path / "gains.toml"
    path.write_text(tomli_w.dumps(doc))
    code, out, err = run_msk("run", "-c", "dsc", "-r", "sphere5", "--jacobian", "geometric", "--gains", str(path),
                             "-o", str(tmp_path / "run.parquet"))
    assert code == 2, err
    assert f"muscle {robot.muscles[1].name}" in err and "unstable" in err and "Traceback" not in err
    assert not (tmp_path / "run.parquet").exists()
