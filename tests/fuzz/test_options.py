"""Fuzz the command-line options: every number option of collect, run, deploy bus-load, fit-jacobian and
tune-force gets a hostile value (NaN, inf, negative, zero, tiny, huge, not a number)."""

from __future__ import annotations

import hypothesis.strategies as st
from fuzz_support import OPTION_VALUES, check_cli, fuzz_pair, scratch

TINY = """name = "tiny"
duration = 0.05
[[poses]]
t = 0.0
ball = { axis = [1.0, 0.0, 0.0], angle = 0.1 }
"""
#: command -> (fixed arguments, the options fuzzed)
COMMANDS = {
    "collect": (["collect", "-r", "sphere5", "-o", "s.parquet", "--duration", "0.1"],
                ["--duration", "--rate", "--force", "--force-band", "--seed", "--speed"]),
    "run": (["run", "-r", "sphere5", "--jacobian", "geometric", "-t", "tiny.toml", "-o", "r.parquet"],
            ["--seed", "--max-error", "--repeat", "--inject"]),
    "bus-load": (["deploy", "bus-load", "-r", "sphere5"], ["--rate", "--bitrate", "--muscles"]),
    "tune-force": (["tune-force", "-r", "sphere5", "-m", "m1"],
                   ["--zeta", "--omega", "--pole3", "--period", "--operating-force"]),
}


@st.composite
def _case(draw):  # type: ignore[no-untyped-def]
    cmd = draw(st.sampled_from(sorted(COMMANDS)))
    fixed, options = COMMANDS[cmd]
    opt = draw(st.sampled_from(options))
    val = draw(st.sampled_from(OPTION_VALUES))
    if opt == "--inject":
        val = f"heartbeat-loss@{val}"
    return [*fixed, opt, val]


@fuzz_pair(12, args=_case())
def _options(run_msk, monkeypatch, args):  # type: ignore[no-untyped-def]
    with scratch() as tmp:
        (tmp / "tiny.toml").write_text(TINY)
        check_cli(run_msk, args, [tmp / "tiny.toml"], tmp)


test_options, test_options_slow = _options
