"""The host driver over python-can's virtual bus with emulated ECUs: bring-up, run, shutdown, every fault
drill (what the ECUs do, what the host detects and when, motors off, the logs kept)."""

from __future__ import annotations

import itertools
from pathlib import Path

import can
import numpy as np
import pyarrow.parquet as pq
import pytest

from msk.app.run import Guard, RunConfig, prepare_run, run_controller
from msk.backend.faults import Injection
from msk.core.errors import FaultError, InputError
from msk.deploy.bus import BusError
from msk.deploy.target import CanOptions, can_backend
from msk.ecu.state import HEARTBEAT_TIMEOUT, EcuState

SHORT = str(Path(__file__).parents[1] / "data" / "sphere5_short.toml")
_channels = itertools.count()


def _channel() -> str:
    return f"test-host-{next(_channels)}"


def _run(tmp_path: Path, injections=(), target="can", realtime=False, progress=None, name="run"):
    """dsc on sphere5 along the short trajectory; returns (result, backend)."""
    cfg = RunConfig(controller="dsc", robot="sphere5", jacobian="geometric", trajectory=SHORT, target="sim",
                    output=str(tmp_path / f"{name}.parquet"))
    run = prepare_run(cfg)
    sim = run.backend
    backend = sim
    if target == "can":
        sim.shutdown()
        backend = can_backend(run.robot, CanOptions(channel=_channel(), emulate_ecus=True, realtime=realtime,
                                                     can_log=str(tmp_path / f"{name}.blf")),
                              sim.options, run.params.host_period, 0, [Injection.parse(s) for s in injections])
    res = run_controller(run.robot, run.controller, backend, run.trajectory, run.output,
                         target, run.observer, Guard(), run.metadata, progress)
    return res, backend


def _motors_all_off(backend) -> None:
    em = backend.link.emulator
    assert not em.plant.enabled.any(), "every motor off"
    assert all(f.state in (EcuState.OFF, EcuState.ERROR) for f in em.fsm)


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory):
    res, _ = _run(tmp_path_factory.mktemp("sim"), target="sim")
    return res


def test_dsc_over_the_virtual_bus_tracks_like_the_simulator(tmp_path, sim_run):
    res, be = _run(tmp_path)
    assert res.exit_reason == "completed" and res.target == "can"
    sim, can_ = sim_run.metrics[0]["dq_mean"], res.metrics[0]["dq_mean"]
    assert abs(can_ - sim) <= 0.2 * sim, (can_, sim)
    # the CAN log is readable by python-can and holds the traffic in both directions
    assert res.can_log == str(tmp_path / "run.blf")
    frames = list(can.LogReader(res.can_log))
    assert len(frames) == be.recorder.frames > 0
    ids = {f.arbitration_id >> 7 for f in frames}
    assert {0, 1, 4, 5, 6} <= ids  # heartbeat, commands, init, sensors, status
    assert sum(1 for f in frames if f.is_rx) > 0 and sum(1 for f in frames if not f.is_rx) > 0
    # the end: MuscleOff to all, acknowledged, motors off
    _motors_all_off(be)
    assert len(be.off_acknowledged) == 5
    assert be.counters.garbage == 0 and be.link.emulator.commands > 0


def test_heartbeat_loss_every_ecu_in_error_within_200ms(tmp_path, monkeypatch):
    from msk.ecu.state import EcuStateMachine

    errors = []  # (machine, reason, t): the stop re-arms the ECUs afterwards, which clears their error
    orig = EcuStateMachine._error

    def spy(self, reason, t, *a):
        if self.state is not EcuState.ERROR:
            errors.append((id(self), reason, t))
        return orig(self, reason, t, *a)

    monkeypatch.setattr(EcuStateMachine, "_error", spy)
    res, be = _run(tmp_path, ["heartbeat-loss@0.5"])
    assert res.exit_reason == "fault" and res.fault["kind"] == "heartbeat-loss"
    em = be.link.emulator
    t_last = be.t_last_heartbeat
    assert 0.49 <= t_last < 0.5
    assert sorted(e[0] for e in errors) == sorted(id(f) for f in em.fsm)  # each ECU once
    for _, reason, t_error in errors:
        assert "HeartBeat" in reason
        assert t_last + HEARTBEAT_TIMEOUT < t_error <= t_last + HEARTBEAT_TIMEOUT + be.host_period + 1e-9
    assert not em.plant.enabled.any()
    # the host notices the silence 3 periods later, and the log keeps every period up to then
    assert res.fault["t_detected"] == pytest.approx(max(e[2] for e in errors) + 3 * be.host_period, abs=1e-6)
    # the fail-silent ECUs never acknowledged MuscleOff: re-armed with the motor off (Error -> Off), they did
    assert all(f.state is EcuState.OFF for f in em.fsm)
    assert len(be.off_acknowledged) == 5 and sorted(be.off_rearmed) == sorted(be.robot.muscle_names)
    assert be.off_unacknowledged == []
    assert pq.read_metadata(res.log).num_rows == round(res.fault["t_detected"] / be.host_period)


def test_ecu_silent_detected_within_3_periods_and_all_switched_off(tmp_path):
    res, be = _run(tmp_path, ["ecu-silent:2@0.3"])
    assert res.exit_reason == "fault" and res.fault["kind"] == "ecu-silent" and "node 2" in res.fault["source"]
    assert 0.3 < res.fault["t_detected"] <= 0.3 + 3 * be.host_period + 1e-9
    em = be.link.emulator
    for f, mu in zip(em.fsm, be.robot.muscles, strict=True):
        assert f.state is (EcuState.ERROR if mu.ecu_node == 2 else EcuState.OFF)
    assert not em.plant.enabled.any()
    assert sorted(be.off_acknowledged) == sorted(mu.name for mu in be.robot.muscles if mu.ecu_node != 2)
    assert sorted(be.off_unacknowledged) == sorted(mu.name for mu in be.robot.muscles if mu.ecu_node == 2)
    assert pq.read_metadata(res.log).num_rows >= 60


def test_sensor_nan_is_a_fault_and_never_reaches_a_command(tmp_path, monkeypatch):
    from msk.deploy.host import CanBackend

    sent = []
    orig = CanBackend._command

    def spy(self, setpoint):
        sent.append(np.array(setpoint))
        return orig(self, setpoint)

    monkeypatch.setattr(CanBackend, "_command", spy)
    res, be = _run(tmp_path, ["sensor-nan:m3@0.3"])
    assert res.exit_reason == "fault" and res.fault["kind"] == "sensor-nan"
    assert res.fault["t_detected"] == pytest.approx(0.305, abs=1e-6)  # the first period that carried it
    assert sent and all(np.all(np.isfinite(s)) for s in sent)
    frames = [f for f in can.LogReader(res.can_log) if f.arbitration_id >> 7 == 1]
    proto = be.proto
    assert all(np.isfinite(list(proto.decode(f).values.values())).all() for f in frames)
    _motors_all_off(be)


def test_bus_garbage_is_ignored_and_the_run_tracks_as_well(tmp_path, sim_run):
    res, be = _run(tmp_path, ["bus-garbage@0.3"])
    assert res.exit_reason == "completed"
    assert be.counters.garbage > 50 and be.link.emulator.counters.garbage == be.counters.garbage
    assert be.counters.unknown_id > 0 and be.counters.wrong_length > 0
    sim = sim_run.metrics[0]["dq_mean"]
    assert abs(res.metrics[0]["dq_mean"] - sim) <= 0.2 * sim


def test_interrupt_switches_off_and_keeps_the_log(tmp_path):
    def progress(t, total):
        if t >= 0.5:
            raise KeyboardInterrupt

    res, be = _run(tmp_path, progress=progress)
    assert res.exit_reason == "interrupted"
    _motors_all_off(be)
    assert len(be.off_acknowledged) == 5
    assert pq.read_metadata(res.log).num_rows == 100


def test_realtime_emulation_runs(tmp_path):
    def progress(t, total):
        if t >= 0.5:
            raise KeyboardInterrupt

    res, be = _run(tmp_path, realtime=True, progress=progress)
    assert res.exit_reason == "interrupted", res.fault  # no period missed: the emulation kept up
    assert res.wall_time >= 0.9 * res.duration          # paced by the wall clock, not faster
    assert res.metrics[0]["dq_mean"] < 0.01
    assert be.link.emulator.motors_all_off() and len(be.off_acknowledged) == 5


def test_bring_up_without_ecus_names_the_ecu(sphere5):
    be = can_backend(sphere5, CanOptions(channel=_channel(), reply_timeout=0.02))
    with pytest.raises(BusError, match=r"ECU node 1 channel 0 \(m1\).*did not answer MuscleInit"):
        be.start()
    be.shutdown()


def test_bring_up_with_one_dead_ecu(sphere5):
    be = can_backend(sphere5, CanOptions(channel=_channel(), emulate_ecus=True, reply_timeout=0.02))
    em = be.link.emulator
    dead = sphere5.muscles[-1]
    em.dead_nodes.add(dead.ecu_node)  # unpowered: it ignores the bus
    with pytest.raises(BusError, match=f"node {dead.ecu_node} channel {dead.ecu_channel} \\({dead.name}\\)") as e:
        be.start()
    assert "motors off" in str(e.value)
    assert not em.plant.enabled.any()
    be.shutdown()
    be.shutdown()  # safe twice


def test_a_non_finite_command_is_not_sent(sphere5):
    with can_backend(sphere5, CanOptions(channel=_channel(), emulate_ecus=True)) as be:
        be.start()
        from msk.control.gains import default_ecu_gains
        from msk.ecu.layout import MODE_FORCE_SS

        be.configure(MODE_FORCE_SS, default_ecu_gains(sphere5))
        be.command(np.full(5, 3.0))
        be.step()
        n = be.link.emulator.commands
        with pytest.raises(FaultError, match="non-finite command"):
            be.command(np.array([3.0, np.nan, 3.0, 3.0, 3.0]))
        assert be.link.emulator.commands == n
        _motors_all_off(be)


def test_unknown_interface_and_missing_channel_are_bad_input(sphere5):
    with pytest.raises(InputError, match="not a python-can interface"):
        can_backend(sphere5, CanOptions(interface="carrier-pigeon"))
    with pytest.raises(InputError, match="needs --channel"):
        can_backend(sphere5, CanOptions(interface="socketcan"))
    with pytest.raises(InputError, match="--emulate-ecus"):
        can_backend(sphere5, CanOptions(channel=_channel()), injections=[Injection.parse("ecu-silent:1@1")])


def test_the_leaked_bus_check_sees_an_open_handle():
    from conftest import close_virtual_buses, open_virtual_buses

    ch = _channel()
    bus = can.Bus(interface="virtual", channel=ch)
    try:
        assert open_virtual_buses().get(ch) == 1
    finally:
        bus.shutdown()
    assert ch not in open_virtual_buses()
    close_virtual_buses()
