"""A streaming Parquet writer: rows are buffered and flushed as row groups, so an interrupted recording keeps
every row written before the interruption (docs/contracts.md, session and run files).

The file is written to its final path directly; each flushed row group is durable once ``flush`` returns,
and the footer (with the key-value metadata) is written by ``close``.  ``close`` runs from ``__exit__`` and
from a SIGINT/exception path alike, so Ctrl-C leaves a valid file.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from msk.core.errors import DataFileError


class ParquetLog:
    """Append float64 rows of fixed columns to a Parquet file in row groups.

    ``columns``: ordered column names (all float64); ``metadata``: file key-value metadata (values that are
    not strings are JSON-encoded); ``rows_per_group``: rows buffered before a row group is written.
    """

    def __init__(self, path: str | Path, columns: list[str], metadata: dict[str, Any],
                 rows_per_group: int = 1000) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        self.path = Path(path)
        self.columns = list(columns)
        if len(set(self.columns)) != len(self.columns):
            raise ValueError("duplicate column names")
        self.rows_per_group = max(1, int(rows_per_group))
        self._meta = {str(k): (v if isinstance(v, str) else json.dumps(v)) for k, v in metadata.items()}
        self._schema = pa.schema([pa.field(c, pa.float64()) for c in self.columns], metadata=self._meta)
        if self.path.parent and not self.path.parent.exists():
            raise DataFileError(self.path, f"directory {self.path.parent} does not exist")
        try:
            self._writer = pq.ParquetWriter(str(self.path), self._schema, compression="zstd")
        except OSError as e:
            raise DataFileError(self.path, f"cannot write: {e}") from e
        self._buf = np.empty((self.rows_per_group, len(self.columns)))
        # pyarrow imports pandas on its first pa.array() of a numpy array (0.15 s alone, over 1 s next to a busy
        # thread, holding the GIL): pay it here, not at the first row group inside a real-time loop
        pa.array(self._buf[:0, 0])
        self._n = 0
        self.rows_written = 0
        self._closed = False

    @property
    def rows(self) -> int:
        """Rows appended so far (written or still buffered)."""
        return self.rows_written + self._n

    def append(self, row: np.ndarray) -> None:
        """Append one row (len(columns) floats)."""
        self._buf[self._n] = row
        self._n += 1
        if self._n == self.rows_per_group:
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows as one row group."""
        if self._n == 0 or self._closed:
            return
        import pyarrow as pa

        data = self._buf[: self._n]
        table = pa.Table.from_arrays([pa.array(data[:, i]) for i in range(len(self.columns))],
                                     schema=self._schema)
        self._writer.write_table(table)
        self.rows_written += self._n
        self._n = 0

    def update_metadata(self, extra: dict[str, Any]) -> None:
        """Add file key-value metadata known only at the end (timing figures, exit reason).

        Written into the Parquet footer at :meth:`close`; keys should be new ones (readers of the Arrow
        schema metadata see the values given at creation).
        """
        enc = {str(k): (v if isinstance(v, str) else json.dumps(v)) for k, v in extra.items()}
        self._meta.update(enc)
        self._writer.add_key_value_metadata(enc)

    def close(self) -> None:
        """Flush and write the footer.  Safe to call twice."""
        if self._closed:
            return
        try:
            self.flush()
        finally:
            self._closed = True
            self._writer.close()

    def __enter__(self) -> ParquetLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_metadata(path: str | Path) -> dict[str, str]:
    """The file key-value metadata of a Parquet file as str -> str; DataFileError if it is not Parquet."""
    import pyarrow.parquet as pq

    p = Path(path)
    if not p.is_file():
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
