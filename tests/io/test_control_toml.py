"""Contracts of msk.io.control_toml: typed, expanded control.toml; overrides; errors naming file and field."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from msk.core.errors import DataFileError, InputError, MskError
from msk.io.control_toml import load_control_params, parse_overrides, resolve_override_key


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


def test_unknown_sections_pass_through(tmp_path, sphere5):
    f = write(tmp_path, "[force_control]\npoles = [0.9, 0.8]\n[trajectory]\nP = 1.0\nD = 2.0\n")
    p = load_control_params(sphere5, f)
    assert p.extra["force_control"] == {"poles": [0.9, 0.8]}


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
