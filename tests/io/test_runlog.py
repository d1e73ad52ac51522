"""The run/1 writer: every RunRow field lands in the columns of its name (run_columns), rows as dataclasses or
mappings, a wrong or missing field refused by name; the reader's checks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pyarrow.parquet as pq
import pytest

from msk.core.errors import DataFileError
from msk.io.runlog import RunRow, RunWriter, read_run_log, run_columns, run_row_columns


def _row(robot, k: int) -> RunRow:
    sk, m, nv = robot.skeleton, len(robot.muscles), robot.skeleton.nv
    rng = np.random.default_rng(k)
    alpha = sk.normalize(rng.normal(size=sk.nq))
    return RunRow(t=0.005 * k, rep=float(k // 2), alpha=alpha, alpha_ref=sk.neutral(), v=rng.normal(size=nv),
                  v_ref=np.full(nv, 0.5), dq=np.arange(nv) + k, force=np.full(m, 2.0 + k),
                  force_ref=np.full(m, 3.0), force_load=np.full(m, np.nan), theta=np.arange(m) * 0.1,
                  voltage=np.full(m, -1.0), qp_fallback=float(k == 1), step_latency=1e-4, overrun=0.0)


@pytest.mark.parametrize("name", ["sphere5", "anthrob"])
def test_rows_land_in_the_columns_of_their_names(request, tmp_path, name):
    robot = request.getfixturevalue(name)
    log = tmp_path / "run.parquet"
    rows = [_row(robot, k) for k in range(3)]
    with RunWriter(log, robot, "dsc", "sim", 5e-3, 1e-3, "short", {"msk.kinematics": "geometric"}) as w:
        w.write(rows[0])
        w.write(dataclasses.asdict(rows[1]))  # a mapping of the field names
        w.write(rows[2])
    run = read_run_log(log)
    f = run.frame
    assert list(f.columns) == run_columns(robot)
    assert run.metadata["msk.schema"] == "run/1" and run.controller == "dsc" and run.robot == robot.name
    assert run.metadata["msk.kinematics"] == "geometric" and run.muscles == robot.muscle_names
    mn = robot.muscle_names
    for k, r in enumerate(rows):
        assert f["t"][k] == r.t and f["rep"][k] == r.rep
        for j in robot.skeleton.joints:  # q columns: w, x, y, z from Pinocchio's x, y, z, w
            a = r.alpha[j.idx_q:j.idx_q + j.nq]
            if j.is_spherical:
                got = [f[f"q.{j.name}.{c}"][k] for c in "wxyz"]
                np.testing.assert_array_equal(got, [a[3], a[0], a[1], a[2]])
            else:
                assert f[f"q.{j.name}"][k] == a[0]
        np.testing.assert_array_equal(f[[f"dq.{i}" for i in range(robot.skeleton.nv)]].iloc[k], r.dq)
        np.testing.assert_array_equal(f[[f"force.{m}" for m in mn]].iloc[k], r.force)
        np.testing.assert_array_equal(f[[f"theta.{m}" for m in mn]].iloc[k], r.theta)
        assert np.isnan(f[f"force_load.{mn[0]}"][k]) and f["qp_fallback"][k] == float(k == 1)
    # every column is filled by exactly one field
    cols = [c for cs in run_row_columns(robot).values() for c in cs]
    assert sorted(cols) == sorted(run_columns(robot))


def test_a_wrong_or_missing_field_is_named(sphere5, tmp_path):
    with RunWriter(tmp_path / "run.parquet", sphere5, "dsc", "sim", 5e-3, 1e-3) as w:
        bad = dataclasses.replace(_row(sphere5, 0), force=np.zeros(4))
        with pytest.raises(ValueError, match="'force' has 4 values.*need 5"):
            w.write(bad)
        d = dataclasses.asdict(_row(sphere5, 0))
        del d["voltage"]
        with pytest.raises(ValueError, match="missing 'voltage'"):
            w.write(d)
        assert w.rows == 0


def test_the_reader_refuses_a_session(sphere5, tmp_path):
    from msk.io.session import SessionWriter

    p = tmp_path / "s.parquet"
    with SessionWriter(p, sphere5, 50.0, 2.0, "sim") as w:
        w.write(0.0, sphere5.skeleton.neutral(), np.zeros(5), np.zeros(5), np.zeros(5))
    with pytest.raises(DataFileError, match="sampling session"):
        read_run_log(p)
    assert pq.read_metadata(p).num_rows == 1


def test_the_events_metadata_is_read_and_checked(sphere5, tmp_path):
    import json

    ev = [{"kind": "rupture", "muscle": sphere5.muscle_names[0], "t": 1.0, "t_detected": 1.01,
           "action": "degraded"}]
    good = tmp_path / "good.parquet"
    with RunWriter(good, sphere5, "dsc", "sim", 5e-3, 1e-3, "", {"msk.events": json.dumps(ev)}) as w:
        w.write(_row(sphere5, 0))
        w.write(_row(sphere5, 1))
    assert read_run_log(good).events == ev
    none = tmp_path / "none.parquet"
    with RunWriter(none, sphere5, "dsc", "sim", 5e-3, 1e-3) as w:
        w.write(_row(sphere5, 0))
    assert read_run_log(none).events == []
    bad = tmp_path / "bad.parquet"
    with RunWriter(bad, sphere5, "dsc", "sim", 5e-3, 1e-3, "", {"msk.events": json.dumps([{"kind": "slip"}])}) as w:
        w.write(_row(sphere5, 0))
    with pytest.raises(DataFileError, match="msk.events must be a JSON list"):
        read_run_log(bad)
