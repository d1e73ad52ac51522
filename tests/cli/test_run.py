"""msk run end to end: the summary and msk report agree, faults end a run cleanly, bad input exits 2."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from run_synth import anthrob_short_trajectory
from scipy.spatial.transform import Rotation

MSK = [sys.executable, "-m", "msk.cli"]
SHORT = str(Path(__file__).parents[1] / "data" / "sphere5_short.toml")


def _run(*args, timeout=600):
    return subprocess.run(MSK + list(args), capture_output=True, text=True, timeout=timeout)


def test_run_summary_equals_report(tmp_path):
    log = tmp_path / "run.parquet"
    res = _run("run", "-c", "dsc", "-r", "sphere5", "--jacobian", "geometric", "-t", SHORT, "-o", str(log), "--json")
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    for key in ("controller", "robot", "target", "exit_reason", "fault", "duration", "wall_time",
                "real_time_factor", "step_latency", "log", "can_log", "metrics", "events"):
        assert key in summary
    assert summary["exit_reason"] == "completed" and summary["fault"] is None and summary["can_log"] is None
    assert summary["events"] == []  # a nominal run: no tendon event
    assert set(summary["step_latency"]) >= {"p50", "p99", "max"}
    md = pq.read_metadata(log).metadata
    assert md[b"msk.schema"] == b"run/1" and json.loads(md[b"msk.events"]) == []
    # the summary's figures, recomputed from the log's q / q_ref / v / v_ref columns without msk: sphere5 is one
    # spherical joint, where ||dq|| of Eq. 5.23 (Eq. 5.19, a hemisphere representative) is sin(angle / 2)
    # of the geodesic angle between the measured and the reference rotation
    frame = pq.read_table(log).to_pandas()
    xyzw = [f"q.ball.{c}" for c in "xyzw"]
    ref_xyzw = [f"q_ref.ball.{c}" for c in "xyzw"]
    angle = (Rotation.from_quat(frame[ref_xyzw].to_numpy()).inv() * Rotation.from_quat(frame[xyzw].to_numpy())
             ).magnitude()
    dv = np.linalg.norm(frame[[f"v_ref.ball.{c}" for c in "xyz"]].to_numpy()
                        - frame[[f"v.ball.{c}" for c in "xyz"]].to_numpy(), axis=1)
    indep = pd.DataFrame({"rep": frame["rep"], "dq": np.sin(angle / 2), "dv": dv, "angle": angle}) \
        .groupby("rep").agg(["mean", "max"])
    assert [m["rep"] for m in summary["metrics"]] == [int(r) for r in indep.index] == [0]
    for m, (_, row) in zip(summary["metrics"], indep.iterrows(), strict=True):
        for key in ("dq", "dv", "angle"):
            assert m[f"{key}_mean"] == pytest.approx(row[(key, "mean")], rel=1e-9, abs=1e-12), key
            assert m[f"{key}_max"] == pytest.approx(row[(key, "max")], rel=1e-9, abs=1e-12), key
    assert summary["metrics"][0]["dq_mean"] > 0
    # and msk report reads the same figures from the log
    rep = _run("report", str(log), "--json")
    assert rep.returncode == 0, rep.stderr
    (run,) = json.loads(rep.stdout)["runs"]
    assert run["metrics"] == summary["metrics"]
    assert run["controller"] == "dsc" and run["robot"] == "sphere5" and run["events"] == []


def test_injected_heartbeat_loss_is_a_fault_with_the_log_kept(tmp_path):
    log = tmp_path / "fault.parquet"
    res = _run("run", "-c", "dsc", "-r", "sphere5", "--jacobian", "geometric", "-t", SHORT, "-o", str(log),
               "--json", "--inject", "heartbeat-loss@0.5")
    assert res.returncode == 1, res.stderr
    summary = json.loads(res.stdout)
    assert summary["exit_reason"] == "fault"
    f = summary["fault"]
    assert f["kind"] == "heartbeat-loss"
    assert 0.69 <= f["t_detected"] <= 0.72 and f["t_motors_off"] <= f["t_detected"]
    rows = pq.read_metadata(log).num_rows
    assert 130 <= rows <= 150  # every period up to the detection was logged
    assert "Traceback" not in res.stderr


@pytest.mark.parametrize("spec, kind", [("ecu-silent:2@0.3", "ecu-silent"), ("sensor-nan:m3@0.3", "sensor-nan")])
def test_other_injected_faults(tmp_path, spec, kind):
    res = _run("run", "-c", "dsc", "-r", "sphere5", "--jacobian", "geometric", "-t", SHORT, "-o",
               str(tmp_path / "f.parquet"), "--json", "--inject", spec)
    assert res.returncode == 1
    assert json.loads(res.stdout)["fault"]["kind"] == kind


@pytest.mark.parametrize("args, needle", [
    (["-c", "pid"], "unknown controller"),
    (["--inject", "meteor@1"], "unknown fault kind"),
    (["--inject", "ecu-silent:99@1"], "no ECU node"),
    (["--inject", "bus-garbage@1"], "--target can"),
    (["--friction", "sticky"], "friction preset"),
    (["--jacobian", "/nonexistent/model"], "/nonexistent/model"),
    (["--set", "Kd=-1"], "Kd"),
    (["--set", "extrapolat=false"], "did you mean extrapolate?"),
    (["-c", "cfc", "--set", "extrapolate=false"], "options of cfc: weights"),
    (["--set", "extrapolate=maybe"], "expected true or false"),
    (["--target", "can"], "did not answer MuscleInit"),            # nobody on the virtual bus
    (["--target", "can", "--interface", "nosuchbus"], "not a python-can interface"),
    (["--target", "can", "--interface", "socketcan"], "needs --channel"),
    (["--target", "can", "--interface", "socketcan", "--channel", "mskno0"], "cannot open the CAN bus socketcan"),
    (["--emulate-ecus"], "apply to --target can"),
    (["--target", "can", "--emulate-ecus", "--can-log", "x.txt"], ".blf or .asc"),
    (["--plant", "nosuchplant"], "named plants: none"),
    (["--plant", str(Path(__file__).parents[1] / "data" / "sphere5_short.toml")], "unknown key(s)"),
    (["--target", "can", "--plant", "x"], "needs --emulate-ecus"),
])
def test_bad_input_exits_2(tmp_path, args, needle):
    res = _run("run", "-r", "sphere5", "-t", SHORT, "-o", str(tmp_path / "x.parquet"), *args)
    assert res.returncode == 2, res.stdout + res.stderr
    assert needle in res.stderr and "Traceback" not in res.stderr


def test_run_on_the_virtual_bus_names_its_can_log(tmp_path):
    log = tmp_path / "can.parquet"
    res = _run("run", "-c", "dsc", "-r", "sphere5", "--jacobian", "geometric", "-t", SHORT, "-o", str(log),
               "--target", "can", "--interface", "virtual", "--emulate-ecus", "--json")
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["target"] == "can" and summary["can_log"] == str(tmp_path / "can.blf")
    import can

    assert sum(1 for _ in can.LogReader(summary["can_log"])) == summary["can"]["frames"] > 1000
    md = pq.read_metadata(log).metadata
    assert md[b"msk.target"] == b"can" and md[b"msk.can_log"] == summary["can_log"].encode()


def test_help_lists_every_controller_and_its_options(run_msk):
    from msk.control.options import REGISTRY

    code, out, _ = run_msk("run", "--help", columns="2000")
    assert code == 0
    text = " ".join(out.split())
    assert f"Controller: {', '.join(REGISTRY)}." in text
    for name, spec in REGISTRY.items():
        assert f"{name}: {', '.join(spec.options.names())}" in text
    assert "dsc: weights, ecu_length_rate, extrapolate, derivatives" in text


def test_run_with_a_plant_file_records_the_drawn_plant(tmp_path):
    """msk run --plant FILE: the simulated plant is perturbed (the figures change), the summary and the log's
    metadata record the drawn values, the controller keeps the description."""
    plant = tmp_path / "f.toml"
    plant.write_text("seed = 3\n[skeleton]\nmass_scale = 1.2\n[muscles]\nstiffness_scale = {normal = [1.0, 0.1]}\n"
                     "tendon_friction = 0.2\n[muscles.m1]\ntendon_friction = 0.3\n")
    runs = {}
    for name, extra in (("nominal", []), ("plant", ["--plant", str(plant)])):
        log = tmp_path / f"{name}.parquet"
        res = _run("run", "-r", "sphere5", "--jacobian", "geometric", "-t", SHORT, "--repeat", "1", "-o", str(log),
                   "--json", *extra)
        assert res.returncode == 0, res.stderr
        runs[name] = (json.loads(res.stdout), pq.read_metadata(log).metadata)
    s0, s1 = runs["nominal"][0], runs["plant"][0]
    assert s0["plant"] is None and s1["plant"]["file"] == str(plant) and s1["plant"]["seed"] == 3
    mus = s1["plant"]["muscles"]
    assert mus["m1"]["tendon_friction"] == 0.3 and mus["m2"]["tendon_friction"] == 0.2
    assert len({m["stiffness_scale"] for m in mus.values()}) == 5
    assert s1["plant"]["links"]["ball"]["mass_scale"] == 1.2
    md = runs["plant"][1]
    assert json.loads(md[b"msk.plant.deviation"]) == s1["plant"]
    assert md[b"msk.plant.file"] == str(plant).encode() and b"msk.plant.file" not in runs["nominal"][1]
    assert s1["metrics"][0]["dq_mean"] != s0["metrics"][0]["dq_mean"]


def test_a_rupture_the_others_cannot_replace_is_a_safe_stop_and_report_shows_it(tmp_path):
    """sphere5 without m3 is not tendon controllable: the rupture is detected two periods after it, the run
    stops (exit 1, fault kind rupture, motors off) with the event in the summary, the log and msk report."""
    log = tmp_path / "run.parquet"
    res = _run("run", "-c", "dsc", "-r", "sphere5", "--jacobian", "geometric", "-t", SHORT, "-o", str(log),
               "--inject", "rupture:m3@1", "--json")
    assert res.returncode == 1, res.stderr
    s = json.loads(res.stdout)
    assert s["exit_reason"] == "fault" and s["fault"]["kind"] == "rupture" and "m3" in s["fault"]["message"]
    assert s["events"] == [{"kind": "rupture", "muscle": "m3", "t": 1.0, "t_detected": 1.01, "action": "stopped"}]
    assert json.loads(pq.read_metadata(log).metadata[b"msk.events"]) == s["events"]
    rep = _run("report", str(log), "--json", "-o", str(tmp_path / "rep"))
    assert rep.returncode == 0, rep.stderr
    (run,) = json.loads(rep.stdout)["runs"]
    assert run["events"] == s["events"]
    assert (tmp_path / "rep" / "report.html").is_file()

ANTHROB_SHORT = anthrob_short_trajectory("anthrob-short", 1.0, 2)


def test_run_adapt_model_saves_a_model_that_loads(tmp_path):
    from msk.fit import load_muscle_model
    from msk.report.artifacts import load_model_dir

    traj = tmp_path / "short.toml"
    traj.write_text(ANTHROB_SHORT)
    model = tmp_path / "adapted"
    args = ["run", "-c", "dsc", "-t", str(traj), "--adapt-model", "--save-model", str(model), "--json"]
    res = _run(*args, "-o", str(tmp_path / "a.parquet"))
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    assert s["events"] == []
    ad = s["adaptation"]
    assert [mu["name"] for mu in ad["muscles"]][-1] == "triceps" and ad["kind"] == "anchors"
    assert all(mu["updates"] > 0 and mu["rms_adapted_last_mm"] >= 0.0 for mu in ad["muscles"])
    mm = load_muscle_model(model)
    assert mm.metadata["adaptation"]["run_log"].endswith("a.parquet")
    assert load_model_dir(model).robot == "anthrob"
    # the saved model drives a run; the directory is never replaced unasked
    res = _run("run", "-c", "dsc", "-t", str(traj), "--jacobian", str(model), "-o", str(tmp_path / "b.parquet"),
               "--json")
    assert res.returncode == 0, res.stderr
    res = _run(*args, "-o", str(tmp_path / "c.parquet"))
    assert res.returncode == 2 and "--overwrite" in res.stderr and res.stderr.count("\n") <= 2


def test_run_save_model_needs_adapt_model(tmp_path):
    res = _run("run", "-r", "sphere5", "--jacobian", "geometric", "-t", SHORT, "--save-model", str(tmp_path / "m"),
               "-o", str(tmp_path / "x.parquet"))
    assert res.returncode == 2 and "--adapt-model" in res.stderr
