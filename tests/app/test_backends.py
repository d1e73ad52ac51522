"""The one backend factory of msk run and msk collect: the simulator or the CAN host driver, the plant behind
it, the CAN log next to the output, the description for the logs."""

from __future__ import annotations

import itertools

import pytest

from msk.app.backends import make_backend
from msk.backend.faults import Injection
from msk.core.errors import InputError
from msk.deploy.host import CanBackend
from msk.deploy.target import CanOptions
from msk.sim.backend import SimBackend
from msk.sim.plant import PlantOptions

_channels = itertools.count()


def test_sim(sphere5, tmp_path):
    b = make_backend(sphere5, "sim", PlantOptions(friction="high"), 5e-3, seed=7,
                     injections=[Injection.parse("heartbeat-loss@1")], output=tmp_path / "r.parquet")
    with b.backend as be:
        assert isinstance(be, SimBackend) and b.plant is be.plant and be.can_log is None
        assert be.pending_injections == (Injection("heartbeat-loss", 1.0),)
    assert b.metadata["friction"] == "high" and b.metadata["seed"] == 7 and "interface" not in b.metadata


def test_can_with_emulated_ecus(sphere5, tmp_path):
    ch = f"test-factory-{next(_channels)}"
    b = make_backend(sphere5, "can", PlantOptions(friction="low"), 5e-3, seed=2,
                     can=CanOptions(channel=ch, emulate_ecus=True), output=tmp_path / "run.parquet")
    with b.backend as be:
        assert isinstance(be, CanBackend) and be.can_log == str(tmp_path / "run.blf")
        assert b.plant is be.link.emulator.plant
    assert b.metadata["emulated"] is True and b.metadata["channel"] == ch and b.metadata["friction"] == "low"
    # a CAN log asked for by name is kept
    b = make_backend(sphere5, "can", can=CanOptions(channel=ch, emulate_ecus=True, can_log=str(tmp_path / "x.asc")),
                     output=tmp_path / "run.parquet")
    b.backend.shutdown()
    assert b.backend.can_log == str(tmp_path / "x.asc")


def test_a_robot_without_emulation_has_no_plant(sphere5):
    b = make_backend(sphere5, "can", can=CanOptions(channel=f"test-factory-{next(_channels)}"))
    b.backend.shutdown()
    assert b.plant is None and b.metadata["emulated"] is False and b.backend.can_log is None


def test_bad_target_and_drills(sphere5):
    with pytest.raises(InputError, match="--target must be sim or can"):
        make_backend(sphere5, "serial")
    with pytest.raises(InputError, match="the simulator has no bus"):
        make_backend(sphere5, "sim", injections=[Injection.parse("bus-garbage@1")])
    with pytest.raises(InputError, match="--emulate-ecus"):
        make_backend(sphere5, "can", can=CanOptions(channel=f"test-factory-{next(_channels)}"),
                     injections=[Injection.parse("sensor-nan:m1@1")])
