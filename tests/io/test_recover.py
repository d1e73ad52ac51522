"""msk recover's library side: a journal left by a crash -> a valid file marked interrupted."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from msk.core.errors import DataFileError
from msk.io.parquet import ParquetLog, journal_path, read_metadata
from msk.io.recover import recover, target_of
from msk.io.runlog import read_run_log
from msk.io.session import SessionWriter, read_session


def _crash(log: ParquetLog) -> None:
    """What SIGKILL leaves: the flushed batches in the journal, the buffered rows lost, no Parquet file."""
    log._fh.close()  # the stream is never closed: no end-of-stream marker
    log._closed = True


def test_a_crashed_session_is_recovered_readable_and_marked_interrupted(tmp_path, sphere5):
    out = tmp_path / "s.parquet"
    w = SessionWriter(out, sphere5, 50.0, 2.0, "sim", extra_metadata={"msk.seed": "3"})
    rng = np.random.default_rng(0)
    nq, m = sphere5.skeleton.nq, len(sphere5.muscles)
    alpha = np.zeros(nq)
    alpha[3] = 1.0  # the identity quaternion (x, y, z, w)
    for k in range(1, 200):
        w.write(k * 0.02, alpha, rng.normal(size=m), 2.0 + rng.normal(size=m))
    flushed = w.rows_written
    assert 0 < flushed < 199
    _crash(w)
    res = recover(out)
    assert res.rows == flushed and res.schema == "session/1" and res.dropped is None
    assert res.t_first == pytest.approx(0.02) and res.t_last == pytest.approx(flushed * 0.02)
    assert not journal_path(out).exists()
    md = read_metadata(out)
    assert md["msk.exit_reason"] == "interrupted" and md["msk.rows"] == str(flushed)
    assert md["msk.seed"] == "3" and json.loads(md["msk.recovered"])["batches"] >= 1
    s = read_session(out, sphere5)
    assert len(s) == flushed


def test_a_run_log_gets_a_null_fault(tmp_path, sphere5):
    from msk.io.runlog import run_columns

    out = tmp_path / "r.parquet"
    cols = run_columns(sphere5)
    log = ParquetLog(out, cols, {"msk.schema": "run/1", "msk.robot": "sphere5"})
    row = np.zeros(len(cols))
    for k in range(300):
        row[0] = k * 0.005
        log.append(row)
    _crash(log)
    recover(out)
    rl = read_run_log(out)
    assert rl.metadata["msk.fault"] == "null" and rl.metadata["msk.exit_reason"] == "interrupted"
    assert len(rl.frame) == 202  # two batches of 101 rows (0.5 s each) were flushed


def test_the_journal_path_names_the_file():
    from pathlib import Path

    assert target_of("a/s.parquet.partial") == Path("a/s.parquet")
    assert target_of("a/s.parquet") == Path("a/s.parquet")


def test_nothing_to_recover(tmp_path):
    with pytest.raises(DataFileError, match="nothing to recover: neither"):
        recover(tmp_path / "x.parquet")
    done = tmp_path / "done.parquet"
    with ParquetLog(done, ["t"], {}) as log:
        log.append(np.zeros(1))
    with pytest.raises(DataFileError, match="nothing to recover: there is no journal"):
        recover(done)
    empty = tmp_path / "e.parquet"
    log = ParquetLog(empty, ["t"], {})
    log.append(np.zeros(1))  # buffered, never flushed: the journal is empty
    _crash(log)
    with pytest.raises(DataFileError, match="nothing to recover: .* nothing was recorded"):
        recover(empty)
    journal_path(empty).write_bytes(b"\x00\x01")
    with pytest.raises(DataFileError, match="nothing to recover"):
        recover(empty)


def test_an_existing_file_is_replaced_only_with_overwrite(tmp_path):
    out = tmp_path / "a.parquet"
    with ParquetLog(out, ["t", "x"], {"msk.schema": "run/1", "msk.rows": "5"}) as log:
        for k in range(5):
            log.append(np.array([k * 0.005, 7.0]))
    before = out.read_bytes()
    log = ParquetLog(out, ["t", "x"], {"msk.schema": "run/1"})
    for k in range(300):
        log.append(np.array([k * 0.005, 1.0]))
    _crash(log)
    with pytest.raises(DataFileError, match="exists and is a valid file .*--overwrite"):
        recover(out)
    assert out.read_bytes() == before and journal_path(out).exists()
    res = recover(out, overwrite=True)
    assert res.rows == 202 and pq.read_table(out).num_rows == 202


def test_killed_between_finalise_and_journal_delete(tmp_path):
    out = tmp_path / "a.parquet"
    log = ParquetLog(out, ["t"], {"msk.schema": "run/1"})
    for k in range(300):
        log.append(np.array([k * 0.005]))
    journal = log.journal.read_bytes()
    log.close()
    journal_path(out).write_bytes(journal)  # as if the process died right after os.replace
    before = out.read_bytes()
    with pytest.raises(DataFileError, match="recording was finalised"):
        recover(out)
    assert out.read_bytes() == before


def test_a_killed_sweep_journal_becomes_an_incomplete_sorted_sweep_file(tmp_path):
    from msk.io.sweep import SweepWriter, read_sweep, sweep_columns

    out = tmp_path / "sweep.parquet"
    cols = sweep_columns([], [], 1)
    w = SweepWriter(out, cols, {"msk.controllers": ["dsc", "cfc"], "msk.robot": "sphere5"})
    rows = [{"draw": 1, "controller": "dsc", "gain": 0, "exit_reason": "completed", "dq_mean": 0.1},
            {"draw": 0, "controller": "cfc", "gain": 0, "exit_reason": "fault", "fault_kind": "bound-exceeded"},
            {"draw": 0, "controller": "dsc", "gain": 0, "exit_reason": "completed", "dq_mean": 0.2}]
    for r in rows:
        w.append(r)
    w._fh.close()  # SIGKILL: the journal stays, no file
    assert not out.exists()
    res = recover(out)
    assert res.rows == 3 and res.schema == "sweep/1" and res.dropped is None
    t = read_sweep(out)
    assert t.metadata["msk.complete"] is False and "msk.exit_reason" not in t.metadata
    assert json.loads(read_metadata(out)["msk.recovered"])["journal"] == "sweep.parquet.partial"
    raw = pq.read_table(out)  # sorted on disk too: draw, controller in the sweep's order
    assert list(zip(raw.column("draw").to_pylist(), raw.column("controller").to_pylist(), strict=True)) == \
        [(0, "dsc"), (0, "cfc"), (1, "dsc")]
    assert raw.column("fault_kind").to_pylist()[1] == "bound-exceeded"
    assert not journal_path(out).exists()
