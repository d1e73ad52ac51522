"""The top-level ``msk`` command: ``msk --version`` and the pipeline overview of a bare ``msk``."""

import re
import subprocess
import sys
from importlib import metadata

import pytest

import msk

MSK = [sys.executable, "-m", "msk.cli"]
PIPELINE = ["tune-force", "collect", "fit-jacobian", "run", "report"]


def _msk(*args):
    return subprocess.run(MSK + list(args), capture_output=True, text=True, timeout=120)


def test_version_prints_msk_version():
    res = _msk("--version")
    assert res.returncode == 0, res.stderr
    assert res.stdout == f"msk {msk.__version__}\n"
    assert re.fullmatch(r"msk \d+\.\d+\.\d+\S*\n", res.stdout)
    # the installed metadata says the same
    assert metadata.version("msk") == msk.__version__


def test_version_is_written_once():
    """pyproject.toml has no version of its own: it reads msk.__version__ at build time."""
    import tomllib
    from pathlib import Path

    project = tomllib.loads((Path(msk.__file__).parent.parent / "pyproject.toml").read_text())
    assert "version" not in project["project"] and "version" in project["project"]["dynamic"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "msk.__version__"}


def test_version_is_eager(run_msk):
    # --version wins over a subcommand and over --debug, and runs nothing else
    code, out, _ = run_msk("--debug", "--version")
    assert code == 0 and out.strip() == f"msk {msk.__version__}"


def test_bare_msk_prints_the_pipeline_overview():
    res = _msk()
    assert res.returncode == 0, res.stderr
    out = res.stdout
    assert out.startswith(f"msk {msk.__version__}")
    # the five commands, in pipeline order, one numbered line each
    lines = [ln.strip() for ln in out.splitlines()]
    steps = [ln for ln in lines if re.match(r"\d\. msk ", ln)]
    assert [ln.split()[2] for ln in steps] == PIPELINE
    assert [int(ln.split(".")[0]) for ln in steps] == [1, 2, 3, 4, 5]
    # each says what it produces or does, on the same line
    assert all(len(ln.split(None, 3)[3]) > 20 for ln in steps)
    # the quick start, as in the README
    assert "Quick start" in out
    assert "msk run --controller dsc" in lines
    assert res.stderr == ""


def test_bare_msk_in_process_matches_subprocess(run_msk):
    code, out, err = run_msk()
    assert code == 0 and err == ""
    assert out == _msk().stdout


@pytest.mark.parametrize("args", [["--help"], ["-h"]])
def test_help_still_lists_every_command(args):
    res = _msk(*args)
    assert res.returncode == 0
    for cmd in PIPELINE + ["robot"]:
        assert cmd in res.stdout
    assert "--version" in res.stdout


def test_unknown_command_is_a_usage_error():
    res = _msk("no-such-command")
    assert res.returncode == 2
    assert "No such command" in res.stderr


@pytest.mark.parametrize("args", [["tune-force"], ["collect"], ["fit-jacobian"], ["run"], ["report"],
                                  ["robot", "show"], ["robot", "check"], ["deploy", "bus-load"], ["deploy", "dbc"],
                                  ["view"]])
def test_help_shows_plain_metavars_not_raw_type_names(run_msk, args):
    code, out, _ = run_msk(*args, "--help", columns="120")
    assert code == 0
    for raw in ("<str>", "<float>", "<int>", "<path>", "<list[", "<Path>"):
        assert raw not in out, f"msk {' '.join(args)} --help shows {raw}:\n{out}"


def test_help_says_what_an_option_without_a_fixed_default_falls_back_to(run_msk):
    _, out, _ = run_msk("tune-force", "--help", columns="200")
    text = " ".join(out.split())
    for opt, fallback in (("--zeta", "else 1.0"), ("--omega", "else 12"), ("--pole3", "else -3000")):
        paragraph = text.split(f" {opt} FLOAT ", 1)[1].split(" --", 1)[0]
        assert fallback in paragraph, paragraph
    _, out, _ = run_msk("run", "--help", columns="200")
    text = " ".join(out.split())
    assert "trajectory's own repetitions" in text
    assert "low, high" in text and "[friction.NAME]" in text
