"""The ``run/1`` log (msk run -> msk report), docs/contracts.md "Run log".

One row per high-level control period.  Columns (all float64):

* ``t`` [s] robot time, ``rep`` repetition index of the trajectory (from 0);
* ``q.*`` / ``q_ref.*`` configuration as in sessions (revolute ``q.<joint>``, spherical ``q.<joint>.w/.x/.y/.z``);
* ``v.<joint>`` / ``v.<joint>.x/.y/.z`` and ``v_ref...`` joint velocities [rad/s] (moving frame);
* ``dq.<k>``, k = 0..nv-1: the components of Eq. 5.23 (Eq. 5.19 taken literally for spherical joints);
* ``force.<muscle>`` measured [N], ``force_ref.<muscle>`` commanded [N], ``theta.<muscle>`` [rad],
  ``voltage.<muscle>`` [V] (mean ECU output over the period);
* extensions: ``force_load.<muscle>`` the force at the load end [N] (simulator only), ``qp_fallback``
  (1 where the force distribution fell back to bounded least squares), ``step_latency`` [s] of the
  high-level step, ``overrun`` (1 where the step took longer than the period).

Metadata: ``msk.schema = "run/1"``, ``msk.robot``, ``msk.controller``, ``msk.target``, ``msk.plant`` (JSON of
the plant options), ``msk.joints`` (JSON list of {name, kind, nv}), ``msk.muscles`` (JSON list of names),
``msk.host_period``, ``msk.ecu_period``, ``msk.trajectory``, ``msk.created``; at the end ``msk.timing``
(JSON: step latency p50/p99/max, overruns, wall_time, real_time_factor), ``msk.exit_reason``, ``msk.fault``,
``msk.events`` (JSON list of the tendon events, ``{kind, muscle, t, t_detected, action}``,
msk.backend.events).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, fields
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from msk.core.errors import DataFileError
from msk.io.parquet import ParquetLog, read_metadata
from msk.io.session import alpha_to_columns, q_columns
from msk.model.robot import Robot

SCHEMA = "run/1"


def v_columns(robot: Robot, prefix: str = "v") -> list[str]:
    """Velocity columns in ``v`` order: revolute ``v.<joint>``, spherical ``v.<joint>.x/.y/.z``."""
    cols: list[str] = []
    for j in robot.skeleton.joints:
        if j.is_spherical:
            cols += [f"{prefix}.{j.name}.{c}" for c in ("x", "y", "z")]
        else:
            cols.append(f"{prefix}.{j.name}")
    return cols


def run_columns(robot: Robot) -> list[str]:
    mn = robot.muscle_names
    nv = robot.skeleton.nv
    return (["t", "rep"] + q_columns(robot, "q") + q_columns(robot, "q_ref") + v_columns(robot, "v")
            + v_columns(robot, "v_ref") + [f"dq.{k}" for k in range(nv)]
            + [f"force.{m}" for m in mn] + [f"force_ref.{m}" for m in mn] + [f"force_load.{m}" for m in mn]
            + [f"theta.{m}" for m in mn] + [f"voltage.{m}" for m in mn]
            + ["qp_fallback", "step_latency", "overrun"])


def joints_metadata(robot: Robot) -> list[dict[str, Any]]:
    return [{"name": j.name, "kind": j.kind, "nv": j.nv} for j in robot.skeleton.joints]


@dataclass
class RunRow:
    """One row of a run/1 log (one high-level period): the state at the period's start, the reference and
    the command.  ``alpha``/``alpha_ref`` in Pinocchio order (the writer turns them into the ``q.*``
    columns), velocities (nv) [rad/s], ``dq`` (nv) the Eq. 5.23 components [rad], per muscle ``force``,
    ``force_ref``, ``force_load`` [N], ``theta`` [rad], ``voltage`` [V]; ``qp_fallback`` and ``overrun``
    0/1, ``step_latency`` [s]."""

    t: float
    rep: float
    alpha: NDArray[np.float64]
    alpha_ref: NDArray[np.float64]
    v: NDArray[np.float64]
    v_ref: NDArray[np.float64]
    dq: NDArray[np.float64]
    force: NDArray[np.float64]
    force_ref: NDArray[np.float64]
    force_load: NDArray[np.float64]
    theta: NDArray[np.float64]
    voltage: NDArray[np.float64]
    qp_fallback: float
    step_latency: float
    overrun: float


def run_row_columns(robot: Robot) -> dict[str, list[str]]:
    """The run/1 columns each :class:`RunRow` field fills, by field name."""
    mn = robot.muscle_names
    return {"t": ["t"], "rep": ["rep"], "alpha": q_columns(robot, "q"), "alpha_ref": q_columns(robot, "q_ref"),
            "v": v_columns(robot, "v"), "v_ref": v_columns(robot, "v_ref"),
            "dq": [f"dq.{k}" for k in range(robot.skeleton.nv)],
            "force": [f"force.{m}" for m in mn], "force_ref": [f"force_ref.{m}" for m in mn],
            "force_load": [f"force_load.{m}" for m in mn], "theta": [f"theta.{m}" for m in mn],
            "voltage": [f"voltage.{m}" for m in mn], "qp_fallback": ["qp_fallback"],
            "step_latency": ["step_latency"], "overrun": ["overrun"]}


_ROW_FIELDS = tuple(f.name for f in fields(RunRow))
_ALPHA_FIELDS = ("alpha", "alpha_ref")


class RunWriter(ParquetLog):
    """Writes a run/1 log row by row, in row groups (interrupt-safe, see :class:`ParquetLog`).  A row is a
    :class:`RunRow` (or a mapping of its field names); each field lands in the columns of its name
    (:func:`run_row_columns`), checked against :func:`run_columns` when the writer is made."""

    def __init__(self, path: str | Path, robot: Robot, controller: str, target: str, host_period: float,
                 ecu_period: float, trajectory: str = "", extra_metadata: dict[str, Any] | None = None,
                 rows_per_group: int = 1000) -> None:
        meta: dict[str, Any] = {
            "msk.schema": SCHEMA, "msk.robot": robot.name, "msk.controller": controller, "msk.target": target,
            "msk.joints": joints_metadata(robot), "msk.muscles": robot.muscle_names,
            "msk.host_period": str(host_period), "msk.ecu_period": str(ecu_period), "msk.trajectory": trajectory,
            "msk.created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        }
        meta.update(extra_metadata or {})
        self.robot = robot
        cols = run_columns(robot)
        super().__init__(path, cols, meta, rows_per_group)
        index = {c: i for i, c in enumerate(cols)}
        by_field = run_row_columns(robot)
        named = [c for f in _ROW_FIELDS for c in by_field[f]]
        if sorted(named) != sorted(cols):
            raise ValueError(f"RunRow fields fill {sorted(set(named) ^ set(cols))} not as run_columns")
        self._where: list[tuple[str, slice, int]] = []
        for f in _ROW_FIELDS:
            ix = [index[c] for c in by_field[f]]
            start = ix[0] if ix else 0
            if ix != list(range(start, start + len(ix))):
                raise ValueError(f"the columns of RunRow.{f} are not adjacent in run_columns")
            self._where.append((f, slice(start, start + len(ix)), len(ix)))
        self._row = np.empty(len(cols))

    def write(self, row: RunRow | Mapping[str, Any]) -> None:
        """Append one row; ValueError naming the field that is missing or of the wrong length."""
        get = row.__getitem__ if isinstance(row, Mapping) else row.__getattribute__
        r = self._row
        for name, sl, n in self._where:
            try:
                val = get(name)
            except (KeyError, AttributeError):
                raise ValueError(f"run log row: missing {name!r}") from None
            if name in _ALPHA_FIELDS:
                val = alpha_to_columns(self.robot, val)
            val = np.asarray(val, dtype=float)
            if val.size != n:
                raise ValueError(f"run log row: {name!r} has {val.size} values, the columns "
                                 f"{', '.join(run_row_columns(self.robot)[name][:3])}... need {n}")
            r[sl] = val.reshape(n)
        self.append(r)


@dataclass
class RunLog:
    """A loaded run/1 log: the table as a pandas DataFrame and the decoded metadata."""

    path: Path
    frame: Any                 # pandas.DataFrame
    metadata: dict[str, str]

    def meta_json(self, key: str, default: Any = None) -> Any:
        v = self.metadata.get(key)
        if v is None:
            return default
        try:
            return json.loads(v)
        except json.JSONDecodeError:
            return v

    @property
    def robot(self) -> str:
        return self.metadata.get("msk.robot", "")

    @property
    def controller(self) -> str:
        return self.metadata.get("msk.controller", "")

    @property
    def joints(self) -> list[dict[str, Any]]:
        return list(self.meta_json("msk.joints", []))

    @property
    def muscles(self) -> list[str]:
        return list(self.meta_json("msk.muscles", []))

    @property
    def events(self) -> list[dict[str, Any]]:
        """The run's tendon events (``msk.events``: ``{kind, muscle, t, t_detected, action}``, run time [s]);
        empty for a log written before events existed or still running."""
        return list(self.meta_json("msk.events", None) or [])


def read_run_log(path: str | Path) -> RunLog:
    """Read a run/1 log; DataFileError naming the file and what it is if it is not one."""
    import pyarrow.parquet as pq

    p = Path(path)
    if p.is_dir():
        raise DataFileError(p, "is a directory, not a run log")
    md = read_metadata(p)
    schema = md.get("msk.schema")
    if schema is None:
        raise DataFileError(p, "a Parquet file without msk metadata, not a run log")
    if schema.startswith("session/"):
        raise DataFileError(p, f"a sampling session ({schema}), not a run log (run/1); "
                               "give it to msk fit-jacobian instead")
    if schema != SCHEMA:
        raise DataFileError(p, f"unknown schema {schema!r}; this msk reads run logs of schema {SCHEMA!r}")
    try:
        frame = pq.read_table(str(p)).to_pandas()
    except Exception as e:
        raise DataFileError(p, f"cannot read the table: {e}") from e
    for c in ("t", "rep"):
        if c not in frame.columns:
            raise DataFileError(p, f"missing column {c!r}")
    _check(p, frame, md)
    return RunLog(p, frame, md)


def _check(p: Path, frame: Any, md: dict[str, str]) -> None:
    """A run log's rows and metadata are sane: rows exist, time increases strictly, ``rep`` holds
    repetition indices >= 0, spherical ``q``/``q_ref`` are unit quaternions, and the metadata msk reads
    (``msk.muscles``, ``msk.joints``, ``msk.host_period``, ``msk.injections``) decodes to what it should."""
    import numpy as np

    from msk.io.session import QUATERNION_NORM_TOL, check_time

    if len(frame) == 0:
        raise DataFileError(p, "the run log holds no rows (the run stopped before its first period)")
    t = frame["t"].to_numpy(dtype=float)
    finite_t = t[np.isfinite(t)]
    check_time(p, finite_t)
    rep = frame["rep"].to_numpy(dtype=float)
    rep = rep[np.isfinite(rep)]
    if rep.size and (rep.min() < 0 or np.any(rep != np.round(rep))):
        raise DataFileError(p, f"column rep must hold repetition indices 0, 1, ..., got {rep.min():g}")

    def meta(key: str) -> Any:
        raw = md.get(key)
        if raw is None:
            return None
        try:
            return json.loads(raw)
        except json.JSONDecodeError:
            raise DataFileError(p, f"metadata {key} is not valid JSON: {raw[:40]!r}") from None

    muscles = meta("msk.muscles")
    if muscles is not None and (not isinstance(muscles, list) or not all(isinstance(m, str) for m in muscles)):
        raise DataFileError(p, "metadata msk.muscles must be a JSON list of muscle names, got "
                               f"{md['msk.muscles'][:40]!r}")
    joints = meta("msk.joints")
    if joints is not None:
        ok = isinstance(joints, list) and bool(joints) and all(
            isinstance(j, dict) and isinstance(j.get("name"), str) and j.get("kind") in ("revolute", "prismatic",
                                                                                        "spherical")
            and isinstance(j.get("nv"), int) and not isinstance(j.get("nv"), bool) and j["nv"] in (1, 3)
            for j in joints)
        if not ok:
            raise DataFileError(p, "metadata msk.joints must be a non-empty JSON list of {name, kind, nv}, got "
                                   f"{md['msk.joints'][:60]!r}")
        for j in joints:
            if j["kind"] == "spherical":
                cols = [f"{pre}.{j['name']}.{c}" for pre in ("q", "q_ref") for c in "wxyz"]
                if all(c in frame.columns for c in cols):
                    for pre in ("q", "q_ref"):
                        q = frame[[f"{pre}.{j['name']}.{c}" for c in "wxyz"]].to_numpy(dtype=float)
                        q = q[np.all(np.isfinite(q), axis=1)]
                        norm = np.linalg.norm(q, axis=1)
                        bad = np.flatnonzero(np.abs(norm - 1.0) > QUATERNION_NORM_TOL)
                        if bad.size:
                            raise DataFileError(p, f"columns {pre}.{j['name']}.w/x/y/z are not a unit quaternion "
                                                   f"({bad.size} rows, norm {norm[bad[0]]:.4g})")
    if "msk.host_period" in md:
        try:
            hp = float(md["msk.host_period"])
        except ValueError:
            hp = float("nan")
        if not (np.isfinite(hp) and hp > 0):
            raise DataFileError(p, f"metadata msk.host_period = {md['msk.host_period']!r} must be a positive "
                                   "number of seconds")
    inj = meta("msk.injections")
    if inj is not None and not isinstance(inj, list):
        raise DataFileError(p, "metadata msk.injections must be a JSON list")
    events = meta("msk.events")
    # the record of msk.backend.events.Event (a layer above: checked here by its fields)
    if events is not None and not (isinstance(events, list) and all(
            isinstance(e, dict) and {"kind", "muscle", "t", "t_detected", "action"} <= set(e) for e in events)):
        raise DataFileError(p, "metadata msk.events must be a JSON list of {kind, muscle, t, t_detected, action}, "
                               f"got {md['msk.events'][:60]!r}")
