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
