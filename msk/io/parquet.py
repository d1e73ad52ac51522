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
            pq.write_table(table, fh, compression="zstd", row_group_size=max(1, int(rows_per_group)))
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

        data = self._buf[: self._n]
        batch = pa.RecordBatch.from_arrays([pa.array(data[:, i]) for i in range(len(self.columns))],
                                           schema=self._schema)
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
        journal = read_journal(self.journal)
        if journal.rows != self.rows_written:  # pragma: no cover - the journal is ours and fsynced
            raise DataFileError(self.journal, f"holds {journal.rows} rows, {self.rows_written} were written "
                                              f"({journal.dropped}); the journal is kept, see msk recover")
        write_parquet_atomic(self.path, journal.table, self._meta, self.rows_per_group)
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
    try:
        rows = read_journal(j).rows
    except DataFileError:
        rows = 0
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


class ParquetRecords:
    """Append rows of typed columns (float64, int64, string) to a Parquet file in row groups: the writer of
    tables whose rows are records rather than samples (``sweep/1``).  Unlike :class:`ParquetLog` it keeps no
    journal: the rows go straight into row groups of the Parquet file, handed to the OS at each ``flush``, and
    ``close`` (from ``__exit__``, Ctrl-C or SIGTERM paths alike) writes the footer; a process killed before
    ``close`` leaves a file without a footer.

    ``columns``: ordered ``(name, type)`` pairs, type one of ``"float64"``, ``"int64"``, ``"string"``; a row is
    a dict; a missing float is NaN, a missing int or string is null.
    """

    TYPES = ("float64", "int64", "string")

    def __init__(self, path: str | Path, columns: list[tuple[str, str]], metadata: dict[str, Any],
                 rows_per_group: int = 1) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        self.path = Path(path)
        self.columns = [(str(n), str(t)) for n, t in columns]
        names = [n for n, _ in self.columns]
        if len(set(names)) != len(names):
            raise ValueError("duplicate column names")
        bad = [t for _, t in self.columns if t not in self.TYPES]
        if bad:
            raise ValueError(f"column type {bad[0]!r} is not one of {self.TYPES}")
        self.rows_per_group = max(1, int(rows_per_group))
        self._meta = {str(k): (v if isinstance(v, str) else json.dumps(v)) for k, v in metadata.items()}
        self._schema = pa.schema([pa.field(n, getattr(pa, t)()) for n, t in self.columns], metadata=self._meta)
        if self.path.parent and not self.path.parent.exists():
            raise DataFileError(self.path, f"directory {self.path.parent} does not exist")
        try:
            self._writer = pq.ParquetWriter(str(self.path), self._schema, compression="zstd")
        except OSError as e:
            raise DataFileError(self.path, f"cannot write: {e}") from e
        self._buf: list[dict[str, Any]] = []
        self.rows_written = 0
        self._closed = False

    @property
    def rows(self) -> int:
        return self.rows_written + len(self._buf)

    def append(self, row: dict[str, Any]) -> None:
        """Append one row; keys not among the columns are an error (a typo would lose data silently)."""
        extra = set(row) - {n for n, _ in self.columns}
        if extra:
            raise ValueError(f"unknown columns {sorted(extra)}")
        self._buf.append(row)
        if len(self._buf) >= self.rows_per_group:
            self.flush()

    def flush(self) -> None:
        if not self._buf or self._closed:
            return
        import pyarrow as pa

        arrays = []
        for name, typ in self.columns:
            vals = [r.get(name) for r in self._buf]
            if typ == "float64":
                vals = [float("nan") if v is None else float(v) for v in vals]
            arrays.append(pa.array(vals, type=getattr(pa, typ)()))
        self._writer.write_table(pa.Table.from_arrays(arrays, schema=self._schema))
        self.rows_written += len(self._buf)
        self._buf = []

    def update_metadata(self, extra: dict[str, Any]) -> None:
        """Key-value metadata known only at the end, written into the footer at :meth:`close`."""
        enc = {str(k): (v if isinstance(v, str) else json.dumps(v)) for k, v in extra.items()}
        self._meta.update(enc)
        self._writer.add_key_value_metadata(enc)

    def close(self) -> None:
        if self._closed:
            return
        try:
            self.flush()
        finally:
            self._closed = True
            self._writer.close()

    def __enter__(self) -> ParquetRecords:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
