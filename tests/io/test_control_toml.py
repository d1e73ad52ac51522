"""Contracts of msk.io.control_toml: typed, expanded control.toml; overrides; errors naming file and field."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from msk.core.errors import DataFileError, InputError, MskError
from msk.io.control_toml import (
    BUILTIN_FORCE_CONTROL,
    CollectSettings,
    ForceControlSettings,
    load_control_params,
    parse_overrides,
    resolve_override_key,
)
from msk.model import load_robot


def write(tmp_path: Path, text: str, name: str = "control.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_shipped_files_load_with_table_values(anthrob, sphere5):
    # Table B.8 (Anthrob) and Table B.4 (sphere5), expanded to per-DoF / per-muscle arrays
    a = load_control_params(anthrob)
    nv, m = anthrob.skeleton.nv, len(anthrob.muscles)
    assert (a.nv, a.m) == (nv, m)
    assert a.host_period == pytest.approx(5e-3) and a.ecu_period == pytest.approx(1e-3) and a.ecu_steps == 5
    assert a.trajectory.P.shape == (nv,) and np.all(a.trajectory.P == 2.0) and np.all(a.trajectory.D == 2.5)
    assert a.backstepping.Kd.shape == (nv,) and a.backstepping.Lambda2.shape == (m,)
    assert np.all(a.backstepping.Lambda3 == 170.0) and np.all(a.dsc.mu1 == 0.02)
    # bound_fraction = [0, 0.25] of each muscle's force_max (Table B.8 footnote)
    fmax = np.array([mu.force_max for mu in anthrob.muscles])
    np.testing.assert_allclose(a.muscle_friction.upper, 0.25 * fmax)
    np.testing.assert_allclose(a.muscle_friction.input_upper, fmax)
    assert a.muscle_friction.centres == 11 and a.muscle_friction.spacing == "linear"
    assert a.joint_friction.centres == 15 and a.joint_friction.spacing == "log"
    assert a.joint_friction.gamma.shape == (nv,) and np.all(a.joint_friction.gamma < 0)
    assert a.observer.joints == ("shoulder",) and np.all(a.observer.h1 == 60.0)
    assert a.observer.latency["shoulder"] == pytest.approx(anthrob.sensors.joints["shoulder"].latency)

    s = load_control_params(sphere5)
    assert np.all(s.trajectory.P == 5.0) and s.backstepping.Lambda2.shape == (len(sphere5.muscles),)
    assert np.all(s.cfc.P == 300.0) and s.observer is None  # CFC gains chosen for sphere5 (not in Table B.4)
    np.testing.assert_allclose(s.muscle_friction.upper, 15.0)


def test_arrays_are_read_only(sphere5):
    p = load_control_params(sphere5)
    with pytest.raises(ValueError):
        p.backstepping.Kd[0] = 1.0


def test_lists_and_tables_expand(tmp_path, anthrob):
    f = write(tmp_path, """
[trajectory]
P = [1.0, 2.0, 3.0, 4.0]
D = { shoulder = [1.0, 1.5, 2.0], elbow = 3.0 }
[backstepping]
Kd = { shoulder = 10.0, elbow = 5.0 }
Lambda1 = 10.0
Lambda2 = 15.0
Lambda3 = 170.0
""")
    p = load_control_params(anthrob, f)
    np.testing.assert_array_equal(p.trajectory.P, [1, 2, 3, 4])
    np.testing.assert_array_equal(p.trajectory.D, [1.0, 1.5, 2.0, 3.0])
    np.testing.assert_array_equal(p.backstepping.Kd, [10, 10, 10, 5])
    assert p.dsc is None and p.joint_friction is None


def test_every_shipped_control_file_loads():
    """robots/*/control*.toml and docs/examples/*/control.toml: every section they have is known."""
    root = Path(__file__).resolve().parents[2]
    files = sorted(root.glob("robots/*/control*.toml")) + sorted(root.glob("docs/examples/*/control.toml"))
    assert len(files) >= 4
    for f in files:
        robot = load_robot(str(f.parent / "robot.toml"))
        p = load_control_params(robot, f)
        assert p.backstepping is not None and len(p.force_control) == len(robot.muscles), f


def test_force_control_collect_and_cmv_are_typed(tmp_path, anthrob, sphere5):
    a = load_control_params(anthrob)
    fc = a.force_control
    assert list(fc) == anthrob.muscle_names
    # precedence: muscles.NAME > actuators.NAME > [force_control] > built-in
    assert fc["biceps"].omega == 9.0 and fc["brachialis"].omega == 4.5 and fc["anterior_deltoid"].omega == 14.0
    assert fc["anterior_deltoid"].zeta == 1.1 and fc["anterior_deltoid"].pd_kp is None
    assert a.collect == CollectSettings(force_omega=100.0, hand_speed=0.8)
    np.testing.assert_array_equal(a.cmv.P, 5.0)
    # a file without those sections: the built-in defaults, no [cmv]
    s = load_control_params(sphere5, _only(sphere5, tmp_path, "backstepping"))
    assert s.cmv is None and s.collect == CollectSettings()
    assert s.force_control["m1"] == ForceControlSettings(**BUILTIN_FORCE_CONTROL)


def _only(robot, tmp_path, *sections):
    """A file with only these sections of the robot's control.toml."""
    raw = tomllib.loads(robot.file("control.toml").read_text())
    out = tmp_path / "control.toml"
    out.write_text(tomli_w.dumps({k: raw[k] for k in sections}))
    return out


@pytest.mark.parametrize(("text", "words"), [
    ("[backsteping]\nKd = 1.0\n", ["unknown section [backsteping]", "did you mean [backstepping]?",
                                    "valid: [periods]", "[force_control]", "[collect]"]),
    ("[period]\nhost = 0.005\n", ["unknown section [period]", "did you mean [periods]?"]),
    ("host = 0.005\n", ["unknown top-level key host", "valid: [periods]"]),
    ("[adaptive.joint_frictin]\ngamma = 1.0\n", ["[adaptive.joint_frictin]",
                                                 "did you mean [adaptive.joint_friction]?"]),
])
def test_unknown_sections_name_file_match_and_valid(tmp_path, sphere5, text, words):
    f = write(tmp_path, text)
    with pytest.raises(InputError) as e:
        load_control_params(sphere5, f)
    msg = str(e.value)
    assert msg.startswith(f"{f}: ")
    for w in words:
        assert w in msg, msg


#: one unknown key in every section msk reads (and its sub-tables), with the dotted key and the close match
UNKNOWN_KEYS = [
    ("[periods]\nhots = 0.005\n", "periods.hots", "host"),
    ("[trajectory]\nP = 1.0\nD = 1.0\nPP = 1.0\n", "trajectory.PP", "P"),
    ("[cfc]\nP = 1.0\nD = 1.0\nDd = 1.0\n", "cfc.Dd", "D"),
    ("[cmv]\nP = 1.0\nPx = 1.0\n", "cmv.Px", "P"),
    ("[backstepping]\nKd = 1.0\nLamda1 = 1.0\n", "backstepping.Lamda1", "Lambda1"),
    ("[dsc]\nmu1 = 0.1\nmu2 = 0.1\nmu11 = 0.1\n", "dsc.mu11", "mu1"),
    ("[adaptive.joint_friction]\ngamma = 1.0\nsigma = 0.1\nbound = [-1.0, 1.0]\nsigmaa = 1.0\n",
     "adaptive.joint_friction.sigmaa", "sigma"),
    ("[adaptive.muscle_friction]\ngamma = 1.0\nsigma = 0.1\nbound = [0.0, 1.0]\nmu_maxx = 1.0\n",
     "adaptive.muscle_friction.mu_maxx", "mu_max"),
    ("[observer]\nh1 = 1.0\nh2 = 1.0\njoints = ['ball']\nmodes = 'hold'\n", "observer.modes", "mode"),
    ("[observer]\nh1 = 1.0\nh2 = 1.0\njoints = ['ball']\nlatency = { bal = 0.01 }\n",
     "observer.latency.bal", "ball"),
    ("[force_control]\nomga = 12.0\n", "force_control.omga", "omega"),
    ("[force_control.actuators.re25_gp22hp]\nzetta = 1.0\n", "force_control.actuators.re25_gp22hp.zetta",
     "zeta"),
    ("[force_control.actuators.re25_gp22h]\nzeta = 1.0\n", "force_control.actuators.re25_gp22h",
     "re25_gp22hp"),
    ("[force_control.muscles.m1]\npole = -100.0\n", "force_control.muscles.m1.pole", "pole3"),
    ("[force_control.muscles.m11]\nomega = 3.0\n", "force_control.muscles.m11", "m1"),
    ("[collect]\nhand_sped = 1.0\n", "collect.hand_sped", "hand_speed"),
    ("[trajectory]\nP = 1.0\nD = { bal = 1.0 }\n", "trajectory.D.bal", "ball"),
    ("[dsc]\nmu1 = { m1 = 0.1, m2 = 0.1, m3 = 0.1, m4 = 0.1, m55 = 0.1 }\nmu2 = 0.1\n", "dsc.mu1.m55", "m5"),
]


@pytest.mark.parametrize(("text", "key", "match"), UNKNOWN_KEYS)
def test_an_unknown_key_in_any_section_is_named(tmp_path, sphere5, text, key, match):
    f = write(tmp_path, text)
    with pytest.raises(InputError) as e:
        load_control_params(sphere5, f)
    msg = str(e.value)
    assert str(f) in msg and "unknown" in msg and key in msg, msg
    assert f"did you mean {match}?" in msg and "valid:" in msg, msg


@pytest.mark.parametrize(("text", "field"), [
    ("[force_control]\npole3 = 100.0\n", "force_control.pole3"),
    ("[force_control]\nomega = nan\n", "force_control.omega"),
    ("[force_control.muscles.m2]\nzeta = -1.0\n", "force_control.muscles.m2.zeta"),
    ("[force_control]\nactuators = 3\n", "force_control.actuators"),
    ("[collect]\nforce_omega = 0.0\n", "collect.force_omega"),
    ("[collect]\nhand_speed = inf\n", "collect.hand_speed"),
    ("[collect]\nhand_speed = true\n", "collect.hand_speed"),
    ("[cmv]\nP = -1.0\n", "cmv.P"),
    ("[cmv]\nD = 1.0\n", "cmv.D"),
    ("[force_distribution]\nsolver = 'cvxopt'\n", "force_distribution.solver"),
    ("[force_distribution]\nwarm_start = 1\n", "force_distribution.warm_start"),
    ("[force_distribution]\nsolvr = 'daqp'\n", "force_distribution.solvr"),
])
def test_new_sections_check_values(tmp_path, sphere5, text, field):
    f = write(tmp_path, text)
    with pytest.raises(DataFileError) as e:
        load_control_params(sphere5, f)
    assert str(f) in str(e.value) and field in str(e.value)


@pytest.mark.parametrize(("text", "field"), [
    ("[trajectory]\nP = 1.0\n", "trajectory.D"),
    ("[trajectory]\nP = -1.0\nD = 1.0\n", "trajectory.P"),
    ("[trajectory]\nP = [1.0, 2.0]\nD = 1.0\n", "trajectory.P"),
    ("[trajectory]\nP = 'x'\nD = 1.0\n", "trajectory.P"),
    ("[backstepping]\nKd = 1.0\nLamda1 = 1.0\n", "backstepping.Lamda1"),
    ("[adaptive.muscle_friction]\ngamma = 1.0\nsigma = 0.1\n", "adaptive.muscle_friction.bound"),
    ("[adaptive.joint_friction]\ngamma = 1.0\nsigma = 0.1\nbound = [0.1, -0.1]\n",
     "adaptive.joint_friction.bound"),
    ("[observer]\nh1 = 1.0\nh2 = 1.0\njoints = ['knee']\n", "observer.joints"),
    ("[periods]\nhost = 0.005\necu = 0.002\n", "periods.ecu"),
    ("[trajectory]\nP = 1.0\nD = { ball = 1.0, knee = 2.0 }\n", "trajectory.D.knee"),
    ("[dsc]\nmu1 = { m1 = 0.1 }\nmu2 = 0.1\n", "dsc.mu1"),
])
def test_errors_name_file_and_field(tmp_path, sphere5, text, field):
    f = write(tmp_path, text)
    with pytest.raises(DataFileError) as e:
        load_control_params(sphere5, f)
    assert str(f) in str(e.value) and field in str(e.value)


def test_invalid_toml_and_missing_file(tmp_path, sphere5):
    with pytest.raises(DataFileError, match="not valid TOML"):
        load_control_params(sphere5, write(tmp_path, "[trajectory\n"))
    with pytest.raises(InputError, match="not found"):
        load_control_params(sphere5, tmp_path / "nope.toml")


def test_overlays_merge_table_by_table(tmp_path, anthrob):
    top = write(tmp_path, "[backstepping]\nKd = 7.0\n[adaptive.muscle_friction]\nbound = [0.0, 5.0]\n",
                "small.toml")
    p = load_control_params(anthrob, overlays=[top])
    assert np.all(p.backstepping.Kd == 7.0) and np.all(p.backstepping.Lambda3 == 170.0)
    np.testing.assert_allclose(p.muscle_friction.upper, 5.0)  # bound replaced bound_fraction


def test_overrides(sphere5):
    p = load_control_params(sphere5)
    q = p.with_overrides(Kd=10, Lambda2="20", **{"trajectory.D": "[1, 2, 3]", "joint_friction_sigma": 0.5})
    np.testing.assert_array_equal(q.backstepping.Kd, 10.0)
    np.testing.assert_array_equal(q.backstepping.Lambda2, 20.0)
    np.testing.assert_array_equal(q.trajectory.D, [1, 2, 3])
    np.testing.assert_array_equal(q.joint_friction.sigma, 0.5)
    np.testing.assert_array_equal(q.backstepping.Lambda1, p.backstepping.Lambda1)  # the rest unchanged
    np.testing.assert_array_equal(p.backstepping.Kd, 2.0)  # the original is untouched
    assert q.overrides["backstepping.Kd"] == 10
    # chained overrides keep the earlier ones
    assert np.all(q.with_overrides(mu1=0.02).backstepping.Kd == 10.0)
    # a section the file lacks can be created by giving all of it
    c = p.with_overrides(**{"cfc.P": 600, "cfc.D": "30"})
    assert np.all(c.cfc.P == 600) and np.all(c.cfc.D == 30)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"Kd": -1}, "backstepping.Kd"),
    ({"Kd": "abc"}, "Kd"),
    ({"Lambda2": "[1, 2]"}, "5"),
    ({"P": 1}, "ambiguous"),
    ({"Kx": 1}, "unknown control parameter 'Kx'"),
    ({"cfc.P": 1}, "cfc.D"),
])
def test_bad_overrides(sphere5, tmp_path, kwargs, match):
    p = load_control_params(sphere5, _without_cfc(sphere5, tmp_path))
    with pytest.raises(InputError, match=match):
        p.with_overrides(**kwargs)


def test_parse_overrides_and_keys():
    assert parse_overrides(["Kd=10", " cfc.P = 500 "]) == {"Kd": "10", "cfc.P": "500"}
    with pytest.raises(InputError):
        parse_overrides(["Kd"])
    assert resolve_override_key("muscle_friction_bound_fraction") == ("muscle_friction", "bound_fraction")
    assert resolve_override_key("adaptive.joint_friction.gamma") == ("joint_friction", "gamma")


def _without_cfc(robot, tmp_path):
    """A copy of the robot's control.toml without its [cfc] section."""
    import re

    text = robot.file("control.toml").read_text()
    path = tmp_path / "control.toml"
    path.write_text(re.sub(r"\n\[cfc\][^\[]*", "\n", text))
    return path


def test_require_names_the_missing_section(sphere5, tmp_path):
    p = load_control_params(sphere5, _without_cfc(sphere5, tmp_path))
    assert p.require("dsc") is p.dsc
    with pytest.raises(InputError, match=r"\[cfc\]"):
        p.require("cfc")
    with pytest.raises(MskError):
        p.require("nonsense")


@pytest.mark.parametrize(("section", "words"), [
    ("backsteping", ["unknown section [backsteping]", "did you mean [backstepping]?"]),
    ("period", ["unknown section [period]", "did you mean [periods]?"]),
])
def test_msk_run_rejects_a_misspelt_section(run_msk, tmp_path, sphere5, section, words):
    """Through the CLI: exit 2, one message naming the file and the section, nothing on stdout."""
    text = sphere5.file("control.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("[backstepping]", f"[{section}]") if section == "backsteping"
                   else text.replace("[periods]", f"[{section}]"))
    code, out, err = run_msk("run", "-c", "dsc", "-r", "sphere5", "--jacobian", "geometric", "--control", str(bad),
                             "-o", str(tmp_path / "run.parquet"))
    msg = " ".join(err.split())
    assert code == 2 and out == "" and err.count("error:") == 1, err
    assert str(bad) in msg and "valid:" in msg
    for w in words:
        assert w in msg, msg
    assert not (tmp_path / "run.parquet").exists()


def test_msk_tune_force_and_collect_read_the_same_file(run_msk, tmp_path, sphere5):
    """tune-force reads control.toml through the same reader: a typo in [force_control] is exit 2."""
    import shutil

    robot_dir = tmp_path / "sphere5"
    shutil.copytree(sphere5.file("robot.toml").parent, robot_dir)
    ctl = robot_dir / "control.toml"
    ctl.write_text(ctl.read_text().replace("position_omega = 100.0", "position_omga = 100.0"))
    code, out, err = run_msk("tune-force", "--robot", str(robot_dir), "-m", "m1", "--json")
    msg = " ".join(err.split())
    assert code == 2 and out == "" and "force_control.position_omga" in msg and "did you mean position_omega?" in msg
    ctl.write_text(ctl.read_text().replace("position_omga", "position_omega").replace("hand_speed", "hand_sped"))
    code, _, err = run_msk("collect", "--robot", str(robot_dir), "--duration", "0.1", "-o", str(tmp_path / "s.parquet"))
    msg = " ".join(err.split())
    assert code == 2 and "collect.hand_sped" in msg and "did you mean hand_speed?" in msg, err


def test_force_distribution_solver_and_default(tmp_path, sphere5):
    from msk.io.control_toml import DEFAULT_FORCE_SOLVER, ForceDistributionSettings

    assert load_control_params(sphere5).force_distribution == ForceDistributionSettings(DEFAULT_FORCE_SOLVER, False)
    for solver in ("quadprog", "daqp", "proxsuite"):
        f = write(tmp_path, f"[force_distribution]\nsolver = '{solver}'\nwarm_start = true\n")
        assert load_control_params(sphere5, f).force_distribution == ForceDistributionSettings(solver, True)
