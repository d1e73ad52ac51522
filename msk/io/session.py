"""The ``session/1`` file (msk collect -> msk fit-jacobian), docs/contracts.md "Session file".

One row per sample, float64 columns ``t``, ``q.<joint>`` (revolute) or ``q.<joint>.w/.x/.y/.z``
(spherical unit quaternion), ``theta.<muscle>`` [rad], ``force.<muscle>`` [N], optional
``current.<muscle>`` [A].  Key-value metadata: ``msk.schema = "session/1"``, ``msk.robot``,
``msk.rate_hz``, ``msk.force_setpoint``, ``msk.source`` (``sim``/``can``), ``msk.created``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from msk.core.errors import DataFileError
from msk.io.parquet import FLUSH_EVERY, ParquetLog, read_metadata
from msk.model.robot import Robot

SCHEMA = "session/1"
Array = NDArray[np.float64]


def q_columns(robot: Robot, prefix: str = "q") -> list[str]:
    """Configuration columns in ``alpha`` order semantics: revolute ``q.<joint>``, spherical ``.w .x .y .z``."""
    cols: list[str] = []
    for j in robot.skeleton.joints:
        if j.is_spherical:
            cols += [f"{prefix}.{j.name}.{c}" for c in ("w", "x", "y", "z")]
        else:
            cols.append(f"{prefix}.{j.name}")
    return cols


def alpha_to_columns(robot: Robot, alpha: Array) -> Array:
    """Pinocchio ``alpha`` (quaternions x, y, z, w) -> the column order of :func:`q_columns` (w, x, y, z).

    Works on (nq,) or (N, nq) arrays.
    """
    a = np.asarray(alpha, dtype=float)
    out = np.empty_like(a)
    k = 0
    for j in robot.skeleton.joints:
        if j.is_spherical:
            s = a[..., j.idx_q:j.idx_q + 4]
            out[..., k] = s[..., 3]
            out[..., k + 1:k + 4] = s[..., 0:3]
            k += 4
        else:
            out[..., k] = a[..., j.idx_q]
            k += 1
    return out


def columns_to_alpha(robot: Robot, cols: Array) -> Array:
    """Inverse of :func:`alpha_to_columns`: (..., nq) columns (w first) -> Pinocchio ``alpha``."""
    c = np.asarray(cols, dtype=float)
    out = np.empty_like(c)
    k = 0
    for j in robot.skeleton.joints:
        if j.is_spherical:
            out[..., j.idx_q + 3] = c[..., k]
            out[..., j.idx_q:j.idx_q + 3] = c[..., k + 1:k + 4]
            k += 4
        else:
            out[..., j.idx_q] = c[..., k]
            k += 1
    return out


def session_columns(robot: Robot, with_current: bool = True) -> list[str]:
    names = robot.muscle_names
    cols = ["t"] + q_columns(robot) + [f"theta.{m}" for m in names] + [f"force.{m}" for m in names]
    if with_current:
        cols += [f"current.{m}" for m in names]
    return cols


class SessionWriter(ParquetLog):
    """Writes a session/1 file row by row, crash-safe through the journal of :class:`ParquetLog`
    (``flush_every`` [s of robot time] between journal flushes)."""

    def __init__(self, path: str | Path, robot: Robot, rate_hz: float, force_setpoint: float, source: str,
                 extra_metadata: dict[str, Any] | None = None, with_current: bool = True,
                 rows_per_group: int = 500, flush_every: float = FLUSH_EVERY) -> None:
        meta: dict[str, Any] = {
            "msk.schema": SCHEMA,
            "msk.robot": robot.name,
            "msk.rate_hz": str(float(rate_hz)),
            "msk.force_setpoint": str(float(force_setpoint)),
            "msk.source": source,
            "msk.created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        }
        meta.update(extra_metadata or {})
        self.robot = robot
        super().__init__(path, session_columns(robot, with_current), meta, rows_per_group,
                         flush_every=flush_every)
        m = len(robot.muscles)
        self._row = np.empty(len(self.columns))
        self._nq = robot.skeleton.nq
        self._m = m
        self._with_current = with_current

    def _fill(self, out: Array, t: Any, alpha: Array, theta: Array, force: Array, current: Array | None) -> None:
        """The session/1 columns of one sample (``out`` (ncols,)) or of several (``out`` (n, ncols))."""
        nq, m = self._nq, self._m
        out[..., 0] = t
        out[..., 1:1 + nq] = alpha_to_columns(self.robot, alpha)
        out[..., 1 + nq:1 + nq + m] = theta
        out[..., 1 + nq + m:1 + nq + 2 * m] = force
        if self._with_current:
            out[..., 1 + nq + 2 * m:] = np.nan if current is None else current

    def write(self, t: float, alpha: Array, theta: Array, force: Array, current: Array | None = None) -> None:
        """Append one sample: time [s], configuration ``alpha`` (Pinocchio order), spindle angles [rad],
        forces [N], currents [A]."""
        self._fill(self._row, t, alpha, theta, force, current)
        self.append(self._row)

    def write_rows(self, t: Array, alpha: Array, theta: Array, force: Array, current: Array | None = None) -> None:
        """Append several samples at once, oldest first: the same rows, values and journal flushes as as many
        calls of :meth:`write` (time (n,) [s], alpha (n, nq), theta and force (n, m), currents (n, m))."""
        rows = np.empty((len(t), len(self._row)))
        self._fill(rows, t, alpha, theta, force, current)
        for row in rows:
            self.append(row)


@dataclass
class Session:
    """A loaded session/1 file: arrays in robot.toml muscle order and Pinocchio ``alpha`` order."""

    path: Path
    robot_name: str
    metadata: dict[str, str]
    t: Array
    alpha: Array          # (N, nq), Pinocchio order
    theta: Array          # (N, m) [rad]
    force: Array          # (N, m) [N]
    current: Array | None = None
    extra: dict[str, Array] = field(default_factory=dict)

    @property
    def rate_hz(self) -> float:
        return float(self.metadata.get("msk.rate_hz", "nan"))

    @property
    def force_setpoint(self) -> float:
        return float(self.metadata.get("msk.force_setpoint", "nan"))

    def __len__(self) -> int:
        return int(self.t.shape[0])


#: How far a recorded joint quaternion's norm may be from 1 (msk writes unit quaternions).
QUATERNION_NORM_TOL = 1e-2


def check_time(path: Path, t: Array) -> None:
    """A log's ``t`` column increases strictly (no duplicated, reversed or constant time)."""
    if t.size >= 2:
        dt = np.diff(t)
        bad = np.flatnonzero(dt <= 0)
        if bad.size:
            i = int(bad[0]) + 1
            what = "repeats" if dt[bad[0]] == 0 else "goes backwards"
            raise DataFileError(path, f"column t {what} at row {i} (t = {t[i]:g} s after {t[i - 1]:g} s; "
                                      f"{bad.size} such rows): duplicated, reordered or constant time")


def check_quaternions(path: Path, robot: Robot, qcols: Array, prefix: str) -> None:
    """Every spherical joint's ``PREFIX.<joint>.w/x/y/z`` row is a unit quaternion."""
    k = 0
    for j in robot.skeleton.joints:
        if j.is_spherical:
            norm = np.linalg.norm(qcols[:, k:k + 4], axis=1)
            bad = np.flatnonzero(np.abs(norm - 1.0) > QUATERNION_NORM_TOL)
            if bad.size:
                i = int(bad[0])
                raise DataFileError(path, f"columns {prefix}.{j.name}.w/x/y/z are not a unit quaternion at row "
                                          f"{i} (norm {norm[i]:.4g}; {bad.size} rows)")
            k += 4
        else:
            k += 1


def _meta_number(path: Path, md: dict[str, str], key: str, lo_open: bool) -> float:
    try:
        v = float(md[key])
    except ValueError:
        raise DataFileError(path, f"metadata {key} = {md[key]!r} is not a number") from None
    if not np.isfinite(v) or (v <= 0 if lo_open else v < 0):
        raise DataFileError(path, f"metadata {key} = {md[key]!r} must be a finite number "
                                  f"{'> 0' if lo_open else '>= 0'}")
    return v


def read_session(path: str | Path, robot: Robot) -> Session:
    """Read and validate a session/1 file for ``robot``.

    Raises DataFileError naming the file and the problem: not Parquet, another schema, another robot,
    missing columns, non-finite values.
    """
    import pyarrow.parquet as pq

    p = Path(path)
    md = read_metadata(p)
    schema = md.get("msk.schema")
    if schema is None:
        raise DataFileError(p, "not an msk session file (no msk.schema metadata)")
    if schema != SCHEMA:
        raise DataFileError(p, f"schema {schema!r} is not a session file (expected {SCHEMA!r})")
    if md.get("msk.robot") != robot.name:
        raise DataFileError(p, f"session of robot {md.get('msk.robot')!r}, not of {robot.name!r}")
    try:
        table = pq.read_table(str(p))
    except Exception as e:
        raise DataFileError(p, f"cannot read the table: {e}") from e
    names = set(table.column_names)
    need = session_columns(robot, with_current=False)
    missing = [c for c in need if c not in names]
    if missing:
        raise DataFileError(p, f"missing column(s) {', '.join(missing[:6])}{' ...' if len(missing) > 6 else ''}")

    def arr(cols: list[str]) -> Array:
        return np.column_stack([table.column(c).to_numpy(zero_copy_only=False).astype(float) for c in cols]) \
            if cols else np.empty((table.num_rows, 0))

    t = table.column("t").to_numpy(zero_copy_only=False).astype(float)
    qcols = arr(q_columns(robot))
    mn = robot.muscle_names
    theta = arr([f"theta.{m}" for m in mn])
    force = arr([f"force.{m}" for m in mn])
    for name, a in (("t", t), ("q", qcols), ("theta", theta), ("force", force)):
        bad = ~np.isfinite(a)
        if bad.any():
            row = int(np.argwhere(bad)[0][0])
            raise DataFileError(p, f"non-finite values in the {name} columns ({int(bad.sum())} values, first "
                                   f"at row {row})")
    check_time(p, t)
    check_quaternions(p, robot, qcols, "q")
    for key, lo_open in (("msk.rate_hz", True), ("msk.force_setpoint", False), ("msk.force_band", True)):
        if key in md:
            _meta_number(p, md, key, lo_open)
    cur_cols = [f"current.{m}" for m in mn]
    current = arr(cur_cols) if all(c in names for c in cur_cols) else None
    return Session(p, robot.name, md, t, columns_to_alpha(robot, qcols), theta, force, current)
