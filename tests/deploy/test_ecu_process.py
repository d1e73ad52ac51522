"""``--realtime``: the emulated ECUs in a process of their own on msk's broker, against the wall clock.

A run past the 5 s mark (the first row group of the run log, once the host's 5 s fault), the fault drills
in real time, and every way out (end, fault, Ctrl-C, SIGTERM, the host killed) leaves every motor off,
each acknowledgement counted, and no process behind."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from msk.app.run import Guard, RunConfig, prepare_run, run_controller
from msk.backend.faults import Injection
from msk.deploy.target import CanOptions, can_backend

SHORT = str(Path(__file__).parents[1] / "data" / "sphere5_short.toml")


def _run(tmp_path: Path, injections=(), stop_at: float | None = None, trajectory: str | None = SHORT):
    cfg = RunConfig(controller="dsc", robot="sphere5", jacobian="geometric", trajectory=trajectory, target="sim",
                    output=str(tmp_path / "rt.parquet"))
    parts = prepare_run(cfg)
    sim = parts.backend
    sim.shutdown()
    backend = can_backend(parts.robot, CanOptions(emulate_ecus=True, realtime=True,
                                                      can_log=str(tmp_path / "rt.blf")),
                          sim.options, parts.params.host_period, 0, [Injection.parse(s) for s in injections])

    def progress(t, total):
        if stop_at is not None and t >= stop_at:
            raise KeyboardInterrupt

    procs = [backend.link.proc.process, backend.link.broker.process]
    res = run_controller(parts.robot, parts.controller, backend, parts.trajectory, parts.output,
                         "can", parts.observer, Guard(), parts.metadata, progress)
    return res, backend, procs


def _all_off_and_gone(be, procs, acknowledged: int = 5) -> None:
    em = be.link.emulator
    assert em.report is not None and em.motors_all_off()
    assert len(be.off_acknowledged) == acknowledged
    assert not any(p.is_alive() for p in procs), "no orphans"


@pytest.mark.slow
def test_realtime_runs_past_the_first_row_group(tmp_path):
    # sphere5's default trajectory, stopped at 7.5 s: past row 1000 (t = 5 s), where the host used to stall
    res, be, procs = _run(tmp_path, stop_at=7.5, trajectory=None)
    assert res.exit_reason == "interrupted", res.fault
    assert res.duration >= 7.5
    assert res.metrics[0]["dq_mean"] < 0.01
    _all_off_and_gone(be, procs)
    s = res.extra["can"]
    d = s["deadline"]
    assert d["periods"] >= 1500 and set(d["step_latency"]) == {"p50", "p99", "max"}
    assert d["overruns"] >= 0 and d["jitter_p99"] is not None
    assert s["ecus"]["motors_on"] == 0 and s["off_unacknowledged"] == []


@pytest.mark.slow  # real time: minutes of wall clock under load, and load-sensitive by nature
def test_realtime_heartbeat_loss_every_motor_off_and_acknowledged(tmp_path):
    res, be, procs = _run(tmp_path, ["heartbeat-loss@0.5"])
    assert res.exit_reason == "fault" and res.fault["kind"] == "heartbeat-loss"
    r = be.link.emulator.report
    assert all(s == "off" for s in r.states)              # re-armed with the motor off after their Error
    assert all(t is not None for t in r.motor_off_wall)   # each motor went off (by its own watchdog)
    assert res.extra["can"]["ecus"]["motors_off_after_last_heartbeat"] > 0
    assert sorted(be.off_rearmed) == sorted(be.robot.muscle_names)
    _all_off_and_gone(be, procs)


@pytest.mark.slow  # real time: minutes of wall clock under load, and load-sensitive by nature
def test_realtime_ecu_silent_reports_which_did_not_acknowledge(tmp_path):
    res, be, procs = _run(tmp_path, ["ecu-silent:2@0.3"])
    assert res.exit_reason == "fault" and res.fault["kind"] == "ecu-silent" and "node 2" in res.fault["source"]
    dead = sorted(mu.name for mu in be.robot.muscles if mu.ecu_node == 2)
    assert sorted(be.off_unacknowledged) == dead
    assert res.extra["can"]["off_unacknowledged"] == be.off_unacknowledged
    _all_off_and_gone(be, procs, acknowledged=5 - len(dead))


@pytest.mark.slow  # real time: minutes of wall clock under load, and load-sensitive by nature
def test_realtime_sensor_nan_and_bus_garbage(tmp_path):
    res, be, procs = _run(tmp_path, ["sensor-nan:m3@0.3"])
    assert res.exit_reason == "fault" and res.fault["kind"] == "sensor-nan"
    _all_off_and_gone(be, procs)
    res, be, procs = _run(tmp_path, ["bus-garbage@0.1"], stop_at=1.2)
    assert res.exit_reason == "interrupted", res.fault
    assert be.counters.garbage > 50 and be.link.emulator.report.garbage > 50
    _all_off_and_gone(be, procs)


def _children(pid: int) -> set[int]:
    out: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out |= {int(c) for c in (task / "children").read_text().split()}
        except OSError:
            pass
    return out


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is dead
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def _wait(cond, timeout: float = 60.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.05)
    return False


def _start_cli(tmp_path: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[2])}
    return subprocess.Popen([sys.executable, "-m", "msk.cli", "run", "-c", "dsc", "-r", "sphere5", "--jacobian",
                             "geometric", "--target", "can", "--interface", "virtual", "--emulate-ecus",
                             "--realtime", "--json", "-o", str(tmp_path / "cli.parquet")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL])
def test_every_way_out_leaves_no_process_behind(tmp_path, sig):
    p = _start_cli(tmp_path)
    try:
        # running: the broker and the ECU process are up and the log has its first rows
        assert _wait(lambda: len(_children(p.pid)) >= 2 and (tmp_path / "cli.parquet.partial").exists()
                     or p.poll() is not None, 120.0)
        assert p.poll() is None, p.stderr.read() if p.stderr else ""
        kids = _children(p.pid)
        time.sleep(1.0)
        p.send_signal(sig)
        out, err = p.communicate(timeout=60)
        if sig == signal.SIGKILL:  # no shutdown at all: the children see their pipe close and end
            assert p.returncode == -signal.SIGKILL
        else:
            assert p.returncode == (143 if sig == signal.SIGTERM else 130), err
            s = json.loads(out)
            assert s["exit_reason"] == "interrupted"
            assert s["can"]["off_acknowledged"] == 5 and s["can"]["ecus"]["motors_on"] == 0
        assert _wait(lambda: not any(_alive(k) for k in kids), 30.0), "orphaned processes"
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
