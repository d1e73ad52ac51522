"""Fuzz robot.toml and the skeleton files: mutations of sphere5 and hopper2 keep the CLI contract, and a robot
that `msk robot check` accepts also makes a DBC that cantools loads."""

from __future__ import annotations

from pathlib import Path

import hypothesis.strategies as st
from fuzz_support import HOPPER2, SPHERE5, check_cli, copy_dir, fuzz_pair, mutated_toml, mutated_xml, scratch

_TEXTS = {name: (d / "robot.toml").read_text() for name, d in (("sphere5", SPHERE5), ("hopper2", HOPPER2))}
_SKELETONS = {"sphere5": "sphere5.xml", "hopper2": "hopper2.xml"}
_XML = {name: ((SPHERE5 if name == "sphere5" else HOPPER2) / f).read_text() for name, f in _SKELETONS.items()}


def _robot(tmp: Path, name: str, toml: bytes | None = None, xml: bytes | None = None) -> Path:
    d = copy_dir(SPHERE5 if name == "sphere5" else HOPPER2, tmp / name)
    if toml is not None:
        (d / "robot.toml").write_bytes(toml)
    if xml is not None:
        (d / _SKELETONS[name]).write_bytes(xml)
    return d


def _check_and_dbc(run_msk, d: Path, tmp: Path) -> None:  # type: ignore[no-untyped-def]
    code, _, _ = check_cli(run_msk, ["robot", "check", d / "robot.toml"], [d], tmp)
    if code == 0:  # what robot check accepts, deploy dbc must turn into a DBC that cantools loads
        import cantools

        code, _, err = check_cli(run_msk, ["deploy", "dbc", "-r", d / "robot.toml", "-o", tmp / "r.dbc"], [d], tmp)
        assert code == 0, err
        db = cantools.database.load_file(str(tmp / "r.dbc"))
        names = [m.name for m in db.messages]
        assert len(names) == len(set(names))


robot_name = st.sampled_from(sorted(_TEXTS))


@st.composite
def _toml_case(draw):  # type: ignore[no-untyped-def]
    name = draw(robot_name)
    return name, draw(mutated_toml(_TEXTS[name]))


@st.composite
def _xml_case(draw):  # type: ignore[no-untyped-def]
    name = draw(robot_name)
    return name, draw(mutated_xml(_XML[name]))


@fuzz_pair(15, case=_toml_case())
def _robot_toml(run_msk, monkeypatch, case):  # type: ignore[no-untyped-def]
    name, data = case
    with scratch() as tmp:
        _check_and_dbc(run_msk, _robot(tmp, name, toml=data), tmp)


test_robot_toml, test_robot_toml_slow = _robot_toml


@fuzz_pair(12, case=_xml_case())
def _skeleton(run_msk, monkeypatch, case):  # type: ignore[no-untyped-def]
    name, data = case
    with scratch() as tmp:
        _check_and_dbc(run_msk, _robot(tmp, name, xml=data), tmp)


test_skeleton, test_skeleton_slow = _skeleton
