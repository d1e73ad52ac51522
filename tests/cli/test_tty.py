"""Every command under a pseudo-terminal, the way a user types it: stdout and stderr are a TTY, so rich draws
its progress bars and tables for a terminal.  The first-hour crash (``KeyError: 'rows'`` in msk collect,
``KeyError: 'stage'`` in msk fit-jacobian) shipped because every other test runs without one.

Each command runs in a subprocess whose stdin, stdout and stderr are the slave end of a ``pty`` pair; the
test reads the master end until the child exits, then checks the exit code, that no traceback was printed,
and that the command's output file exists.
"""

from __future__ import annotations

import os
import pty
import select
import subprocess
import sys
import time
from pathlib import Path

import pytest

TIMEOUT_S = 300.0


def run_in_pty(args: list[str], cwd: Path, columns: int = 100) -> tuple[int, str]:
    """Run ``python -m msk.cli ARGS`` with a pseudo-terminal as its stdin, stdout and stderr."""
    master, slave = pty.openpty()
    env = dict(os.environ, COLUMNS=str(columns), LINES="40", TERM="xterm-256color")
    env.pop("NO_COLOR", None)
    proc = subprocess.Popen([sys.executable, "-c", "from msk.cli import app; app()", *args], cwd=cwd,
                            stdin=slave, stdout=slave, stderr=slave, env=env, close_fds=True)
    os.close(slave)
    chunks: list[bytes] = []
    deadline = time.monotonic() + TIMEOUT_S
    try:
        while True:
            if time.monotonic() > deadline:
                proc.kill()
                pytest.fail(f"msk {' '.join(args)} did not finish in {TIMEOUT_S:.0f} s under a pty")
            ready, _, _ = select.select([master], [], [], 0.2)
            if ready:
                try:
                    data = os.read(master, 65536)
                except OSError:  # EIO: the child closed the terminal
                    data = b""
                if not data:
                    break
                chunks.append(data)
            elif proc.poll() is not None:
                break
        code = proc.wait(timeout=30)
    finally:
        os.close(master)
    return code, b"".join(chunks).decode("utf-8", "replace")


def _ok(code: int, text: str, args: list[str]) -> None:
    assert "Traceback" not in text, f"msk {' '.join(args)} printed a traceback under a pty:\n{text[-3000:]}"
    assert code == 0, f"msk {' '.join(args)} exited {code} under a pty:\n{text[-3000:]}"


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("tty")


@pytest.fixture(scope="module")
def session(workdir: Path) -> Path:
    """A short sphere5 session recorded under a pty (msk collect's progress bar has fields of its own)."""
    args = ["collect", "--robot", "sphere5", "--duration", "40", "--seed", "3", "-o", "s.parquet"]
    code, text = run_in_pty(args, workdir)
    _ok(code, text, args)
    assert (workdir / "s.parquet").stat().st_size > 0
    assert "samples" in text  # the bar's own fields were drawn
    return workdir / "s.parquet"


def test_collect_under_a_pty_draws_its_progress_bar_and_writes_the_session(session: Path) -> None:
    import pyarrow.parquet as pq

    assert pq.read_metadata(session).num_rows > 0


def test_fit_jacobian_under_a_pty(session: Path, workdir: Path) -> None:
    args = ["fit-jacobian", "s.parquet", "--robot", "sphere5", "-o", "model", "--epochs", "20", "--seed", "1"]
    code, text = run_in_pty(args, workdir)
    _ok(code, text, args)
    assert (workdir / "model" / "metadata.json").exists()


@pytest.mark.parametrize("args, output", [
    (["robot", "show", "sphere5"], None),
    (["robot", "check", "anthrob"], None),
    (["tune-force", "--robot", "sphere5", "-o", "gains.toml"], "gains.toml"),
    (["run", "-c", "dsc", "-r", "sphere5", "--jacobian", "geometric", "--repeat", "1", "-o", "run.parquet"],
     "run.parquet"),
    (["sweep", "-r", "sphere5", "-c", "dsc", "--draws", "2", "--workers", "1", "--jacobian", "geometric",
      "--trajectory", str(Path(__file__).resolve().parents[1] / "data" / "sphere5_tiny.toml"), "-o",
      "sweep.parquet"], "sweep.parquet"),
    (["view", "sphere5", "-o", "sphere5-view.html"], "sphere5-view.html"),
    (["robot", "show", "sphere5", "--view", "-o", "sphere5-show.html"], "sphere5-show.html"),
    (["deploy", "bus-load", "--robot", "anthrob"], None),
    (["deploy", "dbc", "--robot", "sphere5", "-o", "sphere5.dbc"], "sphere5.dbc"),
    (["--help"], None),
    ([], None),
])
def test_command_under_a_pty(args: list[str], output: str | None, workdir: Path) -> None:
    code, text = run_in_pty(args, workdir)
    _ok(code, text, args)
    if output is not None:
        assert (workdir / output).stat().st_size > 0


def test_report_under_a_pty(workdir: Path) -> None:
    run = ["run", "-c", "cfc", "-r", "sphere5", "--jacobian", "geometric", "--repeat", "1", "-o", "cfc.parquet"]
    code, text = run_in_pty(run, workdir)
    _ok(code, text, run)
    args = ["report", "cfc.parquet", "-o", "report"]
    code, text = run_in_pty(args, workdir)
    _ok(code, text, args)
    assert (workdir / "report" / "report.html").exists()
    args = ["view", "cfc.parquet", "-o", "cfc-view.html"]
    code, text = run_in_pty(args, workdir)
    _ok(code, text, args)
    assert (workdir / "cfc-view.html").stat().st_size > 0
