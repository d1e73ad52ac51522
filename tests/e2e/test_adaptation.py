"""``msk run --adapt-model`` on the Anthrob with DSC, end to end (issue 16's targets on a plant of its own: the
seed here is none of docs/adaptation.md's): every anchor moved by N(0, 3 mm) per axis; by the third repetition
the adapted model tracks at most half as badly as the frozen one and within 1.5x of the nominal figure, and the
saved model keeps the gain without adaptation."""

from __future__ import annotations

import json

import pytest

NOMINAL = 0.0143          # rad, `msk run -c dsc` on the nominal plant, repetition 0 (README)


def _run(run_msk, *args):
    code, out, err = run_msk("run", "-c", "dsc", "--json", *args)
    assert code == 0, err
    s = json.loads(out)
    assert s["events"] == []                  # no false alarm on a plant that only differs in its anchors
    return [r["dq_mean"] for r in s["metrics"]], s


@pytest.mark.slow
def test_adapt_model_learns_moved_anchors(run_msk, tmp_path):
    plant = tmp_path / "anchors.toml"
    plant.write_text('seed = 5\ndescription = "anchors 3 mm"\n[muscles]\nanchor_offset = 0.003\n')
    frozen, _ = _run(run_msk, "--plant", str(plant), "-o", str(tmp_path / "f.parquet"))
    adapted, s = _run(run_msk, "--plant", str(plant), "--repeat", "3", "--adapt-model", "--save-model",
                      str(tmp_path / "model"), "-o", str(tmp_path / "a.parquet"))
    assert frozen[0] > 1.5 * NOMINAL                         # the plant matters
    assert adapted[-1] <= 0.5 * frozen[0] and adapted[-1] <= 1.5 * NOMINAL
    torque = s["adaptation"]["torque"]
    assert torque["samples"] > 5000 and torque["rms_adapted_nm"] < 0.5 * torque["rms_frozen_nm"]
    saved, _ = _run(run_msk, "--plant", str(plant), "--jacobian", str(tmp_path / "model"),
                    "-o", str(tmp_path / "s.parquet"))
    assert saved[0] <= 1.5 * NOMINAL
