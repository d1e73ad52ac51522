"""Fuzz what `msk run` reads besides robot.toml: control.toml, gains.toml (msk tune-force) and the trajectory
file, each mutated from a valid sphere5 document, and the fitted-model directory (anthrob's shipped model)."""

from __future__ import annotations

import json
import shutil

import hypothesis.strategies as st
import pytest
from fuzz_support import ANTHROB, SPHERE5, check_cli, copy_dir, fuzz_pair, mutated_toml, scratch

#: A 0.05 s trajectory: a run costs little more than loading its inputs.
TINY = """name = "tiny"
duration = 0.05
repetitions = 1
[start]
ball = { axis = [0.0, 0.0, 1.0], angle = 0.0 }
[[poses]]
t = 0.0
ball = { axis = [1.0, 0.0, 0.0], angle = 0.1 }
"""
TINY_ANTHROB = """name = "tiny"
duration = 0.02
[[poses]]
t = 0.0
elbow = 0.3
"""


@pytest.fixture(scope="module")
def sphere5_gains_toml(tmp_path_factory) -> str:  # type: ignore[no-untyped-def]
    from msk.control.gains import design_robot, gain_set
    from msk.io.gains_toml import write_gains
    from msk.model.robot import load_robot

    r = load_robot("sphere5")
    designs = design_robot(r, r.muscle_names)
    p = tmp_path_factory.mktemp("gains") / "gains.toml"
    write_gains(p, gain_set(r, designs, source="test"), r)
    return p.read_text()


_CONTROL = (SPHERE5 / "control.toml").read_text()
which = st.sampled_from(["control", "gains", "trajectory"])


@st.composite
def _case(draw):  # type: ignore[no-untyped-def]
    w = draw(which)
    return w, draw(st.data())


@fuzz_pair(6, case=_case())
def _run_inputs(run_msk, monkeypatch, sphere5_gains_toml, case):  # type: ignore[no-untyped-def]
    w, data = case
    source = {"control": _CONTROL, "gains": sphere5_gains_toml, "trajectory": TINY}[w]
    mutated = data.draw(mutated_toml(source))
    with scratch() as tmp:
        d = copy_dir(SPHERE5, tmp / "s5")
        files = {"control": tmp / "c.toml", "gains": tmp / "g.toml", "trajectory": tmp / "tiny.toml"}
        files["control"].write_text(_CONTROL)
        files["gains"].write_text(sphere5_gains_toml)
        files["trajectory"].write_text(TINY)
        files[w].write_bytes(mutated)
        args = ["run", "-r", d / "robot.toml", "--jacobian", "geometric", "-t", files["trajectory"],
                "--control", files["control"], "--gains", files["gains"], "-o", tmp / "run.parquet", "--json"]
        check_cli(run_msk, args, [d, *files.values()], tmp)


test_run_inputs, test_run_inputs_slow = _run_inputs

_META = json.loads((ANTHROB / "model" / "metadata.json").read_text())


@st.composite
def _model_case(draw):  # type: ignore[no-untyped-def]
    kind = draw(st.sampled_from(["binary", "json_garbage", "drop", "muscles", "robot", "schema", "weights"]))
    meta = json.loads(json.dumps(_META))
    if kind == "binary":
        return kind, draw(st.binary(min_size=1, max_size=200))
    if kind == "json_garbage":
        return kind, json.dumps(_META)[: draw(st.integers(0, 200))].encode()
    if kind == "drop":
        del meta[draw(st.sampled_from(sorted(meta)))]
    elif kind == "muscles":
        names = list(meta["muscles"])
        how = draw(st.sampled_from(["rename", "swap", "drop", "type"]))
        if how == "rename":
            names[0] = names[0] + "_x"
        elif how == "swap":
            names[0], names[1] = names[1], names[0]
        elif how == "drop":
            names = names[:-1]
        meta["muscles"] = names if how != "type" else "m1"
    elif kind == "robot":
        meta["robot"] = draw(st.sampled_from(["sphere5", "", 3]))
    elif kind == "schema":
        meta["schema"] = draw(st.sampled_from(["muscle-model/9", None, 1]))
    return kind, json.dumps(meta).encode()


@fuzz_pair(6, case=_model_case())
def _model_dir(run_msk, monkeypatch, case):  # type: ignore[no-untyped-def]
    kind, data = case
    with scratch() as tmp:
        model = tmp / "model"
        shutil.copytree(ANTHROB / "model", model, ignore=shutil.ignore_patterns("*.png"))
        if kind == "weights":
            (model / "model.npz").write_bytes(data)
        else:
            (model / "metadata.json").write_bytes(data)
        traj = tmp / "tiny.toml"
        traj.write_text(TINY_ANTHROB)
        args = ["run", "-r", "anthrob", "--jacobian", model, "-t", traj, "-o", tmp / "run.parquet"]
        code, _, err = check_cli(run_msk, args, [model, traj], tmp)
        if kind != "drop":  # a dropped record key (created, metrics, ...) may leave a usable model
            assert code == 2, err  # every other mutation breaks the model or its match with the robot


test_model_dir, test_model_dir_slow = _model_dir
