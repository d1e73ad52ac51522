"""``msk robot show|check`` (docs/contracts.md, CLI conventions): exit codes, one-line errors, --json, --debug.

Most cases run the real entry point in-process (``run_msk``: ``msk.cli.app()`` -> ``main()``, the path that
maps MskError to exit 2); two run ``python -m msk.cli`` in a subprocess, as a user's shell would.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from msk.cli import app

ANTHROB_MUSCLES = ["anterior_deltoid", "lateral_deltoid", "posterior_deltoid", "pectoralis", "teres_major",
                   "teres_minor", "supraspinatus", "infraspinatus", "biceps", "brachialis", "triceps"]


def _subprocess(*args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, COLUMNS="200")
    return subprocess.run([sys.executable, "-m", "msk.cli", *args], capture_output=True, text=True, env=env,
                          timeout=120)


@pytest.mark.parametrize("robot", ["anthrob", "sphere5"])
def test_check_shipped_robots(run_msk, robot):
    code, out, err = run_msk("robot", "check", robot)
    assert code == 0, err
    assert "ok" in out and robot in out


def test_check_a_robot_msk_does_not_ship(run_msk, tmp_robot):
    path = tmp_robot()
    code, out, err = run_msk("robot", "check", str(path), columns="200")
    assert code == 0, err
    assert "hopper2" in out and "5 muscles" in out


def test_show_prints_the_muscle_table(run_msk):
    code, out, err = run_msk("robot", "show", "anthrob")
    assert code == 0, err
    for name in ANTHROB_MUSCLES:
        assert name in out
    assert "170" in out and "shoulder, elbow" in out and "amax22_gp22hp" in out
    assert "0.704" in out  # the upper arm's mass


def test_show_in_a_narrow_pipe_keeps_names_whole(run_msk):
    """No terminal and rich's default 80 columns: muscle and actuator names must not be cut to 'anter…'."""
    code, out, _ = run_msk("robot", "show", "anthrob")
    assert code == 0
    for name in ANTHROB_MUSCLES + ["re25_gp22hp", "amax22_gp22hp"]:
        assert name in out, name


def test_tables_on_an_80_column_terminal_keep_muscle_names_whole(anthrob):
    import io

    from rich.console import Console

    from msk.model.describe import robot_tables

    buf = io.StringIO()
    console = Console(file=buf, width=80, force_terminal=True, color_system=None)
    for table in robot_tables(anthrob):
        console.print(table)
    for name in ANTHROB_MUSCLES:
        assert name in buf.getvalue(), name


def test_show_json(run_msk):
    code, out, _ = run_msk("robot", "show", "anthrob", "--json")
    assert code == 0
    d = json.loads(out)
    assert [m["name"] for m in d["muscles"]] == ANTHROB_MUSCLES
    assert [m["force_max"] for m in d["muscles"]] == [50, 50, 50, 50, 50, 90, 90, 80, 170, 80, 50]
    assert [m["ecu"]["node"] for m in d["muscles"]] == [1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6]
    assert [j["name"] for j in d["joints"]] == ["shoulder", "elbow"]
    assert d["nq"] == 5 and d["nv"] == 4
    assert d["total_mass"] == pytest.approx(0.815)


HIP_FLEXOR = 'name = "hip_flexor"\njoints = ["hip"]\nactuator = "ec16_gp16"\nspindle_radius = 0.005\n'
BROKEN_STIFFNESS = {HIP_FLEXOR + "stiffness = 3000.0\n": HIP_FLEXOR + 'stiffness = "stiff"\n'}


@pytest.mark.parametrize("edits, field", [
    (BROKEN_STIFFNESS, "muscles[0] (hip_flexor).stiffness"),
    ({HIP_FLEXOR: HIP_FLEXOR.replace('"ec16_gp16"', '"maxon"')}, "muscles[0] (hip_flexor).actuator"),
    ({"[joints.hip]": "[joints.hip"}, "TOML"),
])
def test_check_broken_exits_2_with_one_message(run_msk, tmp_robot, edits, field):
    path = tmp_robot(edits)
    code, out, err = run_msk("robot", "check", str(path))
    assert code == 2
    assert "Traceback" not in err + out
    assert field in err and str(path) in err.replace("\n", "")
    assert err.count("error:") == 1


def test_check_broken_skeleton(run_msk, tmp_robot):
    path = tmp_robot(skeleton="<mujoco><worldbody>")
    code, _, err = run_msk("robot", "check", str(path))
    assert code == 2 and "Traceback" not in err and "hopper2.xml" in err


def test_unknown_robot_exits_2(run_msk):
    code, _, err = run_msk("robot", "show", "no_such_robot")
    assert code == 2 and "anthrob" in err and "Traceback" not in err


def test_clirunner_sees_the_library_error(tmp_robot):
    """typer's CliRunner bypasses main(): the MskError itself reaches it (what --debug shows)."""
    from typer.testing import CliRunner

    from msk.core.errors import RobotDescriptionError

    result = CliRunner().invoke(app, ["robot", "check", str(tmp_robot(BROKEN_STIFFNESS))])
    assert isinstance(result.exception, RobotDescriptionError)
    assert result.exception.field == "muscles[0] (hip_flexor).stiffness"


def test_subprocess_broken_exits_2_without_traceback_and_debug_shows_it(tmp_robot):
    path = tmp_robot(BROKEN_STIFFNESS)
    p = _subprocess("robot", "check", str(path))
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr
    assert "muscles[0] (hip_flexor).stiffness" in p.stderr and "expected a number" in p.stderr
    assert len([line for line in p.stderr.splitlines() if line.strip()]) == 1
    assert p.stdout == ""
    p = _subprocess("--debug", "robot", "check", str(path))
    assert p.returncode != 0
    assert "Traceback" in p.stderr and "RobotDescriptionError" in p.stderr


def test_subprocess_check_and_json(tmp_robot):
    p = _subprocess("robot", "check", "anthrob")
    assert p.returncode == 0, p.stderr
    p = _subprocess("robot", "show", str(tmp_robot()), "--json")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)  # stdout holds only the JSON document
    assert [m["joints"] for m in d["muscles"]][3] == ["hip", "knee"]


_HOPPER2_TRAJECTORY = """name = "hopper2-swing"
duration = 8.0
repetitions = 1

[start]
hip = { axis = [0.0, 0.0, 1.0], angle = 0.0 }
knee = -0.3

[[poses]]
t = 0.0
hip = { axis = [0.0, 1.0, 0.0], angle = 0.3 }
knee = -0.8

[[poses]]
t = 4.0
hip = { axis = [0.0, 0.0, 1.0], angle = 0.0 }
knee = -0.3
"""


def test_init_control_refuses_robot_toml_and_existing_files(run_msk, tmp_robot):
    path = tmp_robot()
    code, _, err = run_msk("robot", "init-control", str(path), "-o", str(path), "--poses", "5")
    assert code == 2 and "robot.toml" in err
    existing = path.parent / "control.toml"
    existing.write_text("# mine\n")
    code, _, err = run_msk("robot", "init-control", str(path), "-o", str(existing), "--poses", "5")
    assert code == 2 and "--overwrite" in err
    assert existing.read_text() == "# mine\n"
    code, out, _ = run_msk("robot", "init-control", str(path), "-o", str(existing), "--poses", "5", "--overwrite")
    assert code == 0 and "Kd = " in out and "Lambda1" in out
    assert "[backstepping]" in existing.read_text()


def test_show_prints_h_and_gravity_at_rest(run_msk):
    code, out, _ = run_msk("robot", "show", "anthrob")
    assert code == 0
    assert "mass matrix H at the neutral pose [kg m^2]" in out
    assert "gravity torque tau_G at the neutral pose [Nm]" in out


@pytest.mark.slow
def test_init_control_on_hopper2_runs_dsc(run_msk, tmp_robot, tmp_path):
    import pandas as pd

    from msk.io.control_toml import load_control_params
    from msk.model.robot import load_robot

    path = tmp_robot()
    (path.parent / "trajectories").mkdir()
    (path.parent / "trajectories" / "default.toml").write_text(_HOPPER2_TRAJECTORY)
    control = tmp_path / "c.toml"
    code, _, err = run_msk("robot", "init-control", str(path), "-o", str(control))
    assert code == 0, err
    params = load_control_params(load_robot(path), control)
    assert params.backstepping is not None and params.dsc is not None
    log = tmp_path / "run.parquet"
    code, _, err = run_msk("run", "-c", "dsc", "-r", str(path), "--jacobian", "geometric", "--control",
                           str(control), "--repeat", "1", "-o", str(log))
    assert code == 0, err
    d = pd.read_parquet(log)
    dq = np.linalg.norm(d[[c for c in d.columns if c.startswith("dq.")]].to_numpy(), axis=1)
    assert len(d) > 1000 and dq.mean() < 0.05
