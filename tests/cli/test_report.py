"""``msk report``: the --json contract, -o DIR, and bad input refused with exit 2 and no traceback.

Success paths run in-process (typer's CliRunner); error paths run ``python -m msk.cli`` in a subprocess,
since the MskError -> exit code mapping lives in ``msk.cli.main`` around the typer app, as for users.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from run_synth import make_run_log  # the synthetic run/1 logs of the metrics tests
from typer.testing import CliRunner

from msk import load_robot
from msk.cli import app
from msk.io.runlog import read_run_log
from msk.io.session import SessionWriter
from msk.report.metrics import METRIC_KEYS, run_metrics


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs")
    return [make_run_log(d / "dsc.parquet", deltas=(0.02, 0.01)),
            make_run_log(d / "cfc.parquet", controller="cfc", deltas=(0.1, 0.08), noise=0.01)]


def msk(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "msk.cli", *args], capture_output=True, text=True,
                          timeout=120)


def invoke(*args: str):  # type: ignore[no-untyped-def]
    result = CliRunner().invoke(app, list(args))
    if result.exception and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result


# ------------------------------------------------------------------------------------------------ json

def test_json_contract_and_equality_with_run_metrics(runs):
    r = msk("report", *map(str, runs), "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)  # stdout is exactly one JSON document
    assert list(doc) == ["runs"]
    assert [e["log"] for e in doc["runs"]] == [str(p) for p in runs]
    for entry, path in zip(doc["runs"], runs, strict=True):
        assert {"log", "controller", "robot", "metrics"} <= set(entry)
        log = read_run_log(path)
        assert entry["controller"] == log.controller and entry["robot"] == "sphere5"
        assert entry["metrics"] == run_metrics(log.frame, log.joints)   # identical figures, not approximately
        assert all(list(m) == list(METRIC_KEYS) for m in entry["metrics"])
        assert {"joints", "muscles", "qp_fallback", "timing"} <= set(entry)
    assert [e["rank"] for e in doc["runs"]] == [1, 2]
    assert r.stderr == ""


def test_tables_rank_and_mark_the_best(runs):
    result = invoke("report", str(runs[1]), str(runs[0]))
    assert result.exit_code == 0
    text = result.stdout
    assert "Trajectory tracking per run and repetition" in text and "Run health" in text
    assert "Low-level force tracking per muscle" in text
    tracking = text.split("Low-level force tracking")[0].splitlines()
    dsc = next(ln for ln in tracking if " dsc " in ln)
    cfc = next(ln for ln in tracking if " cfc " in ln)
    assert tracking.index(dsc) < tracking.index(cfc)          # ranked, whatever the order given
    assert dsc.split()[0] == "1" and cfc.split()[0] == "2"
    assert dsc.count("*") >= 2 and "0.0100*" in dsc


def test_output_dir_writes_plots_html_and_json(runs, tmp_path):
    out = tmp_path / "rep"
    result = invoke("report", *map(str, runs), "-o", str(out))
    assert result.exit_code == 0, result.stdout
    pngs = sorted(out.glob("*.png"))
    assert len(pngs) >= 3 and all(p.stat().st_size > 10_000 for p in pngs)
    html = (out / "report.html").read_text(encoding="utf-8")
    assert html.count("data:image/png;base64,") == len(pngs) and "http://" not in html
    assert json.loads((out / "report.json").read_text())["runs"][0]["metrics"] == \
        run_metrics(read_run_log(runs[0]).frame, read_run_log(runs[0]).joints)


def test_model_dir_and_tune_force_json_are_documented(runs, tmp_path):
    model = tmp_path / "model"
    model.mkdir()
    (model / "metadata.json").write_text(json.dumps({"schema": "muscle-model/1", "robot": "sphere5"}))
    tune = tmp_path / "gains.json"
    step = {"rise_time": 0.01, "overshoot": 0.0, "settling_time": 0.02, "steady_state_error": 0.0,
            "peak_voltage": 12.0}
    tune.write_text(json.dumps({"period": 0.001, "muscles": [{"name": "m1", "step": step, "pd": step}]}))
    result = invoke("report", str(runs[0]), str(model), str(tune), "--json")
    doc = json.loads(result.stdout)
    assert len(doc["runs"]) == 1
    assert doc["models"][0]["robot"] == "sphere5" and doc["models"][0]["metrics"] == []
    assert any("metrics" in n for n in doc["models"][0]["notes"])           # missing parts degrade
    assert doc["force_tuning"][0]["muscles"][0]["step"]["rise_time"] == 0.01
    text = invoke("report", str(model), str(tune)).stdout
    flat = " ".join(text.split())  # titles wrap to the width of their table
    assert "Validation errors (Table 4.2) of the muscle model" in flat and "Force controllers" in flat
    assert "model model" not in text


@pytest.fixture(scope="module")
def gains(tmp_path_factory):
    p = tmp_path_factory.mktemp("gains") / "gains.toml"
    result = invoke("tune-force", "--robot", "sphere5", "-o", str(p))
    assert result.exit_code == 0, result.output
    return p


def test_gains_toml_is_an_input_with_its_step_plot(runs, gains, tmp_path):
    from msk.control.gains import load_gains

    doc = json.loads(invoke("report", str(gains), "--json").stdout)
    tuning = doc["force_tuning"][0]
    assert tuning["period"] == load_gains(gains, "sphere5").period
    assert [m["name"] for m in tuning["muscles"]] == load_robot("sphere5").muscle_names
    import tomllib

    recorded = tomllib.loads(gains.read_text())["muscles"]          # the figures msk tune-force wrote
    for m, rec in zip(tuning["muscles"], recorded, strict=True):
        small, large = m["step"].values()                           # the steps, scaled to the muscle
        assert large["rise_time"] == pytest.approx(rec["step"]["rise_time"], rel=1e-9)
        assert small["settling_time"] == pytest.approx(rec["step_small"]["settling_time"], rel=1e-9)
        assert list(m["pd"].values())[1]["rise_time"] == pytest.approx(rec["pd_step"]["rise_time"], rel=1e-9)
    out = tmp_path / "rep"
    result = invoke("report", str(runs[0]), str(runs[1]), str(gains), "-o", str(out))
    assert result.exit_code == 0, result.output
    steps = sorted(out.glob("steps*.png"))
    assert len(steps) == 1 and steps[0].stat().st_size > 10_000
    html = (out / "report.html").read_text(encoding="utf-8")
    force = html.split('<h2 id="force">')[1]
    assert "Force steps of gains.toml" in force and "data:image/png;base64," in force


def test_html_has_a_verdict_and_a_table_of_contents(runs, tmp_path):
    out = tmp_path / "rep"
    assert invoke("report", str(runs[1]), str(runs[0]), "-o", str(out)).exit_code == 0
    html = (out / "report.html").read_text(encoding="utf-8")
    verdict = re.search(r'<p class="verdict" id="verdict">(.*?)</p>', html).group(1)
    assert verdict.startswith("Best controller: dsc, mean ‖dq‖ ") and "cfc" in verdict
    assert "No fault" in verdict
    toc = re.search(r'<nav class="toc" id="toc">(.*?)</nav>', html, re.S).group(1)
    anchors = re.findall(r'href="#([^"]+)"', toc)
    assert {"inputs", "tracking", "plots"} <= set(anchors)
    for a in anchors:                                         # every entry leads somewhere
        assert f'id="{a}"' in html, a
    assert html.index('id="verdict"') < html.index('id="toc"') < html.index('id="inputs"')
    assert "overlay.png" not in html and "Tracking errors of all runs" in html   # embedded, one plot


def test_report_tables_fit_80_columns_in_mm(runs, tmp_path):
    import io

    from rich.console import Console

    from msk.report.artifacts import build_report
    from msk.report.tables import report_tables, to_rich

    model = tmp_path / "model"
    model.mkdir()
    metrics = [{"name": n, "model": "mlp", "detail": "2x32 tanh x2 + poly3", "joints": ["shoulder"],
                "n_train": 27544, "n_val": 5742, "rmse": 0.15e-3, "mae": 0.1e-3, "mse": 0.0225e-6,
                "r2": 0.99998, "degree": 3, "train_rmse": 0.12e-3, "poor": False}
               for n in load_robot("anthrob").muscle_names]
    (model / "metadata.json").write_text(json.dumps({"schema": "muscle-model/1", "robot": "anthrob",
                                                     "metrics": metrics}))
    buf = io.StringIO()
    console = Console(file=buf, width=80, color_system=None)
    specs = report_tables(build_report([*runs, model]))
    for spec in specs:
        console.print(to_rich(spec))
    text = buf.getvalue()
    assert "…" not in text                                       # no cell cut at 80 columns
    cells = {cell for spec in specs for row in spec.rows for c, cell in enumerate(row) if spec.numeric[c]}
    assert all(cell in text for cell in cells)                   # nor cropped: every number whole
    assert max(len(line) for line in text.splitlines()) <= 80
    assert re.search(r"\b0\.150\b", text) and re.search(r"\b0\.120\b", text)   # 0.15 mm, 0.12 mm
    assert not re.search(r"\de[-+]\d", text)                    # no scientific notation
    assert "train_rmse" not in text and "3.000" not in text


# ------------------------------------------------------------------------------------------- bad input

def _session(path: Path) -> Path:
    robot = load_robot("sphere5")
    with SessionWriter(path, robot, 50.0, 5.0, "sim") as w:
        w.write(0.0, np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(5), np.full(5, 5.0), np.zeros(5))
    return path


def _refused(r: subprocess.CompletedProcess[str], path: Path, *words: str) -> None:
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and r.stdout == ""
    assert str(path) in r.stderr
    for w in words:
        assert w in r.stderr


def test_session_file_is_refused(tmp_path, runs):
    s = _session(tmp_path / "session.parquet")
    _refused(msk("report", str(s)), s, "session")
    _refused(msk("report", str(runs[0]), str(s), "--json"), s, "session")  # before any output


def test_text_and_other_files_are_refused(tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("not a run log\n")
    _refused(msk("report", str(text)), text, "text file")
    run2 = tmp_path / "future.parquet"
    pq.write_table(pa.table({"t": [0.0]}).replace_schema_metadata({"msk.schema": "run/2"}), run2)
    plain = tmp_path / "plain.parquet"
    pq.write_table(pa.table({"t": [0.0]}), plain)
    empty_dir = tmp_path / "somedir"
    empty_dir.mkdir()
    for path, word in ((run2, "run/2"), (plain, "without msk metadata"), (tmp_path / "missing.parquet",
                                                                          "not found"),
                       (empty_dir, "metadata.json")):
        _refused(msk("report", str(path)), path, word)


def test_incomplete_run_log_is_refused(tmp_path):
    p = make_run_log(tmp_path / "cut.parquet", drop=("dq.1",))
    _refused(msk("report", str(p)), p, "dq.1")
