"""``msk fit-jacobian``: JSON and table output, the artifact, and bad input (exit 2) / poor fits (exit 1)."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from fit_synth import write_synthetic_session

FAST = ["--epochs", "4", "--hidden", "8", "--ensemble", "1", "--threads", "1"]


@pytest.fixture(scope="module")
def session(anthrob, tmp_path_factory):
    p = tmp_path_factory.mktemp("cli") / "s.parquet"
    write_synthetic_session(p, anthrob, duration=90.0, seed=5)
    return p


def _rewrite(src, dst, edit):
    t = pq.read_table(src)
    meta = t.schema.metadata
    t = edit(t)
    pq.write_table(t.replace_schema_metadata(meta), dst)


def test_json_output_and_artifact(run_msk, session, tmp_path):
    out = tmp_path / "model"
    code, stdout, stderr = run_msk("fit-jacobian", str(session), "--robot", "anthrob", "-o", str(out), "--json",
                                   "--no-plots", *FAST)
    assert code == 0, stderr
    doc = json.loads(stdout)
    names = [m["name"] for m in doc["muscles"]]
    assert names[0] == "anterior_deltoid" and len(names) == 11
    for m in doc["muscles"]:
        assert {"name", "model", "n_train", "n_val", "rmse", "mae", "r2"} <= set(m)
        assert m["model"] in ("polynomial", "mlp")
    assert "controllability" in doc
    for f in ("metadata.json", "model.npz", "summary.md"):
        assert (out / f).is_file()
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["schema"] == "muscle-model/1" and len(meta["metrics"]) == 11
    assert "| biceps" in (out / "summary.md").read_text()
    from msk.fit import load_muscle_model

    mm = load_muscle_model(out)
    assert mm.jacobian(np.array([0.0, 0.0, 0.0, 1.0, 0.8])).shape == (11, 4)


def test_table_and_plots(run_msk, session, tmp_path):
    out = tmp_path / "model"
    code, stdout, stderr = run_msk("fit-jacobian", str(session), "--robot", "anthrob", "-o", str(out), *FAST)
    assert code == 0, stderr
    assert "Table 4.2" in stdout and "brachialis" in stdout and "RMSE" in stdout
    assert "…" not in stdout and "e-0" not in stdout and "[mm]" in stdout     # 80 columns, in mm
    assert "tendon controllability" in stdout
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert pngs == ["jacobian_elbow.png", "jacobian_shoulder.png", "lengths.png"]


def test_strict_poor_fit_exits_1(run_msk, session, tmp_path):
    code, _, stderr = run_msk("fit-jacobian", str(session), "--robot", "anthrob", "-o", str(tmp_path / "m"),
                              "--max-rmse", "0.000001", "--strict", "--no-plots", *FAST)
    assert code == 1
    assert "POOR FIT" in stderr and "--strict" in stderr


def test_not_parquet(run_msk, tmp_path):
    bad = tmp_path / "notes.parquet"
    bad.write_text("hello")
    code, _, stderr = run_msk("fit-jacobian", str(bad), "--robot", "anthrob", "-o", str(tmp_path / "m"))
    assert code == 2 and "notes.parquet" in stderr and "not a Parquet file" in stderr


def test_session_of_another_robot(run_msk, sphere5, tmp_path):
    p = tmp_path / "sphere5.parquet"
    write_synthetic_session(p, sphere5, duration=5.0, seed=1)
    code, _, stderr = run_msk("fit-jacobian", str(p), "--robot", "anthrob", "-o", str(tmp_path / "m"))
    assert code == 2 and "sphere5" in stderr and "anthrob" in stderr


def test_missing_column(run_msk, session, tmp_path):
    p = tmp_path / "cut.parquet"
    _rewrite(session, p, lambda t: t.drop(["theta.biceps"]))
    code, _, stderr = run_msk("fit-jacobian", str(p), "--robot", "anthrob", "-o", str(tmp_path / "m"))
    assert code == 2 and "cut.parquet" in stderr and "theta.biceps" in stderr


def test_nans(run_msk, session, tmp_path):
    p = tmp_path / "nan.parquet"

    def poison(t):
        col = t.column("force.triceps").to_numpy().copy()
        col[100] = np.nan
        return t.set_column(t.schema.get_field_index("force.triceps"), "force.triceps", pa.array(col))

    _rewrite(session, p, poison)
    code, _, stderr = run_msk("fit-jacobian", str(p), "--robot", "anthrob", "-o", str(tmp_path / "m"))
    assert code == 2 and "nan.parquet" in stderr and "non-finite" in stderr


def test_too_few_samples_in_band(run_msk, session, tmp_path):
    code, _, stderr = run_msk("fit-jacobian", str(session), "--robot", "anthrob", "-o", str(tmp_path / "m"),
                              "--force-band", "0.01")
    assert code == 2 and "s.parquet" in stderr and "force band" in stderr


def test_bad_options(run_msk, session, tmp_path):
    code, _, stderr = run_msk("fit-jacobian", str(session), "--robot", "anthrob", "-o", str(tmp_path / "m"),
                              "--grouping", "joint")
    assert code == 2 and "grouping" in stderr


def test_table_fits_80_columns_in_mm(monkeypatch):
    import io

    from rich.console import Console

    from msk.cli import fit_jacobian
    from msk.fit.fitting import FitSettings, MuscleFit

    fits = [MuscleFit(name, "mlp", ["shoulder"], 27544, 5742, 0.15e-3, 0.1e-3, 0.15e-3 ** 2, 0.99998,
                      "2x32 tanh x2 + poly3", 3, 0.12e-3)
            for name in ("anterior_deltoid", "posterior_deltoid", "supraspinatus")]
    fits.append(MuscleFit("triceps", "polynomial", ["elbow"], 45755, 9755, 0.035e-3, 0.028e-3, 0.035e-3 ** 2,
                          0.99999, "degree 8", 8, 0.035e-3))

    class Result:
        muscles = fits
        settings = FitSettings()

        class model:  # noqa: N801 (stands in for the fitted model)
            robot_name = "anthrob"

    buf = io.StringIO()
    monkeypatch.setattr(fit_jacobian, "out", Console(file=buf, width=80, color_system=None))
    fit_jacobian._print_table(Result)
    text = buf.getvalue()
    assert max(len(line) for line in text.splitlines()) <= 80
    assert "…" not in text and "e-0" not in text
    for cell in ("0.150", "0.100", "0.0225", "0.99998", "27544/5742", "0.035", "0.99999", "45755/9755"):
        assert cell in text, cell
    assert "[mm]" in text and "[mm²]" in text and "anterior_deltoid" in text and "posterior_deltoid" in text
