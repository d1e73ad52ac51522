"""The backend contract: the same small scenario on the simulator (SimBackend) and on the CAN host driver
(CanBackend) with emulated ECUs over python-can's virtual bus, through the one factory; both expose the
fault, the summary, the CAN log and fault injection the same way."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from msk.app.backends import make_backend
from msk.backend.backend import Backend, BusSummary
from msk.backend.faults import Fault, Injection
from msk.control.gains import default_ecu_gains
from msk.core.errors import FaultError, InputError
from msk.ecu import low_level as ll
from msk.sim.plant import PlantOptions

_channels = itertools.count()
TARGETS = ["sim", "can"]


def _backend(robot, target: str, tmp_path: Path, injections=()) -> Backend:
    from msk.deploy.target import CanOptions

    can = CanOptions(channel=f"test-contract-{next(_channels)}", emulate_ecus=True) if target == "can" else None
    return make_backend(robot, target, PlantOptions(), 5e-3, seed=3, injections=injections, can=can,
                        output=tmp_path / f"{target}.parquet").backend


def _scenario(be: Backend, robot, periods: int = 40) -> list:
    """Bring-up at 2 N, the force control of msk tune-force, 3 N commanded, ``periods`` periods."""
    out = [be.start(forces=2.0)]
    be.configure(ll.MODE_FORCE_SS, default_ecu_gains(robot))
    be.command(np.full(len(robot.muscles), 3.0))
    for _ in range(periods):
        out.append(be.step())
    return out


@pytest.fixture(params=TARGETS)
def target(request):
    return request.param


def test_both_backends_track_the_same_scenario_alike(sphere5, tmp_path):
    runs = {}
    for t in TARGETS:
        with _backend(sphere5, t, tmp_path) as be:
            runs[t] = _scenario(be, sphere5)
            assert be.fault is None and be.pending_injections == ()
    sim, can = runs["sim"], runs["can"]
    assert [m.t for m in sim] == pytest.approx([m.t for m in can])
    for a, b in zip(sim[1:], can[1:], strict=True):
        # the same plant and seed behind both; the bus quantizes the readings (msk.dbc's resolutions)
        np.testing.assert_allclose(a.force, b.force, atol=0.02)
        np.testing.assert_allclose(a.theta, b.theta, atol=1e-3)
        np.testing.assert_allclose(a.alpha, b.alpha, atol=1e-4)
    assert np.abs(sim[-1].force - sim[0].force).max() > 0.5  # the command moved the muscles


def test_fault_summary_and_can_log_are_declared_by_both(sphere5, tmp_path, target):
    with _backend(sphere5, target, tmp_path) as be:
        _scenario(be, sphere5, 4)
    assert be.fault is None
    s = be.summary()
    if target == "sim":
        assert be.can_log is None and s is None
    else:
        assert be.can_log == str(tmp_path / "can.blf") and Path(be.can_log).is_file()
        assert isinstance(s, BusSummary) and s.can_log == be.can_log and s.frames > 0
        assert s.off_acknowledged == len(sphere5.muscles) and s.ecu_garbage == 0
        d = s.to_dict()
        assert list(d)[:3] == ["can_log", "frames", "garbage"] and d["off_acknowledged"] == 5


def test_a_sensor_nan_drill_is_the_same_fault_on_both(sphere5, tmp_path):
    """sensor-nan@0.1 (on a period boundary): the ECU's sensor reads NaN from the period starting at 0.1 s; both
    backends end the job at the end of that period, motors off, with the same typed fault record."""
    faults = {}
    for t in TARGETS:
        be = _backend(sphere5, t, tmp_path, [Injection.parse("sensor-nan:m2@0.1")])
        try:
            assert be.pending_injections == (Injection("sensor-nan", 0.1, "m2"),)
            with pytest.raises(FaultError) as e:
                _scenario(be, sphere5, 60)
            assert be.pending_injections == ()
        finally:
            be.shutdown()
        assert isinstance(be.fault, Fault) and be.fault == Fault.from_error(e.value)
        faults[t] = be.fault
    sim, can = faults["sim"], faults["can"]
    assert sim.kind == can.kind == "sensor-nan"
    assert sim.t_detected == pytest.approx(0.105, abs=1e-9) and can.t_detected == pytest.approx(0.105, abs=1e-9)
    assert sim.t_motors_off <= sim.t_detected and can.t_motors_off <= can.t_detected
    node = f"node {sphere5.muscles[1].ecu_node}"
    assert node in sim.source and node in can.source


def test_inject_during_a_run_and_heartbeat_loss(sphere5, tmp_path, target):
    """inject() on a started backend: a heartbeat-loss at 0.05 s; every ECU times out 200 ms later and the
    job ends as a heartbeat-loss fault, motors off."""
    be = _backend(sphere5, target, tmp_path)
    try:
        _scenario(be, sphere5, 2)
        be.inject(Injection.parse("heartbeat-loss@0.05"))
        with pytest.raises(FaultError, match="HeartBeat|heartbeat") as e:
            for _ in range(100):
                be.step()
    finally:
        be.shutdown()
    f = be.fault
    assert f.kind == e.value.kind == "heartbeat-loss"
    assert 0.05 + 0.2 <= f.t_motors_off <= f.t_detected <= 0.05 + 0.2 + 4 * be.host_period + 1e-9


def test_inject_refuses_the_same_bad_drills_on_both(sphere5, tmp_path, target):
    with _backend(sphere5, target, tmp_path) as be:
        with pytest.raises(InputError, match="no ECU node '7'"):
            be.inject(Injection.parse("ecu-silent:7@0.1"))
        with pytest.raises(InputError, match="unknown muscle"):
            be.inject(Injection.parse("sensor-nan:nope@0.1"))
        with pytest.raises(InputError, match="bus-garbage"):  # sim: no bus; can: no garbage source was opened
            be.inject(Injection.parse("bus-garbage@0.1"))
        assert be.pending_injections == ()
    with pytest.raises(InputError, match="shut down"):
        be.inject(Injection.parse("heartbeat-loss@1"))
