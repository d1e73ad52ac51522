"""``msk recover FILE`` on the command line."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq

from msk.io.parquet import ParquetLog, journal_path


def _crashed(path, n=300):
    log = ParquetLog(path, ["t", "x"], {"msk.schema": "run/1"})
    for k in range(n):
        log.append(np.array([k * 0.005, float(k)]))
    log._fh.close()  # killed: the journal stays, the buffered rows are lost
    log._closed = True
    return log.rows_written


def test_recover_prints_rows_and_robot_time(tmp_path, run_msk):
    out = tmp_path / "r.parquet"
    kept = _crashed(out)
    code, stdout, stderr = run_msk("recover", str(out))
    assert code == 0, stderr
    assert f"recovered {kept} rows" in stdout and "1.01 s of robot time" in stdout and "interrupted" in stdout
    assert pq.read_table(out).num_rows == kept and not journal_path(out).exists()


def test_recover_the_journal_name_and_json(tmp_path, run_msk):
    out = tmp_path / "r.parquet"
    kept = _crashed(out)
    code, stdout, _ = run_msk("recover", str(journal_path(out)), "--json")
    assert code == 0
    doc = json.loads(stdout)
    assert doc["rows"] == kept and doc["file"] == str(out) and doc["dropped"] is None


def test_nothing_to_recover_is_exit_2_with_one_message(tmp_path, run_msk):
    code, stdout, stderr = run_msk("recover", str(tmp_path / "none.parquet"))
    assert code == 2 and stdout == ""
    assert stderr.count("\n") == 1 and "nothing to recover" in stderr and "Traceback" not in stderr


def test_an_existing_valid_file_needs_overwrite(tmp_path, run_msk):
    out = tmp_path / "r.parquet"
    with ParquetLog(out, ["t", "x"], {"msk.schema": "run/1"}) as log:
        log.append(np.zeros(2))
    before = out.read_bytes()
    _crashed(out)
    code, _, stderr = run_msk("recover", str(out))
    assert code == 2 and "--overwrite" in stderr and out.read_bytes() == before
    code, stdout, _ = run_msk("recover", str(out), "--overwrite")
    assert code == 0 and pq.read_table(out).num_rows == 202


def _journal_of(complete, out, keep_fraction, flush_every=0.5):
    """The journal a recording of ``complete`` would have left had it been killed after ``keep_fraction`` of
    its rows (a real ParquetLog journal: batches every 0.5 s of robot time, the tail lost)."""
    table = pq.read_table(complete)
    meta = {k.decode(): v.decode() for k, v in table.schema.metadata.items()
            if not k.startswith(b"ARROW:") and k not in (b"msk.exit_reason", b"msk.rows")}
    values = np.column_stack([c.to_numpy() for c in table.columns])
    log = ParquetLog(out, table.column_names, meta, flush_every=flush_every)
    for row in values[: int(keep_fraction * len(values))]:
        log.append(row)
    log._fh.close()
    log._closed = True
    return log.rows_written


def test_fit_jacobian_accepts_a_recovered_session(anthrob, tmp_path, run_msk):
    from tests.fit_synth import write_synthetic_session

    complete = tmp_path / "complete.parquet"
    write_synthetic_session(complete, anthrob, duration=90.0, seed=5)
    out = tmp_path / "s.parquet"
    kept = _journal_of(complete, out, 0.9, flush_every=5.0)
    code, stdout, stderr = run_msk("recover", str(out))
    assert code == 0 and f"recovered {kept} rows" in stdout, stderr
    code, _, stderr = run_msk("fit-jacobian", str(out), "--robot", "anthrob", "-o", str(tmp_path / "model"),
                              "--no-plots", "--epochs", "4", "--hidden", "8", "--ensemble", "1", "--threads", "1")
    assert code == 0, stderr


def test_report_accepts_a_recovered_run_log(tmp_path, run_msk):
    from tests.run_synth import make_run_log

    complete = make_run_log(tmp_path / "complete.parquet")
    out = tmp_path / "r.parquet"
    kept = _journal_of(complete, out, 0.8)
    assert run_msk("recover", str(out))[0] == 0
    code, stdout, stderr = run_msk("report", str(out), "--json")
    assert code == 0, stderr
    assert json.loads(stdout)["runs"][0]["rows"] == kept
