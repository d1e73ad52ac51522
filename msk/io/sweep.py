"""The ``sweep/1`` table of ``msk sweep`` (docs/contracts.md, "Sweep file"): one row per run of a robustness
sweep, journalled row by row as the runs finish (:class:`SweepWriter`: crash-safe like the run and session
writers, ``OUTPUT.partial``) and written, sorted by (draw, controller, gain point), when the sweep ends.

Columns, in order:

* ``draw`` (int), ``controller`` (string), ``gain`` (int: the index of the gain point), ``run_seed`` (int:
  the seed of the run's simulator noise and of its plant draw, from the sweep's seed and the draw);
* ``set.KEY`` for every ``--set KEY=V1,V2,...`` of the sweep: the gain point's value (float, or string
  when a value is not a number);
* ``p.SECTION.KEY[.ITEM][.AXIS]`` (float): the drawn plant parameters of ``--plant`` (ITEM a link, muscle
  or joint name, AXIS x/y/z for a vector entry);
* ``exit_reason`` (completed, fault, error), ``fault_kind`` (the run summary's fault kind, or for
  ``error`` the exception's class; empty when completed), ``message`` (string), ``warnings`` (int: the
  warnings msk logged during the run, e.g. infeasible force distributions; kept out of the terminal);
* ``duration`` [s] (simulated time run), ``wall_time`` [s];
* ``reps`` (int: repetitions with figures), ``repI.FIGURE`` for I < the trajectory's repetitions and each
  FIGURE of :data:`FIGURES` (the run summary's per-repetition metrics), and ``FIGURE``: their mean over the
  repetitions with a finite value.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from msk.core.errors import DataFileError
from msk.io.parquet import ParquetRecords, read_metadata

SCHEMA = "sweep/1"
#: The per-repetition figures of the run summary (msk.report.metrics.METRIC_KEYS without ``rep``): the mean
#: and max of ||dq|| [rad] (Eq. 5.23), of ||v_ref - v|| [rad/s] and of the spherical joints' angle [rad].
FIGURES = ("dq_mean", "dq_max", "dv_mean", "dv_max", "angle_mean", "angle_max")
#: The columns every sweep file starts with (before set.*, p.*) and the ones after them (before rep*).
KEY_COLUMNS = [("draw", "int64"), ("controller", "string"), ("gain", "int64"), ("run_seed", "int64")]
OUTCOME_COLUMNS = [("exit_reason", "string"), ("fault_kind", "string"), ("message", "string"),
                   ("warnings", "int64"), ("duration", "float64"), ("wall_time", "float64"), ("reps", "int64")]
#: Columns that depend on the machine, not on the sweep (dropped when two sweeps are compared).
TIMING_COLUMNS = ("wall_time",)
#: Rows per Parquet row group of a sweep file.
ROWS_PER_GROUP = 1000


def sweep_columns(set_columns: list[tuple[str, str]], plant_columns: list[str], repetitions: int
                  ) -> list[tuple[str, str]]:
    """The ordered (name, type) columns of a sweep file (see module docstring)."""
    cols = list(KEY_COLUMNS) + list(set_columns) + [(c, "float64") for c in plant_columns] + list(OUTCOME_COLUMNS)
    cols += [(f"rep{i}.{f}", "float64") for i in range(repetitions) for f in FIGURES]
    cols += [(f, "float64") for f in FIGURES]
    return cols


class SweepWriter(ParquetRecords):
    """Writes a sweep/1 file through a records journal (``OUTPUT.partial``, one fsynced JSON line per row:
    a sweep's rows are few and each costs seconds); at :meth:`close` the file appears whole, sorted by
    (draw, controller in the sweep's order, gain point).  ``rows``/``replace_journal``: see
    :class:`msk.io.parquet.ParquetRecords` (``msk sweep --resume``)."""

    def __init__(self, path: str | Path, columns: list[tuple[str, str]], metadata: dict[str, Any],
                 rows: list[dict[str, Any]] | tuple = (), replace_journal: bool = False) -> None:
        super().__init__(path, columns, {"msk.schema": SCHEMA, **metadata}, rows_per_group=ROWS_PER_GROUP,
                         rows=rows, replace_journal=replace_journal)
        self._controllers = list(metadata.get("msk.controllers") or [])

    def finish_table(self, table: Any) -> Any:
        return sorted_table(table, self._controllers)


def sorted_table(table: Any, controllers: list[str]) -> Any:
    """A sweep table (pyarrow) sorted as :func:`sort_rows` sorts, its schema and metadata kept."""
    import pandas as pd

    keys = pd.DataFrame({c: table.column(c).to_pandas() for c in ("draw", "controller", "gain")})
    order = sort_rows(keys.assign(_row=range(len(keys))), controllers)["_row"].to_numpy()
    return table.take(order)


@dataclass
class SweepTable:
    """A sweep file: its rows (pandas, sorted by draw, controller order, gain) and its metadata."""

    path: Path
    frame: Any
    metadata: dict[str, Any]

    @property
    def controllers(self) -> list[str]:
        """The controllers in the sweep's order (the metadata's), then any other found in the rows."""
        listed = list(self.metadata.get("msk.controllers") or [])
        return listed + sorted(set(self.frame["controller"]) - set(listed))

    @property
    def set_columns(self) -> list[str]:
        return [c for c in self.frame.columns if c.startswith("set.")]

    @property
    def plant_columns(self) -> list[str]:
        return [c for c in self.frame.columns if c.startswith("p.")]


def _decode(v: str) -> Any:
    try:
        return json.loads(v)
    except json.JSONDecodeError:
        return v


def is_sweep_file(path: str | Path) -> bool:
    """True for a Parquet file whose ``msk.schema`` is ``sweep/1``."""
    try:
        return read_metadata(path).get("msk.schema") == SCHEMA
    except DataFileError:
        return False


def sort_rows(frame: Any, controllers: list[str]) -> Any:
    """Rows in the order of a finished sweep: draw, controller (in the sweep's order), gain point."""
    order = {c: i for i, c in enumerate(controllers)}
    key = frame["controller"].map(lambda c: order.get(c, len(order)))
    out = frame.assign(_c=key).sort_values(["draw", "_c", "controller", "gain"], kind="stable")
    return out.drop(columns="_c").reset_index(drop=True)


def read_sweep(path: str | Path) -> SweepTable:
    """Read a sweep/1 file; :class:`DataFileError` naming the file if it is not one."""
    import pyarrow.parquet as pq

    p = Path(path)
    meta = read_metadata(p)
    schema = meta.get("msk.schema")
    if schema != SCHEMA:
        raise DataFileError(p, f"schema {schema!r}, not a sweep file ({SCHEMA}, written by msk sweep)")
    try:
        frame = pq.read_table(str(p)).to_pandas()
    except Exception as e:  # pyarrow.lib.ArrowInvalid and friends
        raise DataFileError(p, f"cannot read the sweep table ({e.__class__.__name__}: {e})") from e
    missing = [c for c, _ in KEY_COLUMNS + OUTCOME_COLUMNS if c not in frame.columns]
    if missing:
        raise DataFileError(p, f"a sweep/1 file without the columns {', '.join(missing)}")
    decoded = {k: _decode(v) for k, v in meta.items()}
    controllers = list(decoded.get("msk.controllers") or [])
    return SweepTable(p, sort_rows(frame, controllers), decoded)


__all__ = ["SCHEMA", "FIGURES", "TIMING_COLUMNS", "SweepTable", "SweepWriter", "is_sweep_file", "read_sweep",
           "sort_rows", "sorted_table", "sweep_columns"]
