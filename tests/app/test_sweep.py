"""msk sweep's library side (msk/app/sweep.py): the same table for 1 and 2 Dask workers, faulted runs kept as
rows, --resume skips the rows already written, every server of the local cluster on 127.0.0.1.

The runs are sphere5 with the geometric Jacobian along tests/data/sphere5_tiny.toml (0.4 s, twice); a
--max-error of 5 mrad lets DSC complete (its ||dq|| stays under 0.5 mrad there) and faults CFC (about 15 mrad).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pandas as pd
import pytest

from msk.app.run import RunConfig
from msk.app.sweep import (
    SweepConfig,
    Task,
    draw_seed,
    flatten_drawn,
    gain_points,
    listen_addresses,
    parse_sets,
    plan_sweep,
    run_sweep,
    run_task,
)
from msk.core.errors import InputError
from msk.io.sweep import TIMING_COLUMNS, SweepWriter, read_sweep

TINY = str(Path(__file__).resolve().parents[1] / "data" / "sphere5_tiny.toml")


def _cfg(out: Path, workers: int, draws: int = 2, **kw) -> SweepConfig:  # type: ignore[no-untyped-def]
    run = RunConfig(robot="sphere5", jacobian="geometric", trajectory=TINY, max_error=0.005)
    return SweepConfig(run=run, controllers=["dsc", "cfc"], draws=draws, output=str(out), workers=workers, **kw)


def _table(path: Path) -> pd.DataFrame:
    return read_sweep(path).frame.drop(columns=list(TIMING_COLUMNS))


@pytest.fixture(scope="module")
def one_worker(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object, list[dict]]:
    out = tmp_path_factory.mktemp("sweep1") / "sweep.parquet"
    rows: list[dict] = []
    result = run_sweep(_cfg(out, 1), on_row=lambda r, done, total: rows.append(r))
    return out, result, rows


def test_faulted_runs_are_rows_with_their_fault_kind(one_worker) -> None:  # type: ignore[no-untyped-def]
    out, result, rows = one_worker
    f = read_sweep(out).frame
    assert list(f["draw"]) == [0, 0, 1, 1] and list(f["controller"]) == ["dsc", "cfc", "dsc", "cfc"]
    dsc, cfc = f[f["controller"] == "dsc"], f[f["controller"] == "cfc"]
    assert set(dsc["exit_reason"]) == {"completed"} and set(dsc["fault_kind"]) == {""}
    assert set(cfc["exit_reason"]) == {"fault"} and set(cfc["fault_kind"]) == {"bound-exceeded"}
    assert all("tracking error" in m for m in cfc["message"])
    assert (dsc["reps"] == 2).all() and dsc["rep1.dq_mean"].notna().all()
    assert (f["warnings"] >= 0).all()
    # the mean over the repetitions is the mean of the per-repetition columns
    pd.testing.assert_series_equal(dsc["dq_mean"], (dsc["rep0.dq_mean"] + dsc["rep1.dq_mean"]) / 2,
                                   check_names=False)
    assert (cfc["duration"] < 0.8).all()  # ended by the guard
    assert result.rows == 4 and result.failed == 2 and len(rows) == 4
    by = {e["controller"]: e for e in result.summary}
    assert by["cfc"]["failed"] == 2 and by["dsc"]["failed"] == 0
    assert by["dsc"]["dq_mean"]["median"] == pytest.approx(float(dsc["dq_mean"].median()))
    assert by["cfc"]["dq_mean"]["median"] is None  # no completed cfc run
    doc = result.to_dict()
    assert doc["engine"] == "dask" and doc["workers"] == 1 and doc["draws"] == 2
    assert [c["controller"] for c in doc["controllers"]] == ["dsc", "cfc"]


def test_two_workers_give_the_same_table_and_bind_127_0_0_1_only(one_worker, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    import psutil

    out1 = one_worker[0]
    out2 = tmp_path / "sweep.parquet"
    seen: dict[str, object] = {}

    def on_cluster(client) -> None:  # type: ignore[no-untyped-def]
        seen["addresses"] = listen_addresses(client)
        info = client.scheduler_info()["workers"]
        seen["n"] = len(info)
        pids = list(client.run(lambda: __import__("os").getpid()).values())
        seen["sockets"] = [c for pid in pids for c in psutil.Process(pid).net_connections(kind="inet")
                           if c.status == psutil.CONN_LISTEN]
        seen["sockets"] += [c for c in psutil.Process().net_connections(kind="inet") if c.status == psutil.CONN_LISTEN]

    result = run_sweep(_cfg(out2, 2), on_cluster=on_cluster)
    assert result.workers == 2 and seen["n"] == 2
    addrs = seen["addresses"]
    assert len(addrs) == 1 + 2 + 2  # scheduler, 2 workers, 2 nannies
    assert all(a.startswith("tcp://127.0.0.1:") for a in addrs), addrs
    assert seen["sockets"] and all(c.laddr.ip == "127.0.0.1" for c in seen["sockets"]), seen["sockets"]
    pd.testing.assert_frame_equal(_table(out1), _table(out2))


def test_resume_runs_only_the_missing_rows_on_a_given_scheduler(one_worker, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out1 = one_worker[0]
    full = read_sweep(out1)
    out = tmp_path / "sweep.parquet"
    cfg = _cfg(out, 1)
    plan = plan_sweep(cfg)
    kept = full.frame.iloc[:3]  # as if interrupted before the last run
    with SweepWriter(out, plan.columns, plan.metadata) as w:
        for r in kept.to_dict("records"):
            w.append(r)
    rows: list[dict] = []
    # the missing run on a scheduler of our own (--address): the sweep joins it instead of starting one
    from msk.app.sweep import start_cluster

    cluster, client = start_cluster(1)
    try:
        address = client.scheduler.address
        result = run_sweep(dataclasses.replace(cfg, resume=True, address=address),
                           on_row=lambda r, d, t: rows.append(r))
        assert len(client.scheduler_info()["workers"]) == 1  # our cluster is still up: the sweep only joined it
    finally:
        client.close()
        cluster.close()
    assert result.scheduler == address and result.workers == 1
    assert [(r["draw"], r["controller"]) for r in rows] == [(1, "cfc")]
    assert result.skipped == 3 and result.rows == 4
    pd.testing.assert_frame_equal(_table(out), _table(out1))
    # nothing left to run: no cluster, the same table
    again = run_sweep(dataclasses.replace(cfg, resume=True))
    assert again.skipped == 4 and again.scheduler == ""
    pd.testing.assert_frame_equal(_table(out), _table(out1))


def test_resume_refuses_a_file_of_another_sweep(one_worker, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    import shutil

    out = tmp_path / "sweep.parquet"
    shutil.copy(one_worker[0], out)
    cfg = _cfg(out, 1, seed=7, resume=True)
    with pytest.raises(InputError, match="seed"):
        run_sweep(cfg)
    assert out.is_file()  # left as it was


def test_an_exception_in_a_task_is_an_error_row(tmp_path: Path) -> None:
    run = RunConfig(robot="sphere5", jacobian="geometric", trajectory=str(tmp_path / "missing.toml"))
    row = run_task(Task(0, "dsc", 0, (), 1), run, None, 2, None)
    assert row["exit_reason"] == "error" and row["fault_kind"] and "missing.toml" in row["message"]
    assert row["draw"] == 0 and row["controller"] == "dsc" and row["wall_time"] >= 0 and row["warnings"] == 0


def test_gain_points_and_seeds() -> None:
    sets = parse_sets(["dsc.mu1=0.01,0.02", "Kd=[1,2,3],5"])
    assert sets == [("dsc.mu1", ["0.01", "0.02"]), ("Kd", ["[1,2,3]", "5"])]
    pts = gain_points(sets)
    assert pts[0] == (("dsc.mu1", "0.01"), ("Kd", "[1,2,3]")) and len(pts) == 4
    assert gain_points([]) == [()]
    assert draw_seed(0, 1) == draw_seed(0, 1) != draw_seed(0, 2) != draw_seed(1, 2)
    for bad in (["dsc.nope=1"], ["dsc.mu1"], ["dsc.mu1=1,,2"], ["dsc.mu1=1", "dsc.mu1=2"]):
        with pytest.raises(InputError):
            parse_sets(bad)


def test_flatten_drawn_names_section_key_item_axis() -> None:
    drawn = {"file": "x", "seed": 3, "links": {"link": {"mass_scale": 1.1, "com_offset": [0.0, 0.1, 0.2]}},
             "muscles": {"m1": {"stiffness_scale": 0.9}}, "joint_friction_scale": 1.2}
    assert flatten_drawn(drawn) == {"p.skeleton.mass_scale.link": 1.1, "p.skeleton.com_offset.link.x": 0.0,
                                    "p.skeleton.com_offset.link.y": 0.1, "p.skeleton.com_offset.link.z": 0.2,
                                    "p.muscles.stiffness_scale.m1": 0.9, "p.friction.joint_scale": 1.2}


@pytest.mark.parametrize("kw, what", [({"draws": 0}, "--draws"), ({"workers": 0}, "--workers"),
                                      ({"address": "localhost:8786"}, "--address")])
def test_plan_refuses_bad_input(kw, what, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    cfg = _cfg(tmp_path / "s.parquet", 1)
    cfg = dataclasses.replace(cfg, **kw)
    with pytest.raises(InputError, match=what):
        plan_sweep(cfg)


@pytest.mark.slow
def test_ctrl_c_keeps_the_finished_rows_and_resume_completes(tmp_path: Path) -> None:
    """SIGINT to msk sweep (what Ctrl-C sends the terminal's foreground process): exit 130, the file holds
    the runs finished before, --resume runs the others."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "sweep.parquet"
    args = [sys.executable, "-c", "from msk.cli import app; app()", "sweep", "-r", "sphere5", "-c", "dsc",
            "--draws", "8", "--workers", "1", "--jacobian", "geometric", "--trajectory", TINY, "-o", str(out)]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    from msk.io.parquet import journal_path, journal_rows

    while time.monotonic() < deadline and proc.poll() is None:
        if journal_rows(journal_path(out)) >= 1:  # the first row is in the journal
            break
        time.sleep(0.1)
    assert proc.poll() is None, proc.communicate()
    os.kill(proc.pid, signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    part = read_sweep(out)
    assert 1 <= len(part.frame) < 8 and part.metadata["msk.complete"] is False
    proc = subprocess.run(args + ["--resume", "--json"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    import json

    doc = json.loads(proc.stdout)
    assert doc["resumed"] == len(part.frame) and doc["rows"] == 8
    full = read_sweep(out).frame
    assert list(full["draw"]) == list(range(8)) and full.iloc[:0].columns.equals(part.frame.columns)


def test_plant_draws_per_draw_shared_by_the_controllers(tmp_path: Path) -> None:
    """--plant: each draw's plant is drawn from draw_seed(seed, draw) (its p.* columns), the same for every
    controller of the draw, another for the next draw."""
    from msk.app.sweep import _plant_supported

    if not _plant_supported():
        pytest.skip("this msk run has no --plant (plant-deviation files) yet")
    from msk.model.robot import load_robot
    from msk.sim.deviation import plant_from_spec

    plants = str(Path(TINY).with_name("sphere5_plants.toml"))
    cfg = dataclasses.replace(_cfg(tmp_path / "p.parquet", 1), plant=plants, controllers=["dsc", "cfc"])
    cfg.run.max_error = 1.0
    run_sweep(cfg)
    f = read_sweep(tmp_path / "p.parquet").frame
    p = [c for c in f.columns if c.startswith("p.")]
    assert "p.skeleton.mass_scale.ball" in p and "p.friction.joint_scale" in p
    assert any(c.startswith("p.muscles.origin_offset.m1.") for c in p)
    assert set(f["exit_reason"]) == {"completed"}
    d0, d1 = f[f["draw"] == 0], f[f["draw"] == 1]
    assert (d0[p].iloc[0] == d0[p].iloc[1]).all()  # dsc and cfc of a draw: one plant
    assert (d0[p].iloc[0] != d1[p].iloc[0]).any()   # the next draw: another
    # the columns are the plant file's draw with the draw's seed
    from msk.app.sweep import _seeded_plant

    drawn = plant_from_spec(load_robot("sphere5"), _seeded_plant(plants, draw_seed(0, 1), tmp_path))[2]
    expect = flatten_drawn(drawn)
    assert {k: d1[k].iloc[0] for k in p} == pytest.approx(expect)
    assert (d0["dq_mean"].iloc[0] != d1["dq_mean"].iloc[0])  # another plant, another error


@pytest.mark.slow
def test_a_16_run_sweep_gives_the_same_table_on_1_and_2_workers_and_keeps_its_faults(tmp_path: Path) -> None:
    """8 random plants (tests/data/sphere5_plants.toml) x DSC and CFC = 16 runs; --max-error 5 mrad faults
    CFC's runs.  The tables of 1 and 2 workers are equal (wall_time aside), the faulted runs are rows with
    their fault kind and are counted as failed."""
    plants = str(Path(TINY).with_name("sphere5_plants.toml"))
    tables, results = [], []
    for w in (1, 2):
        out = tmp_path / f"w{w}.parquet"
        results.append(run_sweep(dataclasses.replace(_cfg(out, w, draws=8), plant=plants)))
        tables.append(_table(out))
    pd.testing.assert_frame_equal(tables[0], tables[1])
    f = tables[0]
    assert len(f) == 16 and list(f["draw"]) == [d for d in range(8) for _ in range(2)]
    faults = f[f["exit_reason"] == "fault"]
    assert len(faults) >= 1 and set(faults["fault_kind"]) == {"bound-exceeded"}
    assert (f.loc[f["exit_reason"] == "completed", "reps"] == 2).all()
    assert f[[c for c in f.columns if c.startswith("p.")]].drop_duplicates().shape[0] == 8  # 8 plants
    for r in results:
        assert r.rows == 16 and r.failed == len(faults)
        by = {e["controller"]: e for e in r.summary}
        assert by["dsc"]["failed"] + by["cfc"]["failed"] == len(faults)
        assert by["cfc"]["failed"] == int((faults["controller"] == "cfc").sum())
    assert results[1].workers == 2


def test_resume_keeps_the_rows_of_a_killed_sweeps_journal(one_worker, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """A sweep killed after 2 rows left only its journal (no file): --resume keeps them, runs the other 2,
    and the table is the uninterrupted one."""
    from msk.io.parquet import journal_path

    full = read_sweep(one_worker[0])
    out = tmp_path / "sweep.parquet"
    cfg = _cfg(out, 1)
    plan = plan_sweep(cfg)
    w = SweepWriter(out, plan.columns, plan.metadata)
    for r in full.frame.iloc[[1, 2]].to_dict("records"):
        w.append(r)
    w._fh.close()  # SIGKILL: the journal stays, no file
    assert not out.exists()
    with pytest.raises(InputError, match="--resume"):  # without --resume the journal is not replaced
        plan_sweep(dataclasses.replace(cfg, overwrite=True))
    rows: list[dict] = []
    result = run_sweep(dataclasses.replace(cfg, resume=True), on_row=lambda r, d, t: rows.append(r))
    assert sorted((r["draw"], r["controller"]) for r in rows) == [(0, "dsc"), (1, "cfc")]
    assert result.skipped == 2 and result.rows == 4 and not journal_path(out).exists()
    pd.testing.assert_frame_equal(_table(out), _table(one_worker[0]))


def test_resume_does_not_replace_the_journal_of_another_recording(tmp_path: Path) -> None:
    """A run log's journal (Arrow IPC) with rows where the sweep's would be: --resume refuses, keeps it."""
    from msk.core.errors import DataFileError
    from msk.io.parquet import ParquetLog, journal_path, read_journal

    out = tmp_path / "sweep.parquet"
    log = ParquetLog(out, ["t", "x"], {"msk.schema": "run/1"}, rows_per_group=1)
    log.append([0.0, 1.0])
    log._fh.close()  # killed
    log._closed = True
    with pytest.raises(DataFileError, match="not a sweep"):
        run_sweep(_cfg(out, 1, resume=True))
    assert read_journal(journal_path(out)).rows == 1
