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


H = 5e-3


def test_real_time_silence_one_ecu_quiet_while_the_others_talk():
    """Fig. B.1 on the bus clock: a muscle whose last frame is 3 periods old while the others talk."""
    from msk.deploy.host import silent_muscles

    # muscle 2 sent its last frame 3 periods and a bit ago; the others have sent every period since
    missed, quiet = silent_muscles(np.array([1e-4, 2e-3, 3 * H + 1e-4, H / 2]), H)
    assert missed.tolist() == [2] and "3 periods" in quiet
    assert silent_muscles(np.array([0.1 * H, 3 * H - 1e-4, 0.5 * H]), H)[0].size == 0


def test_real_time_silence_a_stalled_reader_is_not_an_ecus_silence():
    """Every muscle quiet at once (a reader stalled in the middle of one period's frames): not a fault
    until the whole bus has been quiet for BUS_SILENT, then every muscle is."""
    from msk.deploy.host import BUS_SILENT, silent_muscles

    last = np.array([0, 0, H, H, H])  # half the muscles sent period k's frame, the others last sent k-1's
    assert silent_muscles(last + 0.03, H)[0].size == 0       # a 30 ms stall: longer than 3 periods
    assert silent_muscles(last + BUS_SILENT - 1e-3, H)[0].size == 0
    missed, quiet = silent_muscles(last + BUS_SILENT + 1e-3, H)
    assert missed.tolist() == [0, 1, 2, 3, 4] and f"{BUS_SILENT * 1e3:.0f} ms" in quiet


def _stop_ecus_at(be, t_stop: float, ecus_stopped: float, host_stalled: float = 0.0, t_end: float = 1.2):
    """A progress callback that, once robot time passes ``t_stop``, stops the ECU process (SIGSTOP) for
    ``ecus_stopped`` [s] of wall time and stalls the host for ``host_stalled`` [s] beside it: the machine
    stopping the emulated ECUs (a virtual CPU taken away), or everything at once; Ctrl-C at ``t_end``."""
    import os
    import signal
    import threading
    import time

    done = []

    def progress(t, total):
        if t >= t_stop and not done:
            done.append(t)
            pid = be.link.proc.pid
            os.kill(pid, signal.SIGSTOP)
            threading.Timer(ecus_stopped, os.kill, (pid, signal.SIGCONT)).start()
            time.sleep(host_stalled)
        if t >= t_end:
            raise KeyboardInterrupt

    return progress


def _realtime_backend(tmp_path, name):
    res = {}

    def run(make_progress):
        holder = {}

        def progress(t, total):
            return holder["p"](t, total)

        cfg = RunConfig(controller="dsc", robot="sphere5", jacobian="geometric", trajectory=SHORT, target="sim",
                        output=str(tmp_path / f"{name}.parquet"))
        run_ = prepare_run(cfg)
        sim = run_.backend
        sim.shutdown()
        be = can_backend(run_.robot, CanOptions(channel=_channel(), emulate_ecus=True, realtime=True),
                         sim.options, run_.params.host_period, 0, [])
        holder["p"] = make_progress(be)
        res["r"] = run_controller(run_.robot, run_.controller, be, run_.trajectory, run_.output, "can",
                                  run_.observer, Guard(), run_.metadata, progress)
        return res["r"], be

    return run


@pytest.mark.parametrize("ecus_stopped, host_stalled", [(0.03, 0.0), (0.15, 0.15)])
def test_realtime_a_stopped_machine_is_not_an_ecus_silence(tmp_path, ecus_stopped, host_stalled):
    """The ECU process stopped for 30 ms (six periods, as a virtual machine does to one of its CPUs), or
    the ECUs and the host stopped together for 150 ms: the run goes on, every motor-off acknowledged."""
    res, be = _realtime_backend(tmp_path, "stop")(lambda be: _stop_ecus_at(be, 0.4, ecus_stopped, host_stalled))
    assert res.exit_reason == "interrupted", res.fault
    assert len(be.off_acknowledged) == 5
    assert be.stalled >= 0.9 * host_stalled


def test_realtime_a_bus_silent_for_100ms_is_a_fault(tmp_path):
    """The ECU process stopped for 400 ms while the host runs: every ECU silent, found after BUS_SILENT."""
    from msk.deploy.host import BUS_SILENT

    res, be = _realtime_backend(tmp_path, "silent")(lambda be: _stop_ecus_at(be, 0.4, 0.4))
    assert res.exit_reason == "fault" and res.fault["kind"] == "ecu-silent", res.fault
    assert "the bus went silent" in res.fault["message"] and f"{BUS_SILENT * 1e3:.0f} ms" in res.fault["message"]
    import re

    t_fault = float(re.search(r"fault at t = ([0-9.]+) s", res.fault["message"]).group(1))
    assert 0.4 + BUS_SILENT <= t_fault < 0.4 + BUS_SILENT + 0.3

def test_a_ruptured_tendon_is_sent_muscle_off_and_the_run_goes_on(tmp_path):
    """rupture:m1 in the emulated ECUs' plant: the host loses the tendon two periods later, sends its ECU a
    MuscleOff once the spindle took up 15 mm, and the others finish the trajectory (lockstep)."""
    from msk.deploy import protocol as pr

    res, be = _run(tmp_path, ["rupture:m1@1.0"])
    assert res.exit_reason == "completed"
    (ev,) = res.events
    assert ev["kind"] == "rupture" and ev["muscle"] == "m1" and ev["action"] == "degraded"
    assert ev["t"] == 1.0 and ev["t_detected"] == pytest.approx(1.0 + 2 * be.host_period)
    t_off = be.switched_off_t["m1"]
    assert res.extra["can"]["switched_off"] == {"m1": t_off} and 1.01 < t_off < 2.0
    # the CAN log holds that MuscleOff (robot time, offset by the wall clock at its start: the first frame, the
    # bring-up's HeartBeat, is at robot time 0), to m1's address only, before the end of the run
    proto = pr.Protocol()
    address = pr.robot_addresses(be.robot)[0]
    frames = list(can.LogReader(res.can_log))
    t0 = frames[0].timestamp
    offs = [(f.timestamp - t0, d.address) for f in frames if not f.is_rx
            for d in [proto.decode(f)] if d is not None and d.name == "MuscleOff" and f.timestamp - t0 < 1.99]
    assert offs and {a for _, a in offs} == {address}
    assert 1.01 < offs[0][0] <= t_off + 1e-9
    # the tendon broke in the emulated ECUs' plant, m1's only
    assert be.link.emulator.plant.ruptured[0] and not be.link.emulator.plant.ruptured[1:].any()
