"""``msk recover FILE``: the journal a crashed recording left next to FILE (``FILE.partial``, see
:mod:`msk.io.parquet`) turned into a valid session/run file at FILE, marked as interrupted; or the records
journal a killed ``msk sweep`` left turned into its sweep/1 file, marked incomplete.

The recovered file holds every complete batch of the journal (a torn or garbled last batch is dropped), with
the metadata the recording was started with plus ``msk.exit_reason = "interrupted"`` (as after Ctrl-C),
``msk.rows`` and ``msk.recovered`` (JSON: the journal, the batches kept, what was dropped).  A run log also
gets ``msk.fault = null``; the figures known only at a clean end (``msk.timing``) are absent.  A sweep file
gets, instead of ``msk.exit_reason``, ``msk.complete = false`` (as after Ctrl-C), its rows sorted by (draw,
controller, gain point); ``msk.engine``, ``msk.workers`` and ``msk.wall_time`` are absent.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from msk.core.errors import DataFileError
from msk.io.parquet import (
    JOURNAL_SUFFIX,
    is_records_journal,
    journal_path,
    read_journal,
    read_metadata,
    read_records_journal,
    write_parquet_atomic,
)

#: Parquet row-group size of a recovered file, by schema family (as the writers use).
_ROWS_PER_GROUP = {"session": 500, "run": 1000, "sweep": 1000}


@dataclass
class Recovered:
    """What :func:`recover` wrote: ``rows``, robot time ``t_first``..``t_last`` [s] (NaN without a ``t``
    column), the journal's batches kept, what was dropped (or None)."""

    path: Path
    journal: Path
    schema: str
    rows: int
    t_first: float
    t_last: float
    batches: int
    dropped: str | None

    @property
    def duration(self) -> float:
        """Robot time covered by the kept rows [s] (last t - first t)."""
        return self.t_last - self.t_first if self.rows else 0.0


def target_of(path: str | Path) -> Path:
    """The file to recover: ``FILE`` itself, or ``FILE`` when given its journal ``FILE.partial``."""
    p = Path(path)
    if p.name.endswith(JOURNAL_SUFFIX) and len(p.name) > len(JOURNAL_SUFFIX):
        return p.with_name(p.name[: -len(JOURNAL_SUFFIX)])
    return p


def recover(path: str | Path, overwrite: bool = False) -> Recovered:
    """Turn the journal next to ``path`` into the Parquet file ``path`` and delete the journal.

    DataFileError (exit 2) when there is nothing to recover (no journal, or no complete row in it) and when
    ``path`` exists and ``overwrite`` is False (a valid file there is never replaced unasked).
    """
    p = target_of(path)
    j = journal_path(p)
    if not j.is_file():
        if p.is_file():
            raise DataFileError(p, f"nothing to recover: there is no journal {j.name} next to it (the file was "
                                   "finalised, or was not written by msk)")
        raise DataFileError(p, f"nothing to recover: neither the file nor its journal {j.name} exists")
    records = is_records_journal(j)
    try:
        jr = read_records_journal(j) if records else read_journal(j)
    except DataFileError as e:
        raise DataFileError(p, f"nothing to recover: {j} {e.problem}") from e
    if jr.rows == 0:
        raise DataFileError(p, f"nothing to recover: {j} holds no complete row (the recording was stopped "
                               "before its first flush); delete it")
    if p.exists() and not overwrite:
        import pyarrow.parquet as pq

        try:
            old = read_metadata(p)
            n_old = pq.ParquetFile(str(p)).metadata.num_rows
            what = f"a valid file ({old.get('msk.schema', 'Parquet')}, {n_old} rows)"
        except Exception:  # not Parquet, unreadable
            n_old, what = -1, "a file"
        if n_old >= jr.rows:  # killed after the file was finalised, before the journal was deleted
            raise DataFileError(p, f"exists and is {what}: it holds every row of {j.name} ({jr.rows}), so the "
                                   f"recording was finalised; delete {j} (or give --overwrite)")
        raise DataFileError(p, f"exists and is {what}; give --overwrite to replace it with the {jr.rows} rows "
                               f"recovered from {j.name}, or move it away first")
    schema = jr.metadata.get("msk.schema", "")
    meta = dict(jr.metadata)
    meta["msk.rows"] = str(jr.rows)
    meta["msk.recovered"] = json.dumps({"journal": j.name, "batches": jr.batches, "dropped": jr.dropped})
    if schema.startswith("sweep/"):  # a killed msk sweep: its rows sorted as a finished sweep's, incomplete
        from msk.io.sweep import sorted_table

        meta["msk.complete"] = "false"
        table = sorted_table(jr.table(), list(json.loads(meta.get("msk.controllers", "[]"))))
    else:
        meta["msk.exit_reason"] = "interrupted"
        table = jr.table
    if schema.startswith("run/"):
        meta.setdefault("msk.fault", "null")
    rpg = _ROWS_PER_GROUP.get(schema.split("/")[0], 1000)
    write_parquet_atomic(p, table, meta, rpg)
    j.unlink()
    t_first = t_last = float("nan")
    if "t" in table.column_names:
        t = table.column("t").to_numpy(zero_copy_only=False)
        t_first, t_last = float(np.min(t)), float(np.max(t))
    return Recovered(p, j, schema, jr.rows, t_first, t_last, jr.batches, jr.dropped)
