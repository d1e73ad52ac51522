"""The whole pipeline on the simulator, as docs/pipeline.md runs it, with short durations:

    tune-force -> gains.toml -> collect (--gains) -> session.parquet -> fit-jacobian -> model/
    -> run --jacobian model/ --gains gains.toml (dsc, cfc) -> run logs -> report -> report.html

Each step runs the real CLI in a subprocess (``python -m msk.cli``) in a temporary directory, must exit 0,
and must consume what the step before it wrote.  The session is short (120 s of robot time), so the fit is
poor and says so on stderr; that is a warning, not a failure, unless ``--strict``.  About a minute on a
2-core machine.  The fast test at the end checks that the example robot of docs/robot-description.md loads.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from run_synth import anthrob_short_trajectory

ROOT = Path(__file__).resolve().parents[2]
MSK = [sys.executable, "-m", "msk.cli"]
EXAMPLE = ROOT / "docs" / "examples" / "arm2" / "robot.toml"

# A 3 s Anthrob trajectory near the start pose (the default one lasts 2 x 15 s).
SHORT_TRAJECTORY = anthrob_short_trajectory("anthrob-e2e", 3.0, 1)


def _msk(cwd: Path, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return subprocess.run(MSK + list(args), cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def _ok(res: subprocess.CompletedProcess) -> dict:
    """Exit 0, no traceback, and the --json document on stdout."""
    assert res.returncode == 0, f"exit {res.returncode}\nstdout:\n{res.stdout}\nstderr:\n{res.stderr}"
    assert "Traceback" not in res.stderr
    return json.loads(res.stdout)


@pytest.mark.slow
def test_pipeline_on_the_simulator_each_output_feeds_the_next(tmp_path):
    (tmp_path / "short.toml").write_text(SHORT_TRAJECTORY)

    # 1. tune-force -> gains.toml
    tune = _ok(_msk(tmp_path, "tune-force", "--robot", "anthrob", "-o", "gains.toml", "--json"))
    assert len(tune["muscles"]) == 11
    gains = (tmp_path / "gains.toml").read_text()
    assert 'schema = "gains/1"' in gains and 'robot = "anthrob"' in gains

    # 2. collect with those gains -> session.parquet
    col = _ok(_msk(tmp_path, "collect", "--robot", "anthrob", "--duration", "120", "--seed", "1",
                   "--gains", "gains.toml", "-o", "session.parquet", "--json"))
    assert col["exit_reason"] == "completed" and col["rows"] == 6000  # 120 s at 50 Hz
    md = pq.read_metadata(tmp_path / "session.parquet").metadata
    assert md[b"msk.schema"] == b"session/1" and md[b"msk.robot"] == b"anthrob"
    assert md[b"msk.source"] == b"sim"

    # 3. fit-jacobian on the session -> model/.  A 2-minute session has few samples in the +-1 N band (the
    #    fit refuses it); --force-band 2 accepts more, and the poor fit is a warning, exit 0 ...
    fit_args = ["fit-jacobian", "session.parquet", "--robot", "anthrob", "--force-band", "2", "--epochs", "20",
                "--no-plots", "--json"]
    res = _msk(tmp_path, *fit_args, "-o", "model")
    fit = _ok(res)
    assert fit["sessions"] == ["session.parquet"]
    assert [m["name"] for m in fit["muscles"]] == [m["name"] for m in tune["muscles"]]
    assert all(m["n_train"] > 0 and m["n_val"] > 0 for m in fit["muscles"])
    assert (tmp_path / "model" / "metadata.json").is_file() and (tmp_path / "model" / "model.npz").is_file()
    if fit["poor"]:
        assert "POOR FIT" in res.stderr
        # ... and --strict turns the same poor fit into exit 1
        strict = _msk(tmp_path, *fit_args, "-o", "model-strict", "--strict")
        assert strict.returncode == 1, strict.stderr
        assert "Traceback" not in strict.stderr

    # 4. run dsc and cfc with the fitted model and the tuned gains -> run logs
    summaries = {}
    for ctl in ("dsc", "cfc"):
        run = _ok(_msk(tmp_path, "run", "-c", ctl, "--jacobian", "model", "--gains", "gains.toml", "-t", "short.toml",
                       "-o", f"{ctl}.parquet", "--json"))
        assert run["exit_reason"] == "completed" and run["fault"] is None and run["target"] == "sim"
        assert run["duration"] == pytest.approx(3.0, abs=0.01)
        assert len(run["metrics"]) == 1
        rmd = pq.read_metadata(tmp_path / f"{ctl}.parquet").metadata
        assert rmd[b"msk.schema"] == b"run/1" and rmd[b"msk.controller"] == ctl.encode()
        assert rmd[b"msk.kinematics"].decode() == "model"       # the fitted model of step 3 ...
        assert rmd[b"msk.gains"].decode() == "gains.toml"       # ... and the gains of step 1
        summaries[ctl] = run

    # 5. report on both runs and the model -> report/report.html, figures equal to the run summaries
    rep = _ok(_msk(tmp_path, "report", "dsc.parquet", "cfc.parquet", "model", "-o", "report", "--json"))
    assert [r["controller"] for r in rep["runs"]] == ["dsc", "cfc"]
    for r in rep["runs"]:
        assert r["metrics"] == summaries[r["controller"]]["metrics"]
    html = tmp_path / "report" / "report.html"
    assert html.is_file() and html.stat().st_size > 10_000
    assert list((tmp_path / "report").glob("*.png"))


def test_example_robot_of_the_docs_passes_robot_check():
    res = _msk(ROOT, "robot", "check", str(EXAMPLE))
    assert res.returncode == 0, res.stderr
    text = " ".join(res.stdout.split())  # rich wraps at 80 columns off a terminal
    assert text.startswith("ok arm2:") and "2 joints, nq=2, nv=2, 5 muscles" in text
    assert "warning" not in res.stderr and "note" not in text
