"""Kill test of ``msk sweep``: the real CLI in a subprocess, SIGKILLed mid-sweep (the driver, then its Dask
workers), twice: once in a fresh sweep and once in a resumed one.

* A SIGKILL leaves only the journal ``OUTPUT.partial`` (every finished row, fsynced) and never touches an
  existing output: the file a resumed sweep started from is byte for byte what it was.
* Without ``--resume`` the journal stops a new sweep (exit 2 naming ``--resume``); ``msk recover`` turns it
  into a valid sweep/1 file marked incomplete.
* ``--resume`` keeps the rows of the file and of the journal, runs the rest, and the final table equals an
  uninterrupted sweep's (``wall_time`` excepted), faulted runs included.

sphere5 along tests/data/sphere5_tiny.toml with --max-error 5 mrad: DSC completes, CFC faults
(tests/app/test_sweep.py), so the table holds faulted rows too.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import psutil
import pytest

from msk.io.parquet import journal_path, read_records_journal
from msk.io.sweep import TIMING_COLUMNS, read_sweep

TINY = str(Path(__file__).parents[1] / "data" / "sphere5_tiny.toml")
ROOT = Path(__file__).parents[2]
SWEEP = ["sweep", "-r", "sphere5", "-c", "dsc", "-c", "cfc", "--jacobian", "geometric", "--trajectory", TINY,
         "--max-error", "0.005", "--workers", "1", "--seed", "0"]


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))


def _msk(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "msk.cli", *args], cwd=cwd, env=_env(), capture_output=True,
                          text=True, timeout=600)


def _journal_rows(j: Path) -> int:
    try:
        return read_records_journal(j).rows
    except Exception:  # not written yet, or the header is still being written
        return 0


def _sweep_killed_after(args: list[str], cwd: Path, out: Path, rows: int) -> int:
    """Start ``msk sweep ARGS``, wait until its journal holds ``rows`` rows, SIGKILL it and every process it
    started (the Dask scheduler lives in the driver, the workers are its descendants); returns the rows the
    journal holds after the kill."""
    proc = subprocess.Popen([sys.executable, "-m", "msk.cli", *args], cwd=cwd, env=_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    j = journal_path(out)
    deadline = time.monotonic() + 300  # a safety deadline, not a timing assertion
    try:
        while _journal_rows(j) < rows:
            assert proc.poll() is None, f"the sweep ended before it was killed: {proc.stderr.read()[-2000:]}"
            assert time.monotonic() < deadline, f"{j}: fewer than {rows} rows after 300 s"
            time.sleep(0.02)
        children = psutil.Process(proc.pid).children(recursive=True)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    for c in children:  # the workers of the killed driver, by pid
        try:
            c.kill()
        except psutil.NoSuchProcess:
            pass
    psutil.wait_procs(children, timeout=30)
    assert proc.returncode == -signal.SIGKILL
    return _journal_rows(j)


def _table(path: Path) -> pd.DataFrame:
    return read_sweep(path).frame.drop(columns=list(TIMING_COLUMNS))


@pytest.mark.slow
def test_sweep_killed_fresh_and_resumed_loses_no_row(tmp_path: Path) -> None:
    ref = tmp_path / "ref.parquet"
    done = _msk([*SWEEP, "--draws", "4", "-o", str(ref)], tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    reference = _table(ref)
    assert len(reference) == 8 and set(reference["exit_reason"]) == {"completed", "fault"}

    # 1. a fresh sweep killed after 2 rows: only the journal, every row it had
    out = tmp_path / "sweep.parquet"
    n1 = _sweep_killed_after([*SWEEP, "--draws", "4", "-o", str(out)], tmp_path, out, 2)
    j = journal_path(out)
    assert not out.exists() and n1 >= 2
    # without --resume the journal is not replaced
    again = _msk([*SWEEP, "--draws", "4", "-o", str(out), "--overwrite"], tmp_path)
    assert again.returncode == 2 and "--resume" in again.stderr and "Traceback" not in again.stderr
    assert _journal_rows(j) == n1
    # msk recover makes a valid, incomplete sweep/1 file of it (on a copy: the sweep goes on below)
    cp = tmp_path / "copy"
    cp.mkdir()
    shutil.copy(j, cp / j.name)
    rec = _msk(["recover", str(cp / out.name)], tmp_path)
    assert rec.returncode == 0 and "incomplete" in rec.stdout, rec.stderr
    recovered = read_sweep(cp / out.name)
    assert recovered.metadata["msk.complete"] is False and len(recovered.frame) == n1
    keys = ["draw", "controller", "gain"]
    merged = _table(cp / out.name).merge(reference, on=keys, suffixes=("", "_ref"))
    assert len(merged) == n1  # the recovered rows are rows of the reference run
    # 2. resumed, finished for 2 draws: a complete file of 4 rows
    half = _msk([*SWEEP, "--draws", "2", "-o", str(out), "--resume"], tmp_path)
    assert half.returncode == 0, half.stderr[-2000:]
    assert not j.exists() and len(read_sweep(out).frame) == 4
    before = out.read_bytes()
    # 3. resumed to 4 draws and killed after one more row: the file is untouched, the journal holds its rows
    n3 = _sweep_killed_after([*SWEEP, "--draws", "4", "-o", str(out), "--resume"], tmp_path, out, 5)
    assert out.read_bytes() == before and n3 >= 5
    # 4. resumed again: the rows of the file and of the journal kept, the rest run; the uninterrupted table
    final = _msk([*SWEEP, "--draws", "4", "-o", str(out), "--resume", "--json"], tmp_path)
    assert final.returncode == 0, final.stderr[-2000:]
    assert not j.exists()
    t = read_sweep(out)
    assert t.metadata["msk.complete"] is True
    pd.testing.assert_frame_equal(_table(out), reference)
    assert (t.frame["exit_reason"] == "fault").sum() == 4  # every CFC run faulted and is a row
