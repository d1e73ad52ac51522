"""Kill tests: ``msk collect`` and ``msk run`` killed with SIGKILL mid-recording, then ``msk recover``.

The child is the real CLI in a subprocess.  To know exactly how far the robot had got when it died, a small
hook in the child (``_HOOK``) sends the child SIGKILL itself, at a seeded random robot time T: right after
appending the row at T (``append`` mode), or in the middle of writing a journal batch, after half of its
bytes reached the file (``write`` mode: a torn batch).  Just before it dies the child writes the robot time it
reached to a side file.  The test then checks that the recovered file

* is readable by pyarrow and marked interrupted,
* has rows evenly spaced in time, none duplicated,
* lost at most 1 s of robot time (last recovered t >= reached - 1 s),
* holds the same values as the uninterrupted run with the same seed, row by row (the wall-clock columns
  step_latency/overrun excepted),
* is accepted by msk report (run logs; msk fit-jacobian needs a longer session than these: a recovered
  session's fit is in tests/cli/test_recover.py).

An external SIGKILL at a random wall time, and SIGTERM (exit 143, a valid file), are sent by the test itself.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from msk.io.parquet import journal_path, read_journal

SHORT = str(Path(__file__).parents[1] / "data" / "sphere5_short.toml")
ROOT = Path(__file__).parents[2]

COLLECT = ["collect", "-r", "sphere5", "--seed", "1"]
RUN = ["run", "-r", "sphere5", "--jacobian", "geometric", "-t", SHORT, "--seed", "1"]
#: wall-clock columns of a run log: not reproducible from the seed
WALL_COLUMNS = {"step_latency", "overrun"}

_HOOK = r"""
import io, os, signal, sys
from msk.io import parquet

T = float(os.environ["MSK_TEST_KILL_T"])
MODE = os.environ["MSK_TEST_KILL_MODE"]
REACHED = os.environ["MSK_TEST_REACHED"]
state = {"armed": False, "t": None}


def die():
    with open(REACHED, "w") as fh:
        fh.write(repr(state["t"]))
    os.kill(os.getpid(), signal.SIGKILL)


class TornFile(io.FileIO):
    def write(self, b):
        if state["armed"]:
            b = bytes(b)
            super().write(b[: max(1, len(b) // 2)])
            die()
        return super().write(b)


parquet.open = lambda path, mode: TornFile(path, mode)
append, flush = parquet.ParquetLog.append, parquet.ParquetLog.flush


def hooked_append(self, row):
    state["t"] = float(row[self._t_idx])
    append(self, row)
    if MODE == "append" and state["t"] >= T:
        die()


def hooked_flush(self):
    if MODE == "write" and self._n and self._buf[self._n - 1, self._t_idx] >= T:
        state["armed"] = True
    flush(self)


parquet.ParquetLog.append, parquet.ParquetLog.flush = hooked_append, hooked_flush
from msk.cli import app

app()
"""


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))


def _killed_by_hook(args: list[str], cwd: Path, t_kill: float, mode: str) -> float:
    """Run ``msk ARGS`` with the kill hook; returns the robot time [s] the child had reached."""
    reached = cwd / "reached.txt"
    env = dict(_env(), MSK_TEST_KILL_T=str(t_kill), MSK_TEST_KILL_MODE=mode, MSK_TEST_REACHED=str(reached))
    proc = subprocess.run([sys.executable, "-c", _HOOK, *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-2000:]
    return float(reached.read_text())


def _recover(run_msk, out: Path) -> str:
    code, stdout, stderr = run_msk("recover", str(out))
    assert code == 0, stderr
    assert "recovered" in stdout and "interrupted" in stdout
    return stdout


def _check_recovered(out: Path, reference: pq.Table, dt: float, reached: float | None) -> pq.Table:
    assert not journal_path(out).exists()
    table = pq.read_table(out)  # pyarrow reads it
    md = pq.read_metadata(out).metadata
    assert md[b"msk.exit_reason"] == b"interrupted" and int(md[b"msk.rows"]) == table.num_rows
    t = table.column("t").to_numpy()
    assert table.num_rows > 0
    assert np.unique(t).size == t.size                           # no duplicated row
    np.testing.assert_allclose(np.diff(t), dt, rtol=0, atol=1e-9)  # evenly spaced: no gap, no torn row
    if reached is not None:
        assert reached - t[-1] <= 1.0, f"lost {reached - t[-1]:.3f} s of robot time"
        assert table.num_rows <= reference.num_rows  # the hook's kill times lie inside the reference
    n = min(table.num_rows, reference.num_rows)  # a kill from outside may come later than the reference ends
    for name in table.column_names:  # the uninterrupted run's prefix, value for value
        if name in WALL_COLUMNS:
            continue
        np.testing.assert_array_equal(table.column(name).to_numpy()[:n], reference.column(name).to_numpy()[:n],
                                      err_msg=name)
    return table


class _References:
    """The uninterrupted session and run with the seed of the killed ones (subprocesses, like them), made
    on first use: 10 s (session) and 6 s (run) of robot time, beyond every kill time."""

    def __init__(self, directory: Path) -> None:
        self.dir = directory
        self.tables: dict[str, pq.Table] = {}

    def __getitem__(self, which: str) -> pq.Table:
        if which not in self.tables:
            args = (COLLECT + ["--duration", "10", "-o", "collect.parquet"] if which == "collect"
                    else RUN + ["--repeat", "3", "-o", "run.parquet"])
            proc = subprocess.run([sys.executable, "-m", "msk.cli", *args], cwd=self.dir, env=_env(),
                                  capture_output=True, text=True, timeout=600)
            assert proc.returncode == 0, proc.stderr[-2000:]
            self.tables[which] = pq.read_table(self.dir / f"{which}.parquet")
        return self.tables[which]


@pytest.fixture(scope="module")
def references(tmp_path_factory):
    return _References(tmp_path_factory.mktemp("reference"))


def _kill_times(seed: int, n: int) -> list[float]:
    return [round(float(x), 3) for x in np.random.default_rng(seed).uniform(1.0, 3.5, n)]


def _collect_case(tmp_path, run_msk, references, t_kill, mode):
    out = tmp_path / "s.parquet"
    reached = _killed_by_hook(COLLECT + ["--duration", "20000", "-o", str(out)], tmp_path, t_kill, mode)
    assert not out.exists() and journal_path(out).exists()  # what SIGKILL leaves: only the journal
    _recover(run_msk, out)
    _check_recovered(out, references["collect"], 0.02, reached)


def _run_case(tmp_path, run_msk, references, t_kill, mode, report=False):
    out = tmp_path / "r.parquet"
    reached = _killed_by_hook(RUN + ["--repeat", "1000", "-o", str(out)], tmp_path, t_kill, mode)
    assert not out.exists() and journal_path(out).exists()
    _recover(run_msk, out)
    _check_recovered(out, references["run"], 0.005, reached)
    if report:
        code, stdout, stderr = run_msk("report", str(out))
        assert code == 0, stderr
        assert "dsc" in stdout


def test_run_killed_mid_write_is_recovered_and_reported(tmp_path, run_msk, references):
    (t_kill,) = _kill_times(12, 1)
    _run_case(tmp_path, run_msk, references, t_kill, "write", report=True)


@pytest.mark.slow
@pytest.mark.parametrize("k", range(3))
@pytest.mark.parametrize("mode", ["append", "write"])
def test_collect_killed_at_random_times(tmp_path, run_msk, references, k, mode):
    _collect_case(tmp_path, run_msk, references, _kill_times(21, 3)[k], mode)


@pytest.mark.slow
@pytest.mark.parametrize("k", range(3))
@pytest.mark.parametrize("mode", ["append", "write"])
def test_run_killed_at_random_times(tmp_path, run_msk, references, k, mode):
    _run_case(tmp_path, run_msk, references, _kill_times(22, 3)[k], mode)


def _start(args: list[str], cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "msk.cli", *args], cwd=cwd, env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_rows(proc: subprocess.Popen, out: Path, rows: int = 1) -> None:
    """Poll until the journal holds at least ``rows`` rows (a safety deadline, not a timing assertion)."""
    deadline = time.monotonic() + 300
    j = journal_path(out)
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read()[-2000:] if proc.stderr else ""
        if j.exists() and j.stat().st_size > 0:
            try:
                if read_journal(j).rows >= rows:
                    return
            except Exception:  # the schema is still being written
                pass
        time.sleep(0.05)
    proc.kill()
    pytest.fail(f"no rows in {j} after 300 s")


@pytest.mark.slow
@pytest.mark.parametrize("which", ["collect", "run"])
def test_sigkill_from_outside_at_random_wall_times(tmp_path, run_msk, references, which):
    rng = np.random.default_rng(31)
    for k in range(3):
        out = tmp_path / f"{which}{k}.parquet"
        args = (COLLECT + ["--duration", "20000"]) if which == "collect" else (RUN + ["--repeat", "1000"])
        proc = _start(args + ["-o", str(out)], tmp_path)
        _wait_for_rows(proc, out)
        time.sleep(float(rng.uniform(0.0, 2.0)))
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=60)
        _recover(run_msk, out)
        _check_recovered(out, references[which], 0.02 if which == "collect" else 0.005, None)


@pytest.mark.parametrize("which", ["collect", pytest.param("run", marks=pytest.mark.slow)])
def test_sigterm_stops_cleanly_with_exit_143(tmp_path, references, which):
    out = tmp_path / "x.parquet"
    args = (COLLECT + ["--duration", "20000"]) if which == "collect" else (RUN + ["--repeat", "1000"])
    proc = _start(args + ["-o", str(out)], tmp_path)
    _wait_for_rows(proc, out)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 143, stderr[-2000:]
    assert "interrupted" in stderr and "Traceback" not in stderr
    assert not journal_path(out).exists()
    table = pq.read_table(out)
    md = pq.read_metadata(out).metadata
    assert md[b"msk.exit_reason"] == b"interrupted" and table.num_rows > 0
    ref = references[which]
    n = min(table.num_rows, ref.num_rows)
    np.testing.assert_array_equal(table.column("t").to_numpy()[:n], ref.column("t").to_numpy()[:n])
