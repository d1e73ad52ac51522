"""Odd but legal muscle names: whatever `msk robot check` accepts gives a DBC that cantools loads (unique
message names) and a C header that compiles (`cc -fsyntax-only`, skipped without a C compiler)."""

from __future__ import annotations

import dataclasses
import re
import shutil
import subprocess

import hypothesis.strategies as st
import pytest
from fuzz_support import SPHERE5, check_cli, copy_dir, fuzz_pair, scratch

#: Printable ASCII and a few hostile characters (quotes, backslash, newline, non-ASCII, comment markers).
_ALPHABET = st.sampled_from(list("abcXYZ019_.-+*/#%&()[]{}<>=!?@$^|~,;:`") + ['"', "'", "\\", "\n", " ", "\u00fc",
                                                                              "\t", "*/", "/*", "??="])
_ANY = st.lists(_ALPHABET, min_size=0, max_size=6).map("".join)
#: Names robot check should accept: printable ASCII without quotes, backslash or whitespace.
_LEGAL = st.lists(st.sampled_from(list("abcXYZ019_.-+*/#%&()[]{}<>=!?@$^|~,;:`") + ["*/", "/*", "??="]),
                  min_size=1, max_size=6).map("".join)
_NAME = st.one_of(_LEGAL, _LEGAL, _LEGAL, _ANY)
_CC = shutil.which("cc")


@pytest.fixture(scope="module")
def sphere5_gains():  # type: ignore[no-untyped-def]
    """A GainSet of sphere5 (designed once): renamed per example for the C header."""
    from msk.control.gains import design_robot, gain_set
    from msk.model.robot import load_robot

    r = load_robot("sphere5")
    return gain_set(r, design_robot(r, r.muscle_names), source="test")


def _c_header(gains, robot) -> str:  # type: ignore[no-untyped-def]
    try:
        from msk.ecu.c_header import c_header
    except ImportError:  # before the C header moved to msk.ecu
        from msk.control.gains import c_header
    return c_header(gains, robot)


@fuzz_pair(15, names=st.lists(_NAME, min_size=5, max_size=5))
def _names(run_msk, monkeypatch, sphere5_gains, names):  # type: ignore[no-untyped-def]
    with scratch() as tmp:
        d = copy_dir(SPHERE5, tmp / "s5")
        text = (d / "robot.toml").read_text()
        for i, n in enumerate(names):
            lit = '"' + n.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n").replace("\t", "\\t") + '"'
            text, k = re.subn(rf'name = "m{i + 1}"', lambda _m, lit=lit: f"name = {lit}", text, count=1)
            assert k == 1
        (d / "robot.toml").write_text(text)
        code, _, err = check_cli(run_msk, ["robot", "check", d / "robot.toml"], [d], tmp)
        if code != 0:
            assert code == 2 and "name" in err
            return
        import cantools

        from msk.model.robot import load_robot

        code, _, err = check_cli(run_msk, ["deploy", "dbc", "-r", d / "robot.toml", "-o", tmp / "r.dbc"], [d], tmp)
        assert code == 0, err
        db = cantools.database.load_file(str(tmp / "r.dbc"))
        msg_names = [m.name for m in db.messages]
        assert len(msg_names) == len(set(msg_names)), msg_names
        _check_c_header(load_robot(d / "robot.toml"), sphere5_gains, tmp)


test_names, test_names_slow = _names


def _check_c_header(robot, sphere5_gains, tmp):  # type: ignore[no-untyped-def]
    """The C header of sphere5's gains under ``robot``'s muscle names compiles (where a C compiler is)."""
    gains = dataclasses.replace(sphere5_gains, muscles=tuple(
        dataclasses.replace(g, name=n) for g, n in zip(sphere5_gains.muscles, robot.muscle_names, strict=True)))
    header = tmp / "gains.h"
    header.write_text(_c_header(gains, robot))
    if _CC is not None:
        res = subprocess.run([_CC, "-fsyntax-only", "-Werror", "-x", "c", str(header)], capture_output=True,
                             text=True)
        assert res.returncode == 0, res.stderr + header.read_text()


def test_legal_odd_names_compile(run_msk, tmp_path, sphere5_gains):  # type: ignore[no-untyped-def]
    """A fixed case that must pass: names with dots, dashes, plus and C comment characters."""
    d = copy_dir(SPHERE5, tmp_path / "s5")
    text = (d / "robot.toml").read_text()
    for i, n in enumerate(["m.1", "m-2", "m+3", "m*/4", "m/*5"]):
        text = text.replace(f'name = "m{i + 1}"', f'name = "{n}"', 1)
    (d / "robot.toml").write_text(text)
    code, _, err = run_msk("robot", "check", str(d / "robot.toml"))
    assert code == 0, err
    from msk.model.robot import load_robot

    _check_c_header(load_robot(d / "robot.toml"), sphere5_gains, tmp_path)
