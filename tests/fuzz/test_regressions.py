"""Regression tests of the fuzz pass (/work/notes/fuzz.md, classes 1, 3, 4, 5 and 6): each bad input exits 2
with one message naming what is wrong (no traceback)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from fuzz_support import HOPPER2, ROOT, SPHERE5, check_cli

ARM2 = ROOT / "docs" / "examples" / "arm2"
SHORT = ROOT / "tests" / "data" / "sphere5_short.toml"
GARBAGE = bytes(range(256)) * 4


def _variant(tmp: Path, src: Path, file: str, old: str | tuple[str, ...] | None,
             new: str | bytes | tuple[str, ...]) -> Path:
    d = tmp / "v"
    shutil.copytree(src, d, ignore=shutil.ignore_patterns("*.png"))
    p = d / file
    if isinstance(new, bytes):
        p.write_bytes(new)
    else:
        text = p.read_text()
        olds, news = (old, new) if isinstance(old, tuple) else ((old,), (new,))
        for o, n in zip(olds, news, strict=True):
            assert o is not None and text.count(o) >= 1, (file, o)
            text = text.replace(o, n, 1)
        p.write_text(text)
    return d / "robot.toml"


# (id, robot source, file, old, new, word expected in the message)
ROBOT_CASES = [
    ("A1", SPHERE5, "robot.toml", None, GARBAGE, "binary"),
    ("A3", SPHERE5, "robot.toml", None, b"\xff\xfe" + (SPHERE5 / "robot.toml").read_bytes(), "UTF-8"),
    ("E1", SPHERE5, "robot.toml", "point = [0.0, 0.01", "point = [nan, 0.01", "finite"),
    ("E4", SPHERE5, "robot.toml", 'name = "sphere5"', 'name = "sphere5"\nbogus = 1', "bogus"),
    ("E5", SPHERE5, "robot.toml", 'name = "sphere5"', 'name = "sphere5"\n[bogus_section]\nx = 1\n[x]', "bogus"),
    ("E6", SPHERE5, "robot.toml", "spindle_radius", "spindle_radiuss", "did you mean"),
    ("E18", SPHERE5, "robot.toml", "node = 1,", "node = 0,", "1..63"),
    ("E19", SPHERE5, "robot.toml", "node = 1,", "node = 64,", "1..63"),
    ("E26", SPHERE5, "robot.toml", 'name = "m1"', 'name = ""', "empty"),
    ("E23", SPHERE5, "robot.toml", 'name = "m1"', 'name = "m\\"1"', None),  # legal: escaped in C, _ in DBC
    ("E24", SPHERE5, "robot.toml", 'name = "m1"', 'name = "m\u00fc"', None),
    ("E25", SPHERE5, "robot.toml", ('name = "m1"', 'name = "m2"'), ('name = "m.1"', 'name = "m_1"'),
     "same identifier"),
    ("E25b", SPHERE5, "robot.toml", 'name = "m1"', 'name = "m_1"', None),  # no collision alone
    ("E38", SPHERE5, "robot.toml", 'description = "', 'description = "a\\nb', "one line"),
    ("E39", SPHERE5, "robot.toml", 'name = "m1"', 'name = "m1\\n#error x"', "newline"),
    ("G1", SPHERE5, "sphere5.xml", 'mass="', 'mass="-', "mass"),
    ("G5", SPHERE5, "sphere5.xml", 'mass="1.0"', 'mass="0"', "mass"),
    ("G12", SPHERE5, "sphere5.xml", 'diaginertia="', 'diaginertia="1 1 100" x="', "triangle"),
    ("G13", SPHERE5, "sphere5.xml", "<worldbody>", '<option gravity="0 0 nan"/>\n<worldbody>', "gravity"),
    ("G7", HOPPER2, "hopper2.xml", 'axis="0 1 0"', 'axis="0 0 0"', "axis"),
    ("G8", HOPPER2, "hopper2.xml", 'axis="0 1 0"', 'axis="nan 1 0"', "axis"),
    ("G9", HOPPER2, "hopper2.xml", 'range="-2.0 0.05"', 'range="0.05 -2.0"', "range"),
    ("U1", ARM2, "arm2.urdf", '<mass value="', '<mass value="-', "mass"),
    ("U4", ARM2, "arm2.urdf", '<axis xyz="', '<axis xyz="0 0 0" x="', "axis"),
    ("U8", ARM2, "arm2.urdf", '<mass value="', '<mass value="abc" x="', "mass"),
]


@pytest.mark.parametrize("case", ROBOT_CASES, ids=[c[0] for c in ROBOT_CASES])
def test_robot_description(run_msk, tmp_path, case):  # type: ignore[no-untyped-def]
    _, src, file, old, new, word = case
    robot = _variant(tmp_path, src, file, old, new)
    for cmd in (["robot", "check", robot], ["deploy", "bus-load", "-r", robot]):
        code, _, err = check_cli(run_msk, cmd, [robot.parent], tmp_path)
        if word is None:
            assert code == 0, err
        else:
            assert code == 2, err
            assert word.lower() in err.lower(), err
            assert len(err.strip().splitlines()) <= 3, err  # one message (rich may wrap it)


# (id, args after `msk`, word); files: SHORT, a garbage file G, a non-existing dir
R = ["run", "-r", "sphere5", "--jacobian", "geometric", "-t", str(SHORT), "-o", "r.parquet"]
C = ["collect", "-r", "sphere5", "-o", "s.parquet"]
OPTION_CASES = [
    ("A5", R + ["--control", "G"], "binary"),
    ("A6", ["tune-force", "-r", "sphere5", "--control", "G"], "binary"),
    ("A7", R + ["--gains", "G"], "binary"),
    ("A9", ["run", "-r", "sphere5", "--jacobian", "geometric", "-t", "G"], "binary"),
    ("B1", R + ["--seed", "-1"], "--seed"),
    ("B2", C + ["--duration", "1", "--seed", "-1"], "--seed"),
    ("B3", C + ["--duration", "inf"], "--duration"),
    ("B3b", C + ["--duration", "1e9"], "--yes"),
    ("B7", C + ["--duration", "1", "--force", "nan"], "--force"),
    ("B10", C + ["--duration", "1", "--force-band", "nan"], "--force-band"),
    ("B11", C + ["--duration", "1", "--force-band", "0"], "--force-band"),
    ("B18", R + ["--max-error", "nan"], "--max-error"),
    ("B19", R + ["--max-error", "-1"], "--max-error"),
    ("B20", R + ["--max-error", "0"], "--max-error"),
    ("N24", R + ["--max-error", "inf"], "--max-error"),
    ("B23", R + ["--repeat", "100000000000"], "--yes"),
    ("C1", ["tune-force", "-r", "sphere5", "--plot", "steps.xyz"], "--plot"),
    ("C2", ["tune-force", "-r", "sphere5", "--plot", "nodir/steps.png"], "does not exist"),
    ("I1", R + ["--inject", "heartbeat-loss@nan"], "--inject"),
    ("I2", R + ["--inject", "heartbeat-loss@100"], "end"),
    ("I3", R + ["--inject", "heartbeat-loss@-1"], "--inject"),
    ("I9", R + ["--inject", "heartbeat-loss@inf"], "--inject"),
    ("N27", R + ["--inject", "heartbeat-loss@0.5", "--inject", "heartbeat-loss@0.5"], "twice"),
    ("K8", R + ["--target", "can", "--emulate-ecus", "--bitrate", "0"], "--bitrate"),
    ("K9", R + ["--target", "can", "--emulate-ecus", "--bitrate", "-5"], "--bitrate"),
    ("N17", C + ["--duration", "1", "--target", "can", "--emulate-ecus", "--bitrate", "1"], "--bitrate"),
    ("L1", ["deploy", "bus-load", "-r", "sphere5", "--rate", "inf"], "--rate"),
    ("L7", ["deploy", "bus-load", "-r", "sphere5", "--bitrate", "inf"], "--bitrate"),
    ("L10", ["deploy", "bus-load", "-r", "sphere5", "--muscles", "3000"], "--muscles"),
    ("L18", ["deploy", "bus-load", "-r", "sphere5", "--rate", "1e-9"], "--rate"),
    ("N14", C + ["--duration", "0.001"], "no sample"),
    ("N15", C + ["--duration", "1e-300"], "no sample"),
    ("J1", ["fit-jacobian", "S", "-r", "sphere5", "-o", "m", "--force-band", "nan"], "--force-band"),
    ("J7", ["fit-jacobian", "S", "-r", "sphere5", "-o", "m", "--seed", "-1"], "--seed"),
    ("J13", ["fit-jacobian", "S", "-r", "sphere5", "-o", "m", "--ensemble", "0"], "--ensemble"),
    ("J16", ["fit-jacobian", "S", "-r", "sphere5", "-o", "m", "--block", "0"], "--block"),
    ("J17", ["fit-jacobian", "S", "-r", "sphere5", "-o", "m", "--block", "nan"], "--block"),
    ("J19", ["fit-jacobian", "S", "-r", "sphere5", "-o", "m", "--max-rmse", "nan"], "--max-rmse"),
    ("J24", ["fit-jacobian", "S", "-r", "sphere5", "-o", "m", "--block", "inf"], "--block"),
    ("J22", ["fit-jacobian", "S", "S", "-r", "sphere5", "-o", "m"], "twice"),
    ("T1", ["run", "-r", "sphere5", "--jacobian", "geometric", "-t", "T1"], "--yes"),
    ("T5", ["run", "-r", "sphere5", "--jacobian", "geometric", "-t", "T5"], "--yes"),
    ("T12", ["run", "-r", "sphere5", "--jacobian", "geometric", "-t", "T12"], "cone"),
    ("T17", ["run", "-r", "sphere5", "--jacobian", "geometric", "-t", "T17"], "angle"),
]


@pytest.fixture(scope="module")
def session(tmp_path_factory):  # type: ignore[no-untyped-def]
    from msk.app.collect import record_session
    from msk.model.robot import load_robot
    from msk.sim.backend import SimBackend

    p = tmp_path_factory.mktemp("sess") / "s.parquet"
    record_session(SimBackend(load_robot("sphere5")), p, 1.0, 50.0, 2.0, "sim")
    return p


@pytest.mark.parametrize("case", OPTION_CASES, ids=[c[0] for c in OPTION_CASES])
def test_options(run_msk, tmp_path, monkeypatch, session, case):  # type: ignore[no-untyped-def]
    _, args, word = case
    monkeypatch.chdir(tmp_path)
    (tmp_path / "G").write_bytes(GARBAGE)
    shutil.copy(session, tmp_path / "S")
    short = SHORT.read_text()
    for name, (old, new) in {"T1": ("duration = 2.0", "duration = 1e9"),
                             "T5": ("repetitions = 1", "repetitions = 100000000"),
                             "T12": ("angle = 0.35", "angle = 3.0"),
                             "T17": ("angle = 0.35", "angle = 1e300")}.items():
        (tmp_path / name).write_text(short.replace(old, new))
    inputs = [tmp_path / n for n in ("G", "S", "T1", "T5", "T12", "T17")]
    code, out, err = check_cli(run_msk, args, inputs, tmp_path)
    assert code == 2, err
    assert word.lower() in err.lower(), err
    assert not (tmp_path / "s.parquet").exists() and not (tmp_path / "r.parquet").exists()


def test_debug_keeps_exit_2_and_shows_the_traceback(run_msk):  # type: ignore[no-untyped-def]
    code, _, err = run_msk("--debug", "robot", "check", "nosuch")
    assert code == 2
    assert "Traceback" in err and "unknown robot" in err


def test_force_load_is_filled_from_row_0(tmp_path):  # type: ignore[no-untyped-def]
    """N-fl / K1: the sim knows the load-end force from the first row on."""
    import numpy as np
    import pyarrow.parquet as pq

    from msk.app.run import RunConfig, execute_run

    traj = tmp_path / "t.toml"
    traj.write_text(SHORT.read_text().replace("duration = 2.0", "duration = 0.1"))
    execute_run(RunConfig(robot="sphere5", jacobian="geometric", trajectory=str(traj),
                          output=str(tmp_path / "r.parquet")))
    df = pq.read_table(str(tmp_path / "r.parquet")).to_pandas()
    cols = [c for c in df.columns if c.startswith("force_load.")]
    assert cols and np.isfinite(df[cols].to_numpy()).all()
