"""A crash-safe recording writer: rows go to a journal while they are recorded, and the Parquet file appears,
whole, when the recording ends (docs/contracts.md, session and run files, "Recording journal").

A Parquet file has no readable rows until its footer is written, so a process killed mid-recording (SIGKILL,
a power cut) would leave nothing usable.  :class:`ParquetLog` therefore writes, while recording, an Arrow IPC
stream next to the output, ``OUTPUT.partial`` (the *journal*):

* the schema first, with the file's ``msk.*`` key-value metadata in the schema metadata;
* then one record batch per flush, each with custom metadata ``msk.seq`` (0, 1, 2, ...), ``msk.rows`` and
  ``msk.crc32`` (CRC-32 of the batch's float64 values, row-major), so that a torn or garbled last batch is
  detected and dropped (see :func:`read_journal`);
* a flush happens every ``flush_every`` seconds of robot time (the ``t`` column; default 0.5 s) and whenever
  ``rows_per_group`` rows are buffered; each flush hands the batch to the OS (a killed process keeps it) and a
  syncer thread makes it durable with ``os.fdatasync`` off the recording thread: a crash at robot time T loses
  at most the rows after T - ``flush_every`` - one period (a power cut: also the few ms of the last sync).

:meth:`ParquetLog.close` converts the journal into the Parquet file (row groups of ``rows_per_group`` rows,
zstd, the metadata of creation plus :meth:`ParquetLog.update_metadata`): written to a hidden temporary name
in the output's directory, fsynced, moved over ``OUTPUT`` with ``os.replace`` (atomic), the directory
fsynced, then the journal deleted.  ``close`` runs from ``__exit__`` and from a SIGINT/SIGTERM/exception path
alike, so Ctrl-C leaves a valid file; a crash leaves the journal, which ``msk recover OUTPUT``
(:mod:`msk.io.recover`) turns into the file.  Until ``close`` returns, an existing ``OUTPUT`` is untouched.

:class:`ParquetRecords` does the same for tables of typed records (the ``sweep/1`` table): its journal is a
*records journal* of CRC-checked JSON lines, one fsynced line per row (:func:`read_records_journal`).
"""

from __future__ import annotations

import json
import os
import tempfile
import threading
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from msk.core.errors import DataFileError

#: The journal's name next to the output: ``run.parquet`` -> ``run.parquet.partial``.
JOURNAL_SUFFIX = ".partial"
#: Default flush interval [s of robot time] of the journal.
FLUSH_EVERY = 0.5


def journal_path(path: str | Path) -> Path:
    """The journal of a recording to ``path``: ``path`` + ``.partial`` in the same directory."""
    p = Path(path)
    return p.with_name(p.name + JOURNAL_SUFFIX)


def _encode(metadata: dict[str, Any]) -> dict[str, str]:
    return {str(k): (v if isinstance(v, str) else json.dumps(v)) for k, v in metadata.items()}


def _crc(values: np.ndarray) -> int:
    return zlib.crc32(np.ascontiguousarray(values, dtype=np.float64).tobytes())


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(str(directory), os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


@dataclass
class Journal:
    """What :func:`read_journal` found: the complete batches as one table, and what it dropped."""

    path: Path
    table: Any                       # pyarrow.Table of every complete batch, in order
    metadata: dict[str, str]         # the msk.* metadata of the schema
    batches: int                     # complete batches kept
    dropped: str | None = None       # why reading stopped early (a torn/garbled batch), or None
    columns: list[str] = field(default_factory=list)

    @property
    def rows(self) -> int:
        return int(self.table.num_rows)


def read_journal(path: str | Path) -> Journal:
    """Read a journal, keeping every complete, intact batch and dropping the rest.

    Batches are read in order until the stream ends, the reader raises (a torn last message), a batch's
    ``msk.crc32`` or ``msk.rows`` does not match its values, or its ``msk.seq`` is out of order; everything
    from that point on is dropped (and named in :attr:`Journal.dropped`).  DataFileError if not even the
    schema can be read.
    """
    import pyarrow as pa

    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise DataFileError(p, f"cannot read the journal: {e}") from e
    try:
        reader = pa.ipc.open_stream(pa.BufferReader(data))
    except Exception as e:  # pyarrow.lib.ArrowInvalid: empty or torn before the schema ended
        raise DataFileError(p, f"holds no complete schema ({len(data)} bytes): nothing was recorded") from e
    schema = reader.schema
    md = {k.decode(): v.decode() for k, v in (schema.metadata or {}).items()}
    kept = []
    dropped = None
    seq = 0
    while True:
        try:
            batch, custom = reader.read_next_batch_with_custom_metadata()
        except StopIteration:
            break
        except Exception as e:  # a torn message: the reader ran past the end of the data
            dropped = f"a torn batch after batch {seq} ({e.__class__.__name__})"
            break
        cm = {k.decode(): v.decode() for k, v in (custom or {}).items()} if custom is not None else {}
        values = np.column_stack([c.to_numpy(zero_copy_only=False) for c in batch.columns]) \
            if batch.num_columns else np.empty((batch.num_rows, 0))
        try:
            ok = (int(cm["msk.seq"]) == seq and int(cm["msk.rows"]) == batch.num_rows
                  and int(cm["msk.crc32"]) == _crc(values))
        except (KeyError, ValueError):
            ok = False
        if not ok:
            dropped = f"batch {seq}: its checksum or sequence number does not match"
            break
        kept.append(batch)
        seq += 1
    table = pa.Table.from_batches(kept, schema=schema)
    return Journal(p, table, md, len(kept), dropped, list(schema.names))


def write_parquet_atomic(path: str | Path, table: Any, metadata: dict[str, str], rows_per_group: int) -> None:
    """Write ``table`` with file key-value ``metadata`` to ``path`` atomically: a hidden temporary file in the
    same directory, fsynced, then ``os.replace``; the directory is fsynced after.  An existing ``path`` is
    replaced only once the new file is complete."""
    import pyarrow.parquet as pq

    p = Path(path)
    directory = p.parent if str(p.parent) else Path(".")
    table = table.replace_schema_metadata(metadata)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=str(directory))
    try:
        with os.fdopen(fd, "wb") as fh:
            # no dictionary pages: float samples hardly repeat (measured on a 60 s leg9 session: 19.7 ms and
            # 889 kB with them, 12.9 ms and 770 kB without; the values read back are the same)
            pq.write_table(table, fh, compression="zstd", row_group_size=max(1, int(rows_per_group)),
                           use_dictionary=False)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    _fsync_dir(directory)


class ParquetLog:
    """Append float64 rows of fixed columns; crash-safe through a journal (see module docstring).

    ``columns``: ordered column names (all float64); ``metadata``: file key-value metadata (values that are
    not strings are JSON-encoded); ``rows_per_group``: rows per Parquet row group (and the most rows buffered
    before a journal flush); ``time_column``: the robot-time column [s] that drives ``flush_every`` [s]
    (None: flush by row count only).

    A journal left by an earlier crashed recording to the same path is never replaced while it holds rows:
    DataFileError saying to run ``msk recover`` (an empty one is replaced).
    """

    def __init__(self, path: str | Path, columns: list[str], metadata: dict[str, Any],
                 rows_per_group: int = 1000, time_column: str | None = "t",
                 flush_every: float = FLUSH_EVERY) -> None:
        import pyarrow as pa

        self.path = Path(path)
        self.columns = list(columns)
        if len(set(self.columns)) != len(self.columns):
            raise ValueError("duplicate column names")
        self.rows_per_group = max(1, int(rows_per_group))
        self.flush_every = float(flush_every)
        self._t_idx = self.columns.index(time_column) if time_column in self.columns else None
        self._meta = _encode(metadata)
        self._schema = pa.schema([pa.field(c, pa.float64()) for c in self.columns], metadata=self._meta)
        if self.path.parent and not self.path.parent.exists():
            raise DataFileError(self.path, f"directory {self.path.parent} does not exist")
        self.journal = journal_path(self.path)
        check_no_journal(self.path)
        try:
            if self.journal.exists():  # an empty leftover (check_no_journal let it pass): nothing to lose
                self.journal.unlink()
            self._fh = open(self.journal, "xb")  # noqa: SIM115 (closed by close/abort)
        except OSError as e:
            raise DataFileError(self.path, f"cannot write: {e}") from e
        try:
            self._writer = pa.ipc.new_stream(self._fh, self._schema)
            self._sync()
            _fsync_dir(self.journal.parent if str(self.journal.parent) else Path("."))
        except BaseException:
            self._fh.close()
            self.journal.unlink(missing_ok=True)
            raise
        self._buf = np.empty((self.rows_per_group, len(self.columns)))
        # pyarrow imports pandas on its first pa.array() of a numpy array (0.15 s alone, over 1 s next to a busy
        # thread, holding the GIL): pay it here, not at the first row group inside a real-time loop
        pa.array(self._buf[:0, 0])
        self._n = 0
        self._seq = 0
        self.rows_written = 0
        self._closed = False

    @property
    def rows(self) -> int:
        """Rows appended so far (written or still buffered)."""
        return self.rows_written + self._n

    def _sync(self) -> None:
        """Hand the batch to the OS (a SIGKILL keeps it from here on) and wake the syncer thread, which makes
        it durable on disk (fdatasync) off the recording thread.  Measured: one fdatasync takes about 10 ms
        on this project's machines, two 5 ms host periods of a real-time loop; the syncer lags the batch by
        that much, far inside the 1 s a power cut may lose."""
        self._fh.flush()
        if getattr(self, "_sync_thread", None) is None:  # started with the first batch
            self._dirty = threading.Event()
            self._stop_sync = False
            self._sync_thread = threading.Thread(target=self._syncer, name="msk-journal-sync", daemon=True)
            self._sync_thread.start()
        self._dirty.set()

    def _syncer(self) -> None:
        sync = getattr(os, "fdatasync", os.fsync)
        while True:
            self._dirty.wait()
            self._dirty.clear()
            if self._stop_sync:
                return
            try:
                sync(self._fh.fileno())
            except (OSError, ValueError):  # closed under us at the end: close() syncs itself
                return

    def _stop_syncer(self) -> None:
        if getattr(self, "_sync_thread", None) is not None:
            self._stop_sync = True
            self._dirty.set()
            self._sync_thread.join()
            self._sync_thread = None
        if not self._fh.closed:
            self._fh.flush()
            getattr(os, "fdatasync", os.fsync)(self._fh.fileno())

    def append(self, row: np.ndarray) -> None:
        """Append one row (len(columns) floats); flushes when ``rows_per_group`` rows are buffered or the
        buffer spans ``flush_every`` seconds of robot time."""
        self._buf[self._n] = row
        self._n += 1
        if self._n == self.rows_per_group:
            self.flush()
        elif self._t_idx is not None:
            span = self._buf[self._n - 1, self._t_idx] - self._buf[0, self._t_idx]
            if span >= self.flush_every:
                self.flush()

    def flush(self) -> None:
        """Write the buffered rows to the journal as one record batch: it survives the process dying on return,
        and a power cut once the syncer thread's fdatasync (some ms later) is done."""
        if self._n == 0 or self._closed:
            return
        import pyarrow as pa

        n = self._n
        data = self._buf[:n]
        # the columns as slices of one column-major buffer (no per-column numpy conversion: measured 53 against
        # 92 us for 25 rows of 33 columns)
        buf = pa.py_buffer(np.ascontiguousarray(data.T))
        f64 = pa.float64()
        batch = pa.RecordBatch.from_arrays([pa.Array.from_buffers(f64, n, [None, buf], offset=i * n)
                                            for i in range(len(self.columns))], schema=self._schema)
        custom = {"msk.seq": str(self._seq), "msk.rows": str(self._n), "msk.crc32": str(_crc(data))}
        self._writer.write_batch(batch, custom_metadata=custom)
        self._sync()
        self._seq += 1
        self.rows_written += self._n
        self._n = 0

    def update_metadata(self, extra: dict[str, Any]) -> None:
        """Add file key-value metadata known only at the end (timing figures, exit reason); written into the
        Parquet file at :meth:`close`."""
        self._meta.update(_encode(extra))

    def _end_journal(self) -> bool:
        """Flush what is buffered and close the journal (writer, syncer, file); False if it was closed already."""
        if self._closed:
            return False
        try:
            self.flush()
        finally:
            self._closed = True
            try:
                self._writer.close()
            finally:
                self._stop_syncer()
                self._fh.close()
        return True

    def close(self) -> None:
        """Flush, then turn the journal into the Parquet file at ``path`` (atomically) and delete the journal.
        Safe to call twice."""
        if not self._end_journal():
            return
        # the journal just closed, read back as written: its batches' checksums and sequence numbers guard
        # against torn writes of a crash, which msk recover (read_journal) checks; here only the row count
        # (measured on a 30 s leg9 session: 7.4-7.8 ms with the checks, 1.4 ms without)
        import pyarrow as pa

        try:
            table = pa.ipc.open_stream(pa.BufferReader(self.journal.read_bytes())).read_all()
        except (OSError, pa.ArrowInvalid) as e:  # pragma: no cover - the journal is ours and fsynced
            raise DataFileError(self.journal, f"cannot read the journal back ({e}); it is kept, see msk recover") \
                from e
        if table.num_rows != self.rows_written:  # pragma: no cover - the journal is ours and fsynced
            raise DataFileError(self.journal, f"holds {table.num_rows} rows, {self.rows_written} were written; the "
                                              "journal is kept, see msk recover")
        write_parquet_atomic(self.path, table, self._meta, self.rows_per_group)
        self.journal.unlink()

    def abort(self) -> None:
        """Stop without writing the Parquet file: flush what is buffered and leave the journal (for
        ``msk recover``), or delete it if it holds no rows.  Safe to call twice and after :meth:`close`."""
        if not self._end_journal():
            return
        if self.rows_written == 0:
            self.journal.unlink(missing_ok=True)

    def __enter__(self) -> ParquetLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def check_no_journal(path: str | Path) -> None:
    """DataFileError if ``path`` has a journal of a crashed recording that holds rows (they would be lost
    by a new recording to ``path``); a journal without a complete row is not an obstacle."""
    p = Path(path)
    j = journal_path(p)
    if not j.exists():
        return
    rows = journal_rows(j)
    if rows:
        raise DataFileError(p, f"{j} holds {rows} rows of an interrupted recording; run `msk recover {p}` "
                               f"first (or delete {j} to discard them)")


def read_metadata(path: str | Path) -> dict[str, str]:
    """The file key-value metadata of a Parquet file as str -> str; DataFileError if it is not Parquet."""
    import pyarrow.parquet as pq

    p = Path(path)
    if not p.is_file():
        j = journal_path(p)
        if j.is_file():
            raise DataFileError(p, f"file not found, but {j} holds an interrupted recording: "
                                   f"run `msk recover {p}`")
        raise DataFileError(p, "file not found")
    try:
        md = pq.read_metadata(str(p)).metadata or {}
    except Exception as e:  # pyarrow.lib.ArrowInvalid and friends
        raise DataFileError(p, f"not a Parquet file ({e.__class__.__name__}: {e})") from e
    out: dict[str, str] = {}
    for k, v in md.items():
        if k.startswith(b"ARROW:"):
            continue
        try:
            out[k.decode("utf-8")] = v.decode("utf-8")
        except UnicodeDecodeError:
            raise DataFileError(p, f"metadata key {k.decode('utf-8', 'replace')!r}: not UTF-8 text "
                                   "(a damaged or foreign file)") from None
    return out


#: First line of a records journal (the journal of :class:`ParquetRecords`): JSON with this key.
RECORDS_JOURNAL = "msk.records-journal/1"


def _line(doc: dict[str, Any]) -> bytes:
    """One journal line: ``CRC32(json) json\n`` (CRC as 8 hex digits)."""
    body = json.dumps(doc, separators=(",", ":"), allow_nan=True).encode("utf-8")
    return b"%08x " % zlib.crc32(body) + body + b"\n"


def is_records_journal(path: str | Path) -> bool:
    """True if ``path`` starts like a records journal (JSON lines), False for an Arrow IPC stream (the journal
    of :class:`ParquetLog`, which starts with the 0xFFFFFFFF continuation marker) or an unreadable file."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(10)
    except OSError:
        return False
    return len(head) == 10 and head[8:10] == b" {" and all(c in b"0123456789abcdef" for c in head[:8])


@dataclass
class RecordsJournal:
    """What :func:`read_records_journal` found: the columns, the metadata of creation, every intact row."""

    path: Path
    columns: list[tuple[str, str]]
    metadata: dict[str, str]
    row_list: list[dict[str, Any]]
    dropped: str | None = None

    @property
    def rows(self) -> int:
        return len(self.row_list)

    @property
    def batches(self) -> int:  # one row per line: the counterpart of Journal.batches
        return len(self.row_list)

    def table(self) -> Any:
        """The rows as a pyarrow Table with the journal's typed columns and metadata."""
        return records_table(self.columns, self.row_list, self.metadata)


def read_records_journal(path: str | Path) -> RecordsJournal:
    """Read a records journal, keeping every intact row and dropping the rest.

    Lines are read in order until the data ends, a line has no newline (torn by a crash), its CRC-32 does
    not match, it is not JSON, or its ``seq`` is out of order; that line and everything after it are dropped
    (named in :attr:`RecordsJournal.dropped`).  DataFileError if the header line is not intact.
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise DataFileError(p, f"cannot read the journal: {e}") from e
    docs: list[dict[str, Any]] = []
    dropped = None
    pos = 0
    while pos < len(data):
        end = data.find(b"\n", pos)
        if end < 0:
            dropped = f"a torn line after row {max(0, len(docs) - 1)} ({len(data) - pos} bytes)"
            break
        line = data[pos:end]
        pos = end + 1
        try:
            crc, body = int(line[:8], 16), line[9:]
            ok = line[8:9] == b" " and zlib.crc32(body) == crc
            doc = json.loads(body) if ok else None
        except ValueError:
            ok, doc = False, None
        seq = len(docs) - 1  # the header is line -1
        if not ok or not isinstance(doc, dict) or (docs and doc.get("seq") != seq):
            dropped = (f"line {len(docs) + 1}: its checksum or sequence number does not match" if docs
                       else "the header line is damaged")
            break
        docs.append(doc)
    if not docs or docs[0].get("journal") != RECORDS_JOURNAL:
        raise DataFileError(p, f"holds no intact header ({len(data)} bytes): nothing was recorded")
    head = docs[0]
    columns = [(str(n), str(t)) for n, t in head.get("columns", [])]
    rows = [d.get("row", {}) for d in docs[1:]]
    return RecordsJournal(p, columns, {str(k): str(v) for k, v in head.get("metadata", {}).items()}, rows,
                          dropped)


def _typed(columns: list[tuple[str, str]], row: dict[str, Any]) -> dict[str, Any]:
    """``row`` with each value as its column's type (float, int, str; numpy scalars too); a missing or NaN
    float is None (NaN in the table), a missing int or string is None (null)."""
    out: dict[str, Any] = {}
    for name, typ in columns:
        v = row.get(name)
        if v is None or (isinstance(v, float | np.floating) and v != v):
            out[name] = None
        elif typ == "float64":
            out[name] = float(v)
        elif typ == "int64":
            out[name] = int(v)
        else:
            out[name] = str(v)
    return out


def records_table(columns: list[tuple[str, str]], rows: list[dict[str, Any]], metadata: dict[str, str]) -> Any:
    """Rows of typed columns as a pyarrow Table (a missing float is NaN, a missing int or string null)."""
    import pyarrow as pa

    schema = pa.schema([pa.field(n, getattr(pa, t)()) for n, t in columns], metadata=metadata)
    arrays = []
    for name, typ in columns:
        vals = [r.get(name) for r in rows]
        if typ == "float64":
            vals = [float("nan") if v is None else float(v) for v in vals]
        arrays.append(pa.array(vals, type=getattr(pa, typ)()))
    return pa.Table.from_arrays(arrays, schema=schema)


def journal_rows(path: str | Path) -> int:
    """The intact rows of the journal at ``path``, of either kind (0 if it holds none or is unreadable)."""
    try:
        if is_records_journal(path):
            return read_records_journal(path).rows
        return read_journal(path).rows
    except DataFileError:
        return 0


class ParquetRecords:
    """Append rows of typed columns (float64, int64, string) for a Parquet file: the writer of tables whose
    rows are records rather than samples (``sweep/1``), crash-safe through a journal as :class:`ParquetLog`.

    While recording, the rows go to ``OUTPUT.partial``, a *records journal* of JSON lines, each
    ``CRC32 JSON`` (CRC-32 of the JSON text as 8 hex digits): first the header ``{"journal":
    "msk.records-journal/1", "columns": [[name, type], ...], "metadata": {...}}``, then one line per row,
    ``{"seq": 0, 1, ..., "row": {column: value}}`` (floats exactly, as JSON numbers; NaN as null).  Every
    append writes its line and fsyncs it before returning (a record costs seconds to make; a crash loses
    none that was appended).  :meth:`close` writes the Parquet file from the journal atomically (hidden
    temporary file, fsync, ``os.replace``, directory fsync) and deletes the journal; until then an existing
    ``OUTPUT`` is untouched.  :meth:`abort` leaves the journal for ``msk recover`` (:mod:`msk.io.recover`).

    ``columns``: ordered ``(name, type)`` pairs, type one of ``"float64"``, ``"int64"``, ``"string"``; a row is
    a dict; a missing float is NaN, a missing int or string is null.  ``rows``: rows the new journal starts
    with (a resumed table's).  A journal that holds rows already at the path stops the writer (DataFileError
    naming ``msk recover``) unless ``replace_journal`` (its rows were read and are among ``rows``): the new
    journal, with ``rows``, is then written to a temporary name, fsynced and moved over the old one, so
    at every moment one of the two is complete on disk.
    """

    TYPES = ("float64", "int64", "string")

    def __init__(self, path: str | Path, columns: list[tuple[str, str]], metadata: dict[str, Any],
                 rows_per_group: int = 1, rows: list[dict[str, Any]] | tuple = (),
                 replace_journal: bool = False) -> None:
        self.path = Path(path)
        self.columns = [(str(n), str(t)) for n, t in columns]
        names = [n for n, _ in self.columns]
        if len(set(names)) != len(names):
            raise ValueError("duplicate column names")
        bad = [t for _, t in self.columns if t not in self.TYPES]
        if bad:
            raise ValueError(f"column type {bad[0]!r} is not one of {self.TYPES}")
        self._names = set(names)
        self.rows_per_group = max(1, int(rows_per_group))
        self._meta = _encode(metadata)
        if self.path.parent and not self.path.parent.exists():
            raise DataFileError(self.path, f"directory {self.path.parent} does not exist")
        self.journal = journal_path(self.path)
        if not replace_journal:
            check_no_journal(self.path)
        self.rows_written = 0
        self._closed = False
        directory = self.path.parent if str(self.path.parent) else Path(".")
        lines = [_line({"journal": RECORDS_JOURNAL, "columns": [list(c) for c in self.columns],
                        "metadata": self._meta})]
        for r in rows:
            self._check(r)
            lines.append(_line({"seq": len(lines) - 1, "row": _typed(self.columns, r)}))
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{self.journal.name}.", suffix=".tmp", dir=str(directory))
            with os.fdopen(fd, "wb") as fh:
                fh.write(b"".join(lines))
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, self.journal)
            _fsync_dir(directory)
            self._fh = open(self.journal, "ab")  # noqa: SIM115 (closed by close/abort)
        except OSError as e:
            raise DataFileError(self.path, f"cannot write: {e}") from e
        self.rows_written = len(lines) - 1

    @property
    def rows(self) -> int:
        return self.rows_written

    def _check(self, row: dict[str, Any]) -> None:
        extra = set(row) - self._names
        if extra:
            raise ValueError(f"unknown columns {sorted(extra)}")

    def append(self, row: dict[str, Any]) -> None:
        """Append one row, durable on return (written and fsynced); keys not among the columns are an error
        (a typo would lose data silently)."""
        if self._closed:
            raise ValueError("append to a closed writer")
        self._check(row)
        self._fh.write(_line({"seq": self.rows_written, "row": _typed(self.columns, row)}))
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self.rows_written += 1

    def flush(self) -> None:
        """Nothing to do: every row is durable when :meth:`append` returns (kept for the writers' API)."""

    def update_metadata(self, extra: dict[str, Any]) -> None:
        """Key-value metadata known only at the end, written into the Parquet file at :meth:`close`."""
        self._meta.update(_encode(extra))

    def finish_table(self, table: Any) -> Any:
        """The table as the Parquet file holds it (a subclass sorts it); the journal's order by default."""
        return table

    def close(self) -> None:
        """Turn the journal into the Parquet file at ``path`` (atomically) and delete the journal.  Safe to
        call twice."""
        if self._closed:
            return
        self._closed = True
        self._fh.close()
        journal = read_records_journal(self.journal)
        if journal.rows != self.rows_written:  # pragma: no cover - the journal is ours and fsynced
            raise DataFileError(self.journal, f"holds {journal.rows} rows, {self.rows_written} were written "
                                              f"({journal.dropped}); the journal is kept, see msk recover")
        table = self.finish_table(records_table(self.columns, journal.row_list, self._meta))
        write_parquet_atomic(self.path, table, self._meta, self.rows_per_group)
        self.journal.unlink()

    def abort(self) -> None:
        """Stop without writing the Parquet file: leave the journal (for ``msk recover`` or ``--resume``), or
        delete it if it holds no rows.  Safe to call twice and after :meth:`close`."""
        if self._closed:
            return
        self._closed = True
        self._fh.close()
        if self.rows_written == 0:
            self.journal.unlink(missing_ok=True)

    def __enter__(self) -> ParquetRecords:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
