"""Fuzz the Parquet inputs: a sphere5 session (msk fit-jacobian) and a run log (msk report), each with one
mutation of its rows, columns, metadata or bytes."""

from __future__ import annotations

import pytest
from fuzz_support import check_cli, fuzz_pair, mutated_parquet, scratch

TINY = """name = "tiny"
duration = 0.1
[[poses]]
t = 0.0
ball = { axis = [1.0, 0.0, 0.0], angle = 0.1 }
"""


@pytest.fixture(scope="module")
def logs(tmp_path_factory):  # type: ignore[no-untyped-def]
    """A 2 s sphere5 session and a 0.1 s sphere5 run log, made once."""
    from msk.app.collect import record_session
    from msk.app.run import RunConfig, execute_run
    from msk.model.robot import load_robot
    from msk.sim.backend import SimBackend

    d = tmp_path_factory.mktemp("logs")
    r = load_robot("sphere5")
    record_session(SimBackend(r), d / "s.parquet", 2.0, 50.0, 2.0, "sim")
    (d / "tiny.toml").write_text(TINY)
    execute_run(RunConfig(robot="sphere5", jacobian="geometric", trajectory=str(d / "tiny.toml"),
                          output=str(d / "run.parquet")))
    return d


@fuzz_pair(15, data=__import__("hypothesis").strategies.data())
def _session(run_msk, monkeypatch, logs, data):  # type: ignore[no-untyped-def]
    blob = data.draw(mutated_parquet(logs / "s.parquet"))
    with scratch() as tmp:
        s = tmp / "s.parquet"
        s.write_bytes(blob)
        check_cli(run_msk, ["fit-jacobian", s, "-r", "sphere5", "-o", tmp / "model", "--epochs", "1",
                            "--no-plots"], [s], tmp)


test_session, test_session_slow = _session


@fuzz_pair(15, data=__import__("hypothesis").strategies.data())
def _run_log(run_msk, monkeypatch, logs, data):  # type: ignore[no-untyped-def]
    blob = data.draw(mutated_parquet(logs / "run.parquet"))
    with scratch() as tmp:
        log = tmp / "run.parquet"
        log.write_bytes(blob)
        check_cli(run_msk, ["report", log, "--json"], [log], tmp)


test_run_log, test_run_log_slow = _run_log
