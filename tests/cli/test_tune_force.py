"""`msk tune-force`: the JSON document, the gains file and its loader, the C header, the plot, bad input."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from msk.cli import app
from msk.control.gains import default_gains, load_gains
from msk.core.errors import DataFileError
from msk.model.robot import load_robot, shipped_robots_dir


def run(capsys, *args: str) -> tuple[int, str, str]:
    """Run the CLI in-process, as the console script does (errors -> one line and an exit code)."""
    with pytest.raises(SystemExit) as exc:
        app(["tune-force", *args])
    cap = capsys.readouterr()
    return int(exc.value.code or 0), cap.out, cap.err


def test_help_has_an_example(capsys):
    code, out, _ = run(capsys, "--help")
    assert code == 0
    assert "Examples" in out and "msk tune-force --robot anthrob" in out


def test_json_document(capsys):
    code, out, err = run(capsys, "--robot", "sphere5", "--muscle", "m1", "--json")
    assert code == 0, err
    doc = json.loads(out)  # stdout holds exactly one JSON document
    assert doc["period"] == 0.001
    (m,) = doc["muscles"]
    assert m["name"] == "m1"
    assert np.shape(m["A"]) == (3, 3) and np.shape(m["Ad"]) == (3, 3)
    assert np.shape(m["b"]) == (3,) and np.shape(m["bd"]) == (3,) and m["c"] == [0.0, 0.0, 1.0]
    assert len(m["k"]) == 3 and isinstance(m["V"], float)
    assert np.shape(m["poles"]) == (3, 2) and np.shape(m["poles_discrete"]) == (3, 2)
    for key in ("step", "pd", "step_small", "pd_small"):
        assert set(m[key]) >= {"rise_time", "overshoot", "settling_time", "steady_state_error",
                               "peak_voltage"}
    assert m["step"]["rise_time"] <= m["pd"]["rise_time"]
    # the placed poles: eig(Ad - bd k) = poles_discrete
    acl = np.array(m["Ad"]) - np.outer(m["bd"], m["k"])
    want = np.sort_complex(np.array([complex(*p) for p in m["poles_discrete"]]))
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(acl)), want, rtol=1e-6, atol=1e-9)


def test_overrides_and_warning(capsys):
    code, out, err = run(capsys, "--robot", "sphere5", "-m", "m2", "--zeta", "0.9", "--omega", "40",
                         "--pole3", "-2000", "--period", "0.002", "--json")
    assert code == 0
    m = json.loads(out)["muscles"][0]
    assert json.loads(out)["period"] == 0.002
    assert (m["zeta"], m["omega"], m["pole3"]) == (0.9, 40.0, -2000.0)
    assert "warning" in err and "--omega" in err and "12 V limit" in err


def test_gains_file_round_trip_equals_the_defaults(capsys, tmp_path):
    path = tmp_path / "gains.toml"
    header = tmp_path / "gains.h"
    code, out, err = run(capsys, "--robot", "sphere5", "-o", str(path), "--emit-c", str(header))
    assert code == 0, err
    assert "Force controllers" in out  # the table on stdout
    raw = tomllib.loads(path.read_text())
    assert raw["schema"] == "gains/1" and raw["robot"] == "sphere5"
    loaded = load_gains(path, "sphere5")
    defaults = default_gains("sphere5")  # what the simulator uses without a gains file
    assert loaded.names == defaults.names == load_robot("sphere5").muscle_names
    for field in ("k", "V", "pd_kp", "pd_kd", "pd_ff", "position_kp", "position_kd", "position_ff"):
        np.testing.assert_array_equal(getattr(loaded, field), getattr(defaults, field), err_msg=field)
    assert loaded.period == defaults.period == 0.001
    assert loaded.k.shape == (5, 3) and not loaded.k.flags.writeable
    text = header.read_text()
    assert "#define MSK_NUM_MUSCLES 5" in text and '{"m5", 3, 0, {' in text


def test_load_gains_rejects_wrong_files(capsys, tmp_path):
    sub = tmp_path / "m1.toml"
    code, _, err = run(capsys, "--robot", "sphere5", "-m", "m1", "-o", str(sub))
    assert code == 0 and "holds only m1" in err
    with pytest.raises(DataFileError, match="no gains for muscle"):
        load_gains(sub, "sphere5")
    with pytest.raises(DataFileError, match="for robot 'sphere5', not 'anthrob'"):
        load_gains(sub, "anthrob")
    bad = tmp_path / "bad.toml"
    bad.write_text(sub.read_text().replace('schema = "gains/1"', 'schema = "gains/0"'))
    with pytest.raises(DataFileError, match="schema"):
        load_gains(bad, "sphere5")
    with pytest.raises(DataFileError, match="not found"):
        load_gains(tmp_path / "missing.toml", "sphere5")


def test_plot_writes_a_png(capsys, tmp_path):
    png = tmp_path / "steps.png"
    code, _, err = run(capsys, "--robot", "sphere5", "-m", "m1", "--plot", str(png), "--json")
    assert code == 0, err
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("args, words", [
    (["-m", "m1", "--pole3", "3000"], ["pole3", "left half plane"]),
    (["-m", "m1", "--zeta", "-1"], ["zeta"]),
    (["-m", "m1", "--period", "0"], ["period", "positive"]),
    (["-m", "m1", "--omega", "1e-9"], ["discrete pole", ">= 1"]),
    (["--muscle", "nope"], ["unknown muscle", "m1, m2, m3, m4, m5"]),
])
def test_bad_input_exits_2_with_one_message(capsys, args, words):
    code, out, err = run(capsys, "--robot", "sphere5", *args)
    assert code == 2
    assert out == ""
    assert err.startswith("error:") and err.count("error:") == 1
    for w in words:
        assert w in " ".join(err.split())


def test_malformed_force_control_section(capsys, tmp_path):
    robot_dir = tmp_path / "sphere5"
    shutil.copytree(shipped_robots_dir() / "sphere5", robot_dir)
    ctl = robot_dir / "control.toml"
    ctl.write_text(ctl.read_text() + "\n[force_control.muscles.m9]\nomega = 3.0\n")
    code, _, err = run(capsys, "--robot", str(robot_dir), "--json")
    assert code == 2 and "force_control.muscles.m9" in err and "unknown muscle" in err


def test_control_file_option_and_anthrob_defaults():
    """Both shipped anthrob control files give the same designs; no default design warns."""
    from msk.control.gains import force_control_settings

    robot = load_robot("anthrob")
    a = force_control_settings(robot)
    b = force_control_settings(robot, Path(robot.file("control_shoulder.toml")))
    assert a == b
    assert a["brachialis"].omega == 4.5 and a["biceps"].omega == 9.0 and a["anterior_deltoid"].omega == 14.0


def test_console_script_json_is_clean():
    """End to end through a real process: stdout parses as JSON, exit code 0."""
    proc = subprocess.run([sys.executable, "-m", "msk.cli", "tune-force", "--robot", "sphere5", "-m", "m3",
                           "--json"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["muscles"][0]["name"] == "m3"
