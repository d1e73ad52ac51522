"""msk collect: the session/1 file, determinism, clean interruption and bad input."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from msk import load_robot
from msk.io.session import read_session

MSK = [sys.executable, "-m", "msk.cli"]


def _collect(tmp_path, name, *extra):
    out = tmp_path / name
    res = subprocess.run(MSK + ["collect", "--robot", "sphere5", "--duration", "3", "--seed", "4", "-o", str(out),
                                "--json", *extra], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    return out, res


def test_session_file_follows_the_schema_and_is_deterministic(tmp_path):
    import json

    a, res = _collect(tmp_path, "a.parquet")
    summary = json.loads(res.stdout)
    assert summary["rows"] == 150 and summary["exit_reason"] == "completed"
    md = pq.read_metadata(a).metadata
    assert md[b"msk.schema"] == b"session/1" and md[b"msk.robot"] == b"sphere5"
    assert float(md[b"msk.rate_hz"]) == 50.0 and float(md[b"msk.force_setpoint"]) == 2.0
    assert md[b"msk.source"] == b"sim"
    table = pq.read_table(a)
    cols = set(table.column_names)
    assert {"t", "q.ball.w", "q.ball.x", "q.ball.y", "q.ball.z", "theta.m1", "force.m5"} <= cols
    assert all(str(f.type) == "double" for f in table.schema)
    s = read_session(a, load_robot("sphere5"))
    np.testing.assert_allclose(np.linalg.norm(s.alpha, axis=1), 1.0, atol=1e-12)
    assert np.all(np.diff(s.t) > 0)
    b, _ = _collect(tmp_path, "b.parquet")
    assert pq.read_table(a).equals(pq.read_table(b))



def test_session_over_the_virtual_bus_matches_the_simulator(tmp_path):
    """--target can with emulated ECUs: the same session as on the simulator, to the protocol's resolution."""
    import json

    import can

    sim, _ = _collect(tmp_path, "sim.parquet")
    bus, res = _collect(tmp_path, "can.parquet", "--target", "can", "--interface", "virtual", "--emulate-ecus")
    summary = json.loads(res.stdout)
    assert summary["rows"] == 150 and summary["can_log"] == str(tmp_path / "can.blf")
    assert pq.read_metadata(bus).metadata[b"msk.source"] == b"can"
    assert sum(1 for _ in can.LogReader(summary["can_log"])) > 150 * 5
    robot = load_robot("sphere5")
    a, b = read_session(sim, robot), read_session(bus, robot)
    np.testing.assert_allclose(b.alpha, a.alpha, atol=2e-4)       # 16-bit quaternion components
    np.testing.assert_allclose(b.theta, a.theta, atol=2e-3)       # 24-bit spindle angle
    np.testing.assert_allclose(b.force, a.force, atol=0.5)        # 0.01 N steps, float32 gains

def test_sigint_keeps_every_row_written(tmp_path):
    out = tmp_path / "long.parquet"
    proc = subprocess.Popen(MSK + ["collect", "--robot", "sphere5", "--duration", "3000", "-o", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    journal = out.parent / (out.name + ".partial")   # rows go to the journal; the file appears at the end
    deadline = time.time() + 120
    while time.time() < deadline:  # wait until the first row groups are on disk (not for the session's end)
        time.sleep(0.5)
        if journal.exists() and journal.stat().st_size > 20000:
            break
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    md = pq.read_metadata(out)
    assert md.num_rows > 0
    assert md.metadata[b"msk.exit_reason"] == b"interrupted"
    t = pq.read_table(out).column("t").to_numpy()
    assert np.allclose(np.diff(t), 0.02)


@pytest.mark.parametrize("args, needle", [
    (["--rate", "70"], "--rate"),
    (["--duration", "-1"], "--duration"),
    (["--force", "500"], "--force"),
    (["--robot", "nosuchrobot"], "unknown robot"),
])
def test_bad_input_exits_2_with_one_message(tmp_path, args, needle):
    res = subprocess.run(MSK + ["collect", "-o", str(tmp_path / "x.parquet"), "--duration", "1", *args],
                         capture_output=True, text=True, timeout=120, env={**os.environ, "COLUMNS": "200"})
    assert res.returncode == 2
    assert needle in res.stderr and "Traceback" not in res.stderr


def test_unshipped_mjcf_robot_session_lengths_match_an_independent_model(tmp_path):
    """A robot msk does not ship (MJCF skeleton, straight muscles): the muscle lengths in a simulated session,
    l = l0 - R_S theta + f / K (Eq. 4.48), agree with lengths computed independently from the anchor points
    (Pinocchio frame placements, Eq. 4.59) up to each muscle's constant l0, to well under a millimetre."""
    import pinocchio as pin

    robot_dir = Path(__file__).parents[1] / "data" / "hopper2"
    out = tmp_path / "h.parquet"
    res = subprocess.run(MSK + ["collect", "--robot", str(robot_dir / "robot.toml"), "--duration", "8",
                                "--seed", "2", "-o", str(out), "--json"], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    robot = load_robot(robot_dir / "robot.toml")
    s = read_session(out, robot)
    model = robot.model
    data = model.createData()
    indep = np.empty((len(s), len(robot.muscles)))
    for k, a in enumerate(s.alpha):
        pin.forwardKinematics(model, data, a)
        pin.updateFramePlacements(model, data)

        def world(anchor):
            if anchor.body == "base":
                return np.asarray(anchor.point)
            return data.oMf[model.getFrameId(anchor.body)].act(np.asarray(anchor.point))

        for i, mu in enumerate(robot.muscles):
            indep[k, i] = np.linalg.norm(world(mu.origin) - world(mu.insertion))
    rs = np.array([mu.spindle_radius for mu in robot.muscles])
    kk = np.array([mu.stiffness for mu in robot.muscles])
    from_session = -rs * s.theta + s.force / kk
    # as msk fit-jacobian does, keep the samples whose force is in the band (a tendon that went slack for a
    # moment has no defined length from theta)
    band = np.abs(s.force - 2.0) <= 1.0
    diff = np.where(band, from_session - indep, np.nan)
    diff -= np.nanmedian(diff, axis=0)      # each muscle's unknown l0
    print("max deviation [m]:", np.nanmax(np.abs(diff), axis=0), "in band:", band.mean(axis=0))
    assert np.ptp(indep, axis=0).min() > 0.005  # the limb really moved
    assert band.mean() > 0.5
    assert np.nanmax(np.abs(diff)) < 1e-4


def test_collect_with_a_gains_file_keeps_the_fast_sampling_loop(tmp_path, run_msk):
    """--gains from tune-force (omega ~14 rad/s) must not replace the sampling loop ([collect] force_omega):
    the share of samples in the force band stays the same, and a note says which loop is used."""
    import json

    code, _, _ = run_msk("tune-force", "--robot", "sphere5", "-o", str(tmp_path / "g.toml"))
    assert code == 0
    shares = []
    for extra in ([], ["--gains", str(tmp_path / "g.toml")]):
        out = tmp_path / f"s{len(extra)}.parquet"
        code, text, _ = run_msk("collect", "--robot", "sphere5", "--duration", "10", "--seed", "2", "-o", str(out),
                                "--json", *extra)
        assert code == 0
        d = json.loads(text)
        shares.append(d["in_band"])
        if extra:
            assert any("force_omega = 100 rad/s" in n for n in d["notes"]), d["notes"]
    assert shares[1] >= shares[0] > 0.2


def test_collect_gains_keep_the_gains_files_zeta_and_pole3_at_the_sampling_omega(sphere5):
    from msk.app.collect import collect_gains
    from msk.control.gains import default_gains, design_robot
    from msk.ecu.gainset import ecu_gains

    gs = default_gains(sphere5)
    got, notes = collect_gains(sphere5, gs)
    g0 = gs.muscles[0]
    (d,) = design_robot(sphere5, [g0.name], zeta=g0.zeta, omega=100.0, pole3=g0.pole3, steps=False, pd_kp=0.0,
                        operating_force=g0.operating_force)
    assert np.allclose(got[0, :4], [*d.state_feedback.k, d.state_feedback.V])
    assert not np.allclose(got[0, :4], ecu_gains(sphere5, gs)[0, :4])  # not tune-force's slow loop
    assert notes


def test_a_session_too_poor_to_fit_is_refused_with_the_reason(tmp_path, run_msk):
    out = tmp_path / "s.parquet"
    code, _, err = run_msk("collect", "--robot", "sphere5", "--duration", "5", "--force-band", "0.001", "-o", str(out))
    assert code == 1
    assert "too poor to fit" in err and "--force-band" in err and "force_omega" in err
    assert out.exists()  # the data are kept: it is the user's hardware time


def test_in_band_problem_threshold():
    from msk.app.collect import MIN_IN_BAND, CollectSummary, in_band_problem

    def summary(share):
        return CollectSummary("s", 100, 0.1, 1, 10, 1.0, 1.0, share, 2.0, 1.0, 50.0)

    assert in_band_problem(summary(MIN_IN_BAND)) is None
    assert "0.0%" in in_band_problem(summary(0.0))


def _api_session(tmp_path, robot, name, blocks, duration=3.0, seed=5):
    from msk.app.collect import CollectConfig, execute_collect, prepare_collect

    out = tmp_path / name
    summary = execute_collect(prepare_collect(CollectConfig(output=str(out), robot=robot, duration=duration,
                                                            seed=seed, blocks=blocks)))
    return pq.read_table(out), summary


@pytest.mark.parametrize("robot", ["sphere5", "anthrob"])
def test_compiled_blocks_record_the_per_period_session(tmp_path, robot):
    """The simulated hand's session in compiled blocks of host periods (msk.sim.blocks) is the session of the
    per-period host loop: the same rows, coverage and band, the values equal to rounding (the limb's weight
    the hand carries comes from msk's RNEA instead of Pinocchio's)."""
    a, sa = _api_session(tmp_path, robot, "a.parquet", blocks=False)
    b, sb = _api_session(tmp_path, robot, "b.parquet", blocks=True)
    assert a.column_names == b.column_names and a.num_rows == b.num_rows == 150
    for c in a.column_names:
        x, y = a[c].to_numpy(), b[c].to_numpy()
        np.testing.assert_allclose(y, x, rtol=0, atol=1e-10 * max(np.abs(x).max(), 1e-3), err_msg=c)
    np.testing.assert_array_equal(a["t"].to_numpy(), b["t"].to_numpy())
    for key in ("rows", "cells_visited", "coverage", "in_band", "duration", "exit_reason"):
        assert getattr(sa, key) == getattr(sb, key), key


def test_compiled_blocks_end_on_a_diverging_plant_as_the_per_period_loop(tmp_path, sphere5):
    """A diverging simulation ends the session with the same fault and the same rows in both paths."""
    from msk.app.collect import HandDriver, record_session
    from msk.sim.backend import SimBackend
    from msk.sim.plant import PlantOptions

    tables, summaries = [], []
    for blocks in (False, True):
        be = SimBackend(sphere5, PlantOptions(velocity_bound=0.3), seed=1)
        out = tmp_path / f"d{int(blocks)}.parquet"
        s = record_session(be, out, 5.0, 50.0, 2.0, "sim", driver=HandDriver(sphere5, be.plant, 1, 0.8),
                           blocks=blocks)
        tables.append(pq.read_table(out))
        summaries.append(s)
    assert summaries[0].exit_reason == summaries[1].exit_reason == "fault"
    assert summaries[0].fault == summaries[1].fault and summaries[0].fault["kind"] == "diverged"
    assert summaries[0].rows == summaries[1].rows
    assert tables[0].equals(tables[1])
