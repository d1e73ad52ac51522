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
(JSON: step latency p50/p99/max, overruns, wall_time, real_time_factor), ``msk.exit_reason``, ``msk.fault``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from msk.core.errors import DataFileError
from msk.io.parquet import read_metadata
from msk.io.session import q_columns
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
    return RunLog(p, frame, md)
