"""The crash-safe writer: rows go to the journal OUTPUT.partial while recording; the Parquet file appears whole
at close; a torn or garbled last batch of the journal is dropped."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest

from msk.core.errors import DataFileError
from msk.io.parquet import ParquetLog, journal_path, read_journal, read_metadata

COLS = ["t", "x", "y"]


def _row(k: int, dt: float = 0.005) -> np.ndarray:
    return np.array([k * dt, float(k), np.sin(k)])


def _write(log: ParquetLog, n: int, start: int = 0) -> None:
    for k in range(start, start + n):
        log.append(_row(k))


def test_while_recording_only_the_journal_exists_and_holds_every_flushed_row(tmp_path):
    out = tmp_path / "a.parquet"
    log = ParquetLog(out, COLS, {"msk.schema": "run/1"}, rows_per_group=1000)
    assert log.journal == journal_path(out) == tmp_path / "a.parquet.partial"
    _write(log, 450)  # 0.005 s per row: a flush every 0.5 s of robot time (101 rows)
    assert not out.exists()
    j = read_journal(log.journal)
    assert j.rows == log.rows_written == 404 and j.batches == 4 and j.dropped is None
    assert j.metadata["msk.schema"] == "run/1"
    np.testing.assert_array_equal(j.table.column("x").to_numpy(), np.arange(404.0))
    log.close()
    assert not log.journal.exists()


@pytest.mark.parametrize("dt, every", [(0.02, 0.5), (0.005, 1.0), (0.005, 0.1)])
def test_flush_interval_in_robot_time(tmp_path, dt, every):
    """A flush whenever the buffered rows span flush_every seconds of robot time: every batch spans that
    (to one period), so a crash loses at most flush_every + one period of robot time."""
    log = ParquetLog(tmp_path / "a.parquet", COLS, {}, rows_per_group=100000, flush_every=every)
    n = int(round(3.5 * every / dt))
    for k in range(n):
        log.append(_row(k, dt))
    j = read_journal(log.journal)
    assert j.batches == 3
    for b in j.table.column("t").chunks:
        span = b.to_numpy()[-1] - b.to_numpy()[0]
        assert every - 1e-9 <= span <= every + dt + 1e-9
    assert (n - 1) * dt - j.table.column("t").to_numpy()[-1] < every + dt + 1e-9  # what is still buffered
    log.abort()


def test_close_writes_row_groups_and_all_metadata_atomically(tmp_path):
    out = tmp_path / "a.parquet"
    out.write_bytes(b"the previous file")
    log = ParquetLog(out, COLS, {"msk.schema": "run/1", "msk.joints": [{"name": "j"}]}, rows_per_group=1000)
    _write(log, 2500)
    assert out.read_bytes() == b"the previous file"  # untouched until close
    log.update_metadata({"msk.exit_reason": "completed", "msk.timing": {"p50": 1.0}})
    log.close()
    log.close()  # twice is fine
    f = pq.ParquetFile(out)
    assert f.metadata.num_rows == 2500
    assert [f.metadata.row_group(i).num_rows for i in range(f.metadata.num_row_groups)] == [1000, 1000, 500]
    md = read_metadata(out)
    assert md["msk.schema"] == "run/1" and md["msk.exit_reason"] == "completed"
    assert md["msk.joints"] == '[{"name": "j"}]' and md["msk.timing"] == '{"p50": 1.0}'
    np.testing.assert_array_equal(pq.read_table(out).column("x").to_numpy(), np.arange(2500.0))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.parquet"]  # no journal, no temporary file


def test_a_torn_last_batch_is_dropped(tmp_path):
    log = ParquetLog(tmp_path / "a.parquet", COLS, {"msk.schema": "run/1"})
    _write(log, 1000)  # 9 batches of 101 rows flushed, 91 buffered
    data = log.journal.read_bytes()
    log.abort()
    torn = tmp_path / "torn.partial"
    sizes = []
    for cut in range(len(data), len(data) - 2000, -37):  # cut anywhere inside the last batch(es)
        torn.write_bytes(data[:cut])
        j = read_journal(torn)
        assert j.rows % 101 == 0 and j.rows <= 909
        np.testing.assert_array_equal(j.table.column("x").to_numpy(), np.arange(float(j.rows)))
        sizes.append(j.rows)
    assert 909 in sizes and 808 in sizes
    torn.write_bytes(data[:len(data) - 100])
    assert read_journal(torn).dropped.startswith("a torn batch")


def test_a_garbled_batch_is_dropped_with_all_after_it(tmp_path):
    log = ParquetLog(tmp_path / "a.parquet", COLS, {})
    _write(log, 1000)
    data = bytearray(log.journal.read_bytes())
    log.abort()
    data[-300] ^= 0x01  # one flipped bit in the last batch's values
    bad = tmp_path / "bad.partial"
    bad.write_bytes(bytes(data))
    j = read_journal(bad)
    assert j.rows == 808 and "checksum" in j.dropped


def test_a_journal_without_a_schema_is_nothing(tmp_path):
    p = tmp_path / "e.partial"
    p.write_bytes(b"")
    with pytest.raises(DataFileError, match="no complete schema"):
        read_journal(p)


def test_a_journal_with_rows_blocks_a_new_recording_an_empty_one_does_not(tmp_path):
    out = tmp_path / "a.parquet"
    log = ParquetLog(out, COLS, {})
    _write(log, 300)
    log._writer.close()
    log._fh.close()  # as if the process had died: the journal stays
    with pytest.raises(DataFileError, match="msk recover"):
        ParquetLog(out, COLS, {})
    log.journal.write_bytes(b"")  # killed before its first flush
    ParquetLog(out, COLS, {}).close()
    assert pq.read_table(out).num_rows == 0


def test_abort_leaves_the_journal_or_nothing(tmp_path):
    out = tmp_path / "a.parquet"
    log = ParquetLog(out, COLS, {})
    log.abort()
    assert list(tmp_path.iterdir()) == []
    log = ParquetLog(out, COLS, {})
    _write(log, 10)
    log.abort()
    assert not out.exists() and read_journal(log.journal).rows == 10


def test_read_metadata_points_at_msk_recover(tmp_path):
    out = tmp_path / "a.parquet"
    log = ParquetLog(out, COLS, {})
    _write(log, 200)
    log.abort()
    with pytest.raises(DataFileError, match="msk recover"):
        read_metadata(out)


def test_a_missing_directory_is_refused(tmp_path):
    with pytest.raises(DataFileError, match="does not exist"):
        ParquetLog(tmp_path / "nodir" / "a.parquet", COLS, {})
