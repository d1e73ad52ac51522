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


# ------------------------------------------------------------------ ParquetRecords: the records journal

REC_COLS = [("k", "int64"), ("name", "string"), ("x", "float64")]


def _rec(k: int) -> dict:
    return {"k": k, "name": f"row {k}\nwith a newline", "x": k / 3.0}


def test_records_are_journalled_durably_and_the_file_appears_whole_at_close(tmp_path):
    from msk.io.parquet import ParquetRecords, is_records_journal, read_records_journal

    out = tmp_path / "t.parquet"
    out.write_bytes(b"the previous file")
    w = ParquetRecords(out, REC_COLS, {"msk.schema": "sweep/1", "msk.list": [1, 2]})
    for k in range(3):
        w.append(_rec(k))
    w.append({"k": np.int64(3), "name": None, "x": float("nan")})  # numpy scalars, a null, a NaN
    assert out.read_bytes() == b"the previous file"  # untouched until close
    assert is_records_journal(w.journal) and not is_records_journal(out)
    j = read_records_journal(w.journal)  # every appended row is on disk already
    assert j.rows == 4 and j.dropped is None and j.columns == REC_COLS
    assert j.metadata["msk.list"] == "[1, 2]" and j.row_list[1] == _rec(1)
    w.update_metadata({"msk.complete": True})
    w.close()
    assert not w.journal.exists()
    t = pq.read_table(out)
    assert t.column("k").to_pylist() == [0, 1, 2, 3] and t.column("name").to_pylist()[3] is None
    assert t.column("x").to_pylist()[:3] == [0.0, 1 / 3.0, 2 / 3.0]  # exactly, through JSON
    assert np.isnan(t.column("x").to_pylist()[3])
    md = read_metadata(out)
    assert md["msk.complete"] == "true" and md["msk.schema"] == "sweep/1"
    w.close()  # twice is fine


@pytest.mark.parametrize("damage", ["torn", "garbled"])
def test_a_torn_or_garbled_record_line_is_dropped_with_all_after_it(tmp_path, damage):
    from msk.io.parquet import ParquetRecords, read_records_journal

    w = ParquetRecords(tmp_path / "t.parquet", REC_COLS, {})
    for k in range(4):
        w.append(_rec(k))
    w._fh.close()  # killed: no close
    data = w.journal.read_bytes()
    lines = data.split(b"\n")
    if damage == "torn":
        data = data[: len(data) - len(lines[-2]) // 2 - 1]  # half of the last line, no newline
        kept = 3
    else:
        lines[2] = lines[2].replace(b"row 1", b"row 7")  # the second row, its CRC now wrong
        data = b"\n".join(lines)
        kept = 1
    w.journal.write_bytes(data)
    j = read_records_journal(w.journal)
    assert j.rows == kept and j.row_list == [_rec(k) for k in range(kept)] and j.dropped


def test_a_records_journal_with_rows_blocks_a_new_writer_unless_replaced(tmp_path):
    from msk.io.parquet import ParquetRecords, check_no_journal, read_records_journal

    out = tmp_path / "t.parquet"
    w = ParquetRecords(out, REC_COLS, {})
    w.append(_rec(0))
    w._fh.close()  # killed
    with pytest.raises(DataFileError, match="msk recover"):
        check_no_journal(out)
    with pytest.raises(DataFileError, match="1 rows"):
        ParquetRecords(out, REC_COLS, {})
    # a resumed writer starts from the rows it read; the old journal is replaced whole
    w2 = ParquetRecords(out, REC_COLS, {}, rows=read_records_journal(w.journal).row_list, replace_journal=True)
    assert read_records_journal(w2.journal).row_list == [_rec(0)]
    w2.append(_rec(1))
    w2.abort()  # leaves the journal
    assert read_records_journal(w2.journal).rows == 2 and not out.exists()


def test_an_unknown_record_column_is_an_error(tmp_path):
    from msk.io.parquet import ParquetRecords

    w = ParquetRecords(tmp_path / "t.parquet", REC_COLS, {})
    with pytest.raises(ValueError, match="unknown columns"):
        w.append({"k": 1, "typo": 2})
    w.abort()
    assert not w.journal.exists()  # no row: nothing left
