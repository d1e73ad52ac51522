"""No command destroys a file: every case of class 2 of the fuzz pass (notes/fuzz.md, "Files destroyed"), each
checking that the file the command must not touch is byte-for-byte unchanged.

The ids are the fuzz pass's.  Most cases are refused with exit 2 before anything runs; W12/W13, W15, W17, K2
and K13b run the command."""

from __future__ import annotations

import shutil
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from msk.model.robot import shipped_robots_dir

SHORT = str(Path(__file__).parents[1] / "data" / "sphere5_short.toml")
R = ["run", "-r", "sphere5", "--jacobian", "geometric", "-t", SHORT]


@pytest.fixture
def work(tmp_path, monkeypatch):
    """A scratch directory (the cwd) with a copy of sphere5 (cw/), a control file, a gains file, a trajectory
    and a fitted model directory (a copy of the Anthrob's)."""
    shutil.copytree(shipped_robots_dir() / "sphere5", tmp_path / "cw")
    shutil.copy(tmp_path / "cw" / "control.toml", tmp_path / "ctl_in.toml")
    shutil.copy(SHORT, tmp_path / "ow_traj.toml")
    # a gains file: its content is never read, -o is refused before the inputs are
    (tmp_path / "ow_g.toml").write_text("schema = 'gains/1'\n")
    shutil.copytree(shipped_robots_dir() / "anthrob" / "model", tmp_path / "qmodel")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


REFUSED = [
    ("C16", ["tune-force", "-r", "sphere5", "--control", "ctl_in.toml", "-o", "ctl_in.toml"], "is an input"),
    ("C17", ["tune-force", "-r", "cw/robot.toml", "-o", "cw/robot.toml"], "is an input"),
    ("C18", ["tune-force", "-r", "sphere5", "-o", "same.out", "--emit-c", "same.out"], "name the same file"),
    ("Q1", ["tune-force", "-r", "sphere5", "-o", "q1.png", "--plot", "q1.png"], "name the same file"),
    ("W1", ["run", "-r", "sphere5", "--jacobian", "geometric", "-t", "ow_traj.toml", "-o", "ow_traj.toml"],
     "is an input"),
    ("W10b", ["run", "-r", "cw/robot.toml", "--jacobian", "geometric", "-t", "cw/trajectories/default.toml",
              "-o", "cw/trajectories/default.toml"], "input"),
    ("W2", R + ["--gains", "ow_g.toml", "-o", "ow_g.toml"], "is an input"),
    ("W3", R + ["--control", "ctl_in.toml", "-o", "ctl_in.toml"], "is an input"),
    ("W10", ["run", "-r", "cw/robot.toml", "--jacobian", "geometric", "-t", SHORT, "-o", "cw/robot.toml"],
     "is an input"),
    ("Q2", ["run", "-r", "anthrob", "--jacobian", "qmodel", "-o", "qmodel/model.npz"], "input directory"),
    ("W4", ["collect", "-r", "sphere5", "--duration", "1", "--gains", "ow_g.toml", "-o", "ow_g.toml"],
     "is an input"),
    ("W7", ["collect", "-r", "cw/robot.toml", "--duration", "1", "-o", "cw/robot.toml"], "is an input"),
    ("W8", ["collect", "-r", "cw/robot.toml", "--duration", "1", "-o", "cw/control.toml"], "is an input"),
    ("W9", ["collect", "-r", "cw/robot.toml", "--duration", "1", "-o", "cw/sphere5.xml"], "is an input"),
    ("Q4", ["collect", "-r", "sphere5", "--duration", "1", "-o", "qmodel/metadata.json"], "--overwrite"),
    ("W11", ["deploy", "dbc", "-r", "cw/robot.toml", "-o", "cw/robot.toml"], "is an input"),
    ("RO_model", ["report", "qmodel", "-o", "qmodel"], "is an input"),
    ("RO_in", ["report", "qmodel", "-o", "qmodel/report"], "inside an input directory"),
    ("J_robot", ["fit-jacobian", "cw/robot.toml", "-r", "cw/robot.toml", "-o", "cw/trajectories/m"],
     "inside an input directory"),
    ("K11", R + ["--target", "can", "--emulate-ecus", "--can-log", "same.blf", "-o", "same.blf"],
     "name the same file"),
    ("K12", ["collect", "-r", "sphere5", "--target", "can", "--emulate-ecus", "--duration", "1", "--can-log",
             "same2.asc", "-o", "same2.asc"], "name the same file"),
]


@pytest.mark.parametrize("case, args, words", REFUSED, ids=[c[0] for c in REFUSED])
def test_an_output_over_an_input_or_another_output_is_refused(work, run_msk, case, args, words):
    before = _snapshot(work)
    code, stdout, stderr = run_msk(*args)
    assert code == 2, stderr
    assert words in stderr and "Traceback" not in stderr and stderr.count("error:") == 1
    assert _snapshot(work) == before  # not one byte changed, nothing new written


def test_w12_w13_run_twice_without_o_keeps_both_logs(work, run_msk):
    code, _, stderr = run_msk(*R)
    assert code == 0, stderr
    first = (work / "msk-run-sphere5-dsc.parquet").read_bytes()
    code, stdout, stderr = run_msk(*R, "--seed", "5")
    assert code == 0, stderr
    assert (work / "msk-run-sphere5-dsc.parquet").read_bytes() == first
    assert "msk-run-sphere5-dsc-2.parquet" in stdout
    assert pq.read_metadata(work / "msk-run-sphere5-dsc-2.parquet").metadata[b"msk.exit_reason"] == b"completed"


def test_w15_a_failing_run_never_replaces_an_existing_log(work, run_msk):
    code, _, stderr = run_msk(*R, "-o", "keep2.parquet")
    assert code == 0, stderr
    before = (work / "keep2.parquet").read_bytes()
    code, _, stderr = run_msk(*R, "--inject", "sensor-nan:m1@0.3", "-o", "keep2.parquet")
    assert code == 2 and "--overwrite" in stderr
    assert (work / "keep2.parquet").read_bytes() == before
    code, _, stderr = run_msk(*R, "--inject", "sensor-nan:m1@0.3", "-o", "keep2.parquet", "--overwrite")
    assert code == 1  # allowed now: the fault log replaces it, as asked
    assert pq.read_metadata(work / "keep2.parquet").metadata[b"msk.exit_reason"] == b"fault"


def test_w17_a_failing_collect_never_replaces_an_existing_session(work, run_msk):
    (work / "keeps.parquet").write_bytes(b"a good session")
    code, _, stderr = run_msk("collect", "-r", "sphere5", "--duration", "1", "--force", "nan", "-o", "keeps.parquet")
    assert code == 2 and "--overwrite" in stderr
    assert (work / "keeps.parquet").read_bytes() == b"a good session"


def test_collect_overwrite_replaces_only_at_the_end(work, run_msk):
    (work / "s.parquet").write_bytes(b"old")
    code, _, stderr = run_msk("collect", "-r", "sphere5", "--duration", "1", "-o", "s.parquet", "--overwrite")
    assert code == 0, stderr
    assert pq.read_table(work / "s.parquet").num_rows == 50


def test_k13b_collect_never_replaces_a_can_log_it_was_not_told_about(work, run_msk):
    (work / "ks.blf").write_bytes(b"someone's CAN log")
    code, stdout, stderr = run_msk("collect", "-r", "sphere5", "--target", "can", "--emulate-ecus", "--duration",
                                   "1", "-o", "ks.parquet")
    assert code == 0, stderr
    assert (work / "ks.blf").read_bytes() == b"someone's CAN log"
    assert "CAN log: ks-2.blf" in stdout and (work / "ks-2.blf").stat().st_size > 0


def test_k2_run_never_replaces_a_can_log_it_was_not_told_about(work, run_msk):
    (work / "can1.blf").write_bytes(b"the first run's CAN log")
    code, stdout, stderr = run_msk(*R, "--target", "can", "--emulate-ecus", "-o", "can1.parquet")
    assert code == 0, stderr
    assert (work / "can1.blf").read_bytes() == b"the first run's CAN log"
    assert pq.read_metadata(work / "can1.parquet").metadata[b"msk.can_log"] == b"can1-2.blf"
    before = (work / "can1-2.blf").read_bytes()
    code, _, stderr = run_msk(*R, "--target", "can", "--emulate-ecus", "--can-log", "can1-2.blf",
                              "-o", "other.parquet")
    assert code == 2 and "--overwrite" in stderr  # an explicit --can-log that exists: like -o
    assert (work / "can1-2.blf").read_bytes() == before
