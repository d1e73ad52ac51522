"""``msk sweep`` on the command line: the --json document, the table, bad input (exit 2, one message), and
``msk report`` of a sweep file."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

TINY = str(Path(__file__).resolve().parents[1] / "data" / "sphere5_tiny.toml")


@pytest.fixture(scope="module")
def sweep_json(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """One sweep through the real entry point: sphere5, DSC at two values of dsc.mu1, 1 draw, 1 worker."""
    import subprocess
    import sys

    d = tmp_path_factory.mktemp("cli-sweep")
    out = d / "sweep.parquet"
    proc = subprocess.run([sys.executable, "-c", "from msk.cli import app; app()", "sweep", "-r", "sphere5",
                           "-c", "dsc", "--draws", "1", "--set", "dsc.mu1=0.01,0.02", "--workers", "1",
                           "--jacobian", "geometric", "--trajectory", TINY, "-o", str(out), "--json"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return out, json.loads(proc.stdout)


def test_json_document_shape(sweep_json: tuple[Path, dict]) -> None:
    out, doc = sweep_json
    assert doc["engine"] == "dask" and doc["workers"] == 1 and doc["draws"] == 1
    assert doc["output"] == str(out) and doc["wall_time"] > 0
    [c] = doc["controllers"]
    assert c["controller"] == "dsc" and c["runs"] == 2 and c["failed"] == 0
    assert set(c["dq_mean"]) == {"median", "p90", "max"}
    assert 0 < c["dq_mean"]["median"] <= c["dq_mean"]["p90"] <= c["dq_mean"]["max"] < 0.01


def test_report_of_a_sweep_has_the_table_cdf_and_gain_plot(sweep_json: tuple[Path, dict], run_msk,
                                                           tmp_path: Path) -> None:
    out, _ = sweep_json
    code, stdout, stderr = run_msk("report", str(out), "-o", str(tmp_path / "rep"), columns="160")
    assert code == 0, stderr
    assert "Robustness over 1 draws" in stdout and "dsc.mu1" in stdout
    names = sorted(p.name for p in (tmp_path / "rep").glob("*.png"))
    assert names == ["sweep01-sweep-cdf.png", "sweep01-sweep-gain.png"]
    code, stdout, _ = run_msk("report", str(out), "--json")
    doc = json.loads(stdout)
    [sw] = doc["sweeps"]
    assert sw["runs"] == 2 and [g["set"]["set.dsc.mu1"] for g in sw["gain_points"]] == [0.01, 0.02]


@pytest.mark.parametrize("args, field", [
    (["--draws", "0"], "--draws"),
    (["-c", "nope"], "nope"),
    (["--set", "dsc.nope=1,2"], "dsc.nope"),
    (["--set", "dsc.mu1"], "--set"),
    (["--workers", "0"], "--workers"),
    (["--address", "127.0.0.1:1"], "--address"),
    (["--target-dir-does-not-exist"], "No such option"),
])
def test_bad_input_exits_2_with_one_message(args: list[str], field: str, run_msk, tmp_path: Path) -> None:
    code, stdout, stderr = run_msk("sweep", "-r", "sphere5", "--jacobian", "geometric", "--trajectory", TINY,
                                   "-o", str(tmp_path / "s.parquet"), *args)
    assert code == 2, (stdout, stderr)
    assert field in stderr and "Traceback" not in stderr
    assert not (tmp_path / "s.parquet").exists()


def test_output_in_a_missing_directory_exits_2(run_msk, tmp_path: Path) -> None:
    code, _, stderr = run_msk("sweep", "-r", "sphere5", "-o", str(tmp_path / "no" / "s.parquet"))
    assert code == 2 and "does not exist" in stderr


def test_an_existing_output_is_kept_without_resume_or_overwrite(run_msk, tmp_path: Path) -> None:
    out = tmp_path / "s.parquet"
    out.write_bytes(b"earlier results")
    code, _, stderr = run_msk("sweep", "-r", "sphere5", "--trajectory", TINY, "-o", str(out))
    assert code == 2 and "--overwrite" in stderr and out.read_bytes() == b"earlier results"
