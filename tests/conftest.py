"""Shared fixtures: the shipped robots, a writable copy of a test robot, random configurations, the CLI.

* ``anthrob``, ``sphere5``: the shipped robots, loaded once per session.  Treat them as read-only.
* ``tmp_robot(edits=..., skeleton=..., toml=...)``: copies ``tests/data/hopper2`` (a robot msk does not
  ship: MJCF ball hip + hinge knee, five muscles, one bi-articular, no wrap) into ``tmp_path``, applies text
  edits to its robot.toml (each ``old`` must occur exactly once, so a stale edit fails loudly instead of
  testing nothing; ``toml`` replaces the whole text, ``skeleton`` the MJCF) and returns the robot.toml path.
* ``random_alpha(skeleton, rng)``: a configuration with uniformly random unit quaternions.
* ``run_msk(*args, columns=None)``: runs the real CLI entry point in-process (``msk.cli.app()`` ->
  ``main()``, the path that maps MskError to exit codes) and returns ``(exit_code, stdout, stderr)``;
  ``columns`` sets the console width rich sees (default: none, i.e. 80 columns off a terminal).
* every test (autouse): a test that leaves a python-can virtual bus open fails (``open_virtual_buses``);
  the leaked handles are closed so that the next test starts clean.
"""

from __future__ import annotations

import shutil
import sys
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
import pytest

from msk.model.robot import Robot, load_robot

DATA = Path(__file__).parent / "data"
HOPPER2 = DATA / "hopper2"


def open_virtual_buses() -> dict[str, int]:
    """Open python-can virtual bus handles per channel (empty when python-can was never imported)."""
    virtual = sys.modules.get("can.interfaces.virtual")
    if virtual is None:
        return {}
    return {str(ch): len(queues) for ch, queues in virtual.channels.items() if queues}


def close_virtual_buses() -> None:
    virtual = sys.modules.get("can.interfaces.virtual")
    if virtual is not None:
        with virtual.channels_lock:
            virtual.channels.clear()


@pytest.fixture(autouse=True)
def no_open_can_bus():
    """Fail a test that leaves a CAN bus open (a host or ECU handle that was never shut down)."""
    before = open_virtual_buses()
    yield
    left = {ch: n - before.get(ch, 0) for ch, n in open_virtual_buses().items() if n > before.get(ch, 0)}
    if left:
        close_virtual_buses()
        pytest.fail(f"the test left CAN bus handles open: {left} (shut the backend down, or use it as a "
                    "context manager)")


@pytest.fixture(scope="session")
def anthrob() -> Robot:
    return load_robot("anthrob")


@pytest.fixture(scope="session")
def sphere5() -> Robot:
    return load_robot("sphere5")


@pytest.fixture(scope="session")
def hopper2() -> Robot:
    return load_robot(HOPPER2 / "robot.toml")


@pytest.fixture
def tmp_robot(tmp_path: Path) -> Callable[..., Path]:
    """Factory: a copy of tests/data/hopper2 in tmp_path, robot.toml (and optionally the skeleton) edited."""

    def make(edits: Mapping[str, str] | None = None, skeleton: str | None = None,
             toml: str | None = None) -> Path:
        d = tmp_path / "hopper2"
        if d.exists():
            shutil.rmtree(d)
        shutil.copytree(HOPPER2, d)
        path = d / "robot.toml"
        text = path.read_text() if toml is None else toml
        for old, new in (edits or {}).items():
            n = text.count(old)
            assert n == 1, f"tmp_robot edit {old!r} matches {n} times in robot.toml, expected once"
            text = text.replace(old, new)
        path.write_text(text)
        if skeleton is not None:
            (d / "hopper2.xml").write_text(skeleton)
        return path

    return make


def random_alpha(skeleton, rng: np.random.Generator, scale: float = np.pi) -> np.ndarray:  # type: ignore[no-untyped-def]
    """A configuration: uniformly random unit quaternions (Pinocchio order), revolute angles in +-scale."""
    a = np.zeros(skeleton.nq)
    for j in skeleton.joints:
        if j.is_spherical:
            q = rng.normal(size=4)
            a[j.idx_q:j.idx_q + 4] = q / np.linalg.norm(q)
        else:
            a[j.idx_q] = rng.uniform(-scale, scale)
    return a


@pytest.fixture
def run_msk(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> Callable[..., tuple]:
    """Run ``msk ARGS...`` through the real entry point in-process; returns (exit_code, stdout, stderr)."""
    from msk.cli import app

    def run(*args: str, columns: str | None = None) -> tuple[int, str, str]:
        monkeypatch.setattr(sys, "argv", ["msk", *args])
        if columns is None:
            monkeypatch.delenv("COLUMNS", raising=False)  # rich's default: 80 columns off a terminal
        else:
            monkeypatch.setenv("COLUMNS", columns)
        capsys.readouterr()
        try:
            app()
            code = 0
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        captured = capsys.readouterr()
        return code, captured.out, captured.err

    return run
