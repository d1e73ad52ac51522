"""Contracts of msk.io.gains_toml: the gains/1 file, written with tomli-w, read back exactly."""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest
import tomli_w

from msk.core.errors import DataFileError
from msk.ecu.gainset import GainSet
from msk.io.gains_toml import HEADER, SCHEMA, gains_toml, load_gains, write_gains
from msk.model import load_robot


def _same(a: GainSet, b: GainSet) -> None:
    assert (a.robot, a.period) == (b.robot, b.period)
    for x, y in zip(a.muscles, b.muscles, strict=True):
        for f in dataclasses.fields(x):
            u, v = getattr(x, f.name), getattr(y, f.name)
            if isinstance(u, np.ndarray):
                np.testing.assert_array_equal(u, v)          # bit for bit: numbers at full precision
            elif isinstance(u, float) and np.isnan(u):
                assert np.isnan(v)
            else:
                assert u == v, f.name


def test_shipped_anthrob_gains_load_and_round_trip_exactly(tmp_path, anthrob):
    shipped = anthrob.file("gains.toml")
    g = load_gains(shipped, anthrob)
    assert len(g.muscles) == len(anthrob.muscles) and g.period == 1e-3
    out = write_gains(tmp_path / "gains.toml", g, anthrob)
    again = load_gains(out, anthrob)
    _same(g, again)
    # the written document holds what the shipped one holds (apart from the creation time and step figures)
    a = tomllib.loads(shipped.read_text())
    b = tomllib.loads(out.read_text())
    for doc in (a, b):
        doc.pop("created")
        for m in doc["muscles"]:
            for k in ("step", "pd_step", "step_small", "pd_step_small"):
                m.pop(k, None)
    assert a == b


def test_written_file_has_header_schema_and_steps(tmp_path, sphere5):
    from msk.control.gains import default_gains, design_robot, gain_set, step_figures

    designs = design_robot(sphere5, ["m1", "m2", "m3", "m4", "m5"])
    g = gain_set(sphere5, designs)
    text = gains_toml(g, sphere5, step_figures(designs))
    assert text.startswith(HEADER)
    doc = tomllib.loads(text)
    assert doc["schema"] == SCHEMA == "gains/1" and doc["robot"] == "sphere5"
    m1 = doc["muscles"][0]
    assert set(m1["step"]) >= {"rise_time", "overshoot"} and "pd_step_small" in m1
    assert m1["ecu"] == {"node": sphere5.muscle("m1").ecu_node, "channel": sphere5.muscle("m1").ecu_channel}
    path = tmp_path / "g.toml"
    path.write_text(text)
    _same(load_gains(path, sphere5), g)
    _same(default_gains(sphere5), g)


@pytest.mark.parametrize("name", ['tri"ceps', "m.1", "a b", "back\\slash", "é"])
def test_names_with_quotes_and_dots_load_back(tmp_path, sphere5, name):
    """tomli-w quotes what needs quoting (the hand-written writer did not)."""
    import shutil

    robot_dir = tmp_path / "r"
    shutil.copytree(sphere5.file("robot.toml").parent, robot_dir)
    toml = robot_dir / "robot.toml"
    toml.write_text(toml.read_text().replace('"m1"', _toml_str(name)).replace("[muscles.m1]",
                                                                               f"[muscles.{_toml_str(name)}]"))
    robot = load_robot(str(toml))
    assert name in robot.muscle_names, robot.muscle_names
    g = load_gains(write_gains(tmp_path / "g.toml", _gains_of(robot, sphere5), robot), robot)
    assert g.muscles[robot.muscle_names.index(name)].name == name


def _toml_str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _gains_of(robot, sphere5) -> GainSet:
    """sphere5's shipped-default gains renamed to ``robot``'s muscle names."""
    from msk.control.gains import default_gains

    g = default_gains(sphere5)
    muscles = tuple(dataclasses.replace(m, name=n) for m, n in zip(g.muscles, robot.muscle_names, strict=True))
    return dataclasses.replace(g, robot=robot.name, muscles=muscles)


def test_bad_numbers_name_the_field(tmp_path, anthrob):
    doc = tomllib.loads(anthrob.file("gains.toml").read_text())
    bad = tmp_path / "bad.toml"

    def write(change):
        d = tomllib.loads(anthrob.file("gains.toml").read_text())
        change(d["muscles"][0])
        bad.write_text(tomli_w.dumps(d))

    assert doc["muscles"][0]["name"] == "anterior_deltoid"
    write(lambda m: m.update(V=float("nan")))
    with pytest.raises(DataFileError, match=r"muscles\[0\] \(anterior_deltoid\)\.V: must be finite"):
        load_gains(bad, anthrob)
    write(lambda m: m["k"].__setitem__(0, True))
    with pytest.raises(DataFileError, match=r"\.k\[0\]: expected a number"):
        load_gains(bad, anthrob)
    write(lambda m: m["pd"].pop("kd"))
    with pytest.raises(DataFileError, match=r"\(anterior_deltoid\)\.pd: missing 'kd'"):
        load_gains(bad, anthrob)
