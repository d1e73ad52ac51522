"""msk.fit.artifact: the model directory round-trips; bad directories are reported, never a traceback."""

from __future__ import annotations

import json

import numpy as np
import pytest
from fit_synth import random_model, random_poses

from msk.core.errors import DataFileError
from msk.fit import load_muscle_model
from msk.fit.model_file import SCHEMA, save_model


@pytest.fixture
def saved(anthrob, tmp_path):
    rng = np.random.default_rng(0)
    mm = random_model(anthrob, rng, domain_alphas=random_poses(anthrob, 2000, rng))
    d = save_model(mm, tmp_path / "model", extra={"metrics": [{"name": "x"}]})
    return mm, d


def test_round_trip_is_exact(anthrob, saved):
    mm, d = saved
    back = load_muscle_model(d)
    A = random_poses(anthrob, 10, np.random.default_rng(1))
    assert np.array_equal(back.lengths_batch(A), mm.lengths_batch(A))
    assert np.array_equal(back.jacobian_batch(A), mm.jacobian_batch(A))
    assert np.array_equal(back.in_domain(A), mm.in_domain(A))
    meta = json.loads((d / "metadata.json").read_text())
    assert meta["schema"] == SCHEMA and meta["robot"] == "anthrob"
    assert meta["muscles"] == anthrob.muscle_names and meta["metrics"] == [{"name": "x"}]


def test_not_a_model_directory(tmp_path):
    with pytest.raises(DataFileError, match="not a directory"):
        load_muscle_model(tmp_path / "missing")
    with pytest.raises(DataFileError, match="no metadata.json"):
        load_muscle_model(tmp_path)


def test_wrong_schema_and_missing_weights(saved):
    _, d = saved
    meta = json.loads((d / "metadata.json").read_text())
    (d / "model.npz").rename(d / "gone.npz")
    with pytest.raises(DataFileError, match="weights file model.npz is missing"):
        load_muscle_model(d)
    (d / "gone.npz").rename(d / "model.npz")
    meta["schema"] = "gains/1"
    (d / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(DataFileError, match="schema 'gains/1'"):
        load_muscle_model(d)
    (d / "metadata.json").write_text("{not json")
    with pytest.raises(DataFileError, match="cannot read the model metadata"):
        load_muscle_model(d)


def test_inconsistent_arrays(saved):
    _, d = saved
    with np.load(d / "model.npz") as z:
        arr = {k: z[k] for k in z.files}
    del arr["mlp0_W1"]
    np.savez(d / "model.npz", **arr)
    with pytest.raises(DataFileError, match="incomplete or inconsistent"):
        load_muscle_model(d)


def test_lengths_print_in_mm_with_fixed_decimals():
    from msk.fit.artifact import mm, mm2

    assert mm(0.15e-3) == "0.150" and mm(1.498e-4) == "0.150" and mm(0.0123) == "12.300"
    assert mm2(0.15e-3 ** 2) == "0.0225"
    assert mm(float("nan")) == mm(None) == "–"


def _fake_result(rmse):  # type: ignore[no-untyped-def]
    from types import SimpleNamespace as NS

    from msk.fit.fitting import FitSettings, MuscleFit

    fits = [MuscleFit("biceps", "mlp", ["elbow"], 900, 200, rmse, 0.1e-3, rmse ** 2, 0.99995,
                      "2x32 tanh + poly3", 3, 0.12e-3),
            MuscleFit("triceps", "polynomial", ["elbow"], 900, 200, 0.05e-3, 0.04e-3, 0.05e-3 ** 2, 0.99999,
                      "degree 4", 4, 0.05e-3)]
    data = NS(paths=["s.parquet"], session=np.zeros(1100, dtype=int), setpoints=np.array([2.0]))
    ctrl = NS(n_poses=10, share_uncontrollable=0.0, share_rank_deficient=0.0, share_no_positive_nullspace=0.0,
              example=None)
    return NS(model=NS(robot_name="anthrob"), data=data, settings=FitSettings(), pose_delays={}, poor=[],
              muscles=fits, controllability=ctrl, warnings=[])


def test_summary_reports_errors_in_mm():
    from msk.fit.artifact import summary_markdown

    text = summary_markdown(_fake_result(0.15e-3), [])
    row = next(line for line in text.splitlines() if line.startswith("| biceps"))
    assert "| 0.150 |" in row and "| 0.0225 |" in row and "| 0.100 |" in row   # RMSE, MSE, MAE
    assert "RMSE [mm]" in text and "MSE [mm^2]" in text
    table = text.split("## Validation errors")[1].split("## Tendon")[0]
    assert not any(c in table for c in ("e-0", "e+0"))
