"""The host loop of msk run and msk collect: the order of a period, the time limit, faults, Ctrl-C deferred to
the next period, the backend always shut down, the garbage collector off inside the loop."""

from __future__ import annotations

import gc
import os
import signal

import numpy as np
import pytest

from msk.app.loop import host_loop
from msk.backend.backend import Backend, Measurement
from msk.backend.faults import Injection
from msk.core.errors import FaultError
from msk.core.interrupt import DeferredInterrupt


class Recorder(Backend):
    """A backend that logs every call: robot time advances by one period per step from ``t_start``."""

    def __init__(self, robot, t_start: float = 0.0, fail_at: int | None = None) -> None:
        super().__init__(robot, 5e-3, 1e-3)
        self.calls: list[tuple] = []
        self._t = t_start
        self.fail_at = fail_at
        self.steps = 0

    def _meas(self) -> Measurement:
        sk, m = self.robot.skeleton, self.m
        nan_m = np.full(m, np.nan)
        return Measurement(self._t, sk.neutral(), np.zeros(sk.nv), np.zeros(len(sk.joints)),
                           np.ones(len(sk.joints), bool), nan_m, nan_m, np.zeros(m), nan_m, nan_m)

    def _start(self, alpha0, forces):
        self.calls.append(("start",))
        return self._meas()

    def _configure(self, mode, gains):
        self.calls.append(("configure",))

    def _command(self, setpoint):
        self.calls.append(("command", float(setpoint[0, 0])))

    def _step(self):
        self.steps += 1
        self._t += self.host_period
        self.calls.append(("step", round(self._t, 9)))
        if self.fail_at is not None and self.steps == self.fail_at:
            raise FaultError("ecu-silent", "gone", t=self._t, source="node 1", t_motors_off=self._t - 0.002)
        return self._meas()

    def _shutdown(self):
        self.calls.append(("shutdown",))

    def _time(self):
        return self._t

    def _stop_heartbeat(self, t):
        self.calls.append(("heartbeat-loss", t))

    def _silence_node(self, node, t):
        self.calls.append(("ecu-silent", node, t))

    def _nan_sensor(self, muscle, t):
        self.calls.append(("sensor-nan", muscle, t))

    def _bus_garbage(self, t):
        self.calls.append(("bus-garbage", t))


def _run(be, n=4, **kw):
    log = []

    def step(k, meas):
        log.append(("step-cb", k, round(meas.t, 9)))
        return np.full(be.m, float(k))

    def record(k, meas, latency):
        assert latency >= 0.0
        log.append(("record", k, round(meas.t, 9)))

    def after(k, meas):
        log.append(("after", k, round(meas.t, 9)))

    out = host_loop(be, lambda: be.start(), n, kw.pop("step", step), kw.pop("record", record), kw.pop("guard", None),
                    kw.pop("after", after), **kw)
    return out, log


def test_a_period_is_step_command_record_step_after(sphere5):
    be = Recorder(sphere5, t_start=2.0)
    out, log = _run(be, 3)
    assert out.exit_reason == "completed" and out.fault is None and out.periods == 3
    assert out.t0 == 2.0 and out.duration == pytest.approx(0.015) and out.latencies.shape == (3,)
    assert log == [("step-cb", 0, 2.0), ("record", 0, 2.0), ("after", 0, 2.005),
                   ("step-cb", 1, 2.005), ("record", 1, 2.005), ("after", 1, 2.01),
                   ("step-cb", 2, 2.01), ("record", 2, 2.01), ("after", 2, 2.015)]
    assert be.calls == [("start",), ("command", 0.0), ("step", 2.005), ("command", 1.0), ("step", 2.01),
                        ("command", 2.0), ("step", 2.015), ("shutdown",)]


def test_no_setpoint_holds_the_command(sphere5):
    be = Recorder(sphere5)
    out, _ = _run(be, 2, step=lambda k, meas: None)
    assert [c[0] for c in be.calls] == ["start", "step", "step", "shutdown"]


def test_injections_fire_in_their_period_through_the_loop(sphere5):
    be = Recorder(sphere5)
    be.inject([Injection.parse("sensor-nan:m3@0.01"), Injection.parse("heartbeat-loss@0.004")])
    _run(be, 4)
    names = [c for c in be.calls if c[0] not in ("command",)]
    assert names[:3] == [("start",), ("heartbeat-loss", 0.004), ("step", 0.005)]
    assert names[3:6] == [("step", 0.01), ("sensor-nan", 2, 0.01), ("step", 0.015)]  # 0.01 starts the 3rd period


def test_a_backend_fault_ends_the_loop_counted_from_the_start(sphere5):
    be = Recorder(sphere5, t_start=1.0, fail_at=2)
    out, log = _run(be, 10)
    assert out.exit_reason == "fault" and out.periods == 2
    f = out.fault
    assert (f.kind, f.source, f.message) == ("ecu-silent", "node 1", "gone")
    assert f.t_detected == pytest.approx(0.010) and f.t_motors_off == pytest.approx(0.008)
    assert be.fault is not None and be.fault.t_detected == pytest.approx(1.010)  # the backend's: robot time
    assert be.calls[-1] == ("shutdown",) and [e[0] for e in log].count("after") == 1


def test_the_guard_ends_the_loop_after_the_row_is_written(sphere5):
    be = Recorder(sphere5)

    def guard(k, meas):
        if k == 1:
            raise FaultError("bound-exceeded", "too far", t=meas.t, source="guard")

    out, log = _run(be, 10, guard=guard)
    assert out.exit_reason == "fault" and out.fault.kind == "bound-exceeded" and out.fault.source == "guard"
    assert out.periods == 2 and ("record", 1, 0.005) in log and ("after", 1, 0.01) not in log
    assert be.fault is None  # not the backend's fault
    assert [c[0] for c in be.calls].count("step") == 1


def test_a_fault_at_bring_up_is_a_fault_of_the_job(sphere5):
    be = Recorder(sphere5)

    def start():
        raise FaultError("bus", "CAN send failed", t=0.0, source="bus")

    out = host_loop(be, start, 5)
    assert out.exit_reason == "fault" and out.periods == 0 and out.latencies.size == 0
    assert be.calls == [("shutdown",)]


def test_ctrl_c_ends_the_loop_at_the_next_period_and_the_backend_is_shut_down(sphere5):
    be = Recorder(sphere5)
    before = signal.getsignal(signal.SIGINT)   # Python's default, or SIG_IGN in a shell's background job

    def step(k, meas):
        if k == 2:  # Ctrl-C in the middle of a period: it completes, the next one does not start
            os.kill(os.getpid(), signal.SIGINT)
        return None

    out, log = _run(be, 10, step=step)
    assert out.exit_reason == "interrupted" and out.periods == 3
    assert ("after", 2, 0.015) in log and ("record", 3, 0.015) not in log
    assert be.calls[-1] == ("shutdown",)
    assert signal.getsignal(signal.SIGINT) is before          # the loop's own handler is gone again


def test_the_callers_deferred_interrupt_also_covers_what_follows(sphere5):
    be = Recorder(sphere5)
    with DeferredInterrupt() as ctrl_c:
        out, _ = _run(be, 2, after=lambda k, meas: os.kill(os.getpid(), signal.SIGINT) if k == 1 else None,
                      ctrl_c=ctrl_c)
        assert out.exit_reason == "completed"  # the last period ran: the time limit ended the loop
        assert ctrl_c.requested               # the caller sees the Ctrl-C at its own next safe point
        with pytest.raises(KeyboardInterrupt):
            ctrl_c.check()


def test_the_garbage_collector_is_off_inside_the_loop_and_restored(sphere5):
    seen = []
    assert gc.isenabled()
    out, _ = _run(Recorder(sphere5), 2, after=lambda k, meas: seen.append(gc.isenabled()))
    assert seen == [False, False] and gc.isenabled()
    out, _ = _run(Recorder(sphere5), 2, after=lambda k, meas: seen.append(gc.isenabled()), gc_free=False)
    assert seen[2:] == [True, True] and gc.isenabled()


def test_an_unexpected_error_propagates_after_the_shutdown(sphere5):
    be = Recorder(sphere5)

    def step(k, meas):
        raise RuntimeError("controller bug")

    with pytest.raises(RuntimeError, match="controller bug"):
        _run(be, 3, step=step)
    assert be.calls[-1] == ("shutdown",) and gc.isenabled()


def test_cpu_time_of_the_step_is_recorded_on_request(sphere5):
    """With cpu_time the loop records each period's step as CPU time (a busy step: positive, at most its wall
    latency plus the clock's granularity); without it there is none."""
    import time

    def busy(k, meas):  # type: ignore[no-untyped-def]
        t_end = time.perf_counter() + 2e-4
        while time.perf_counter() < t_end:
            pass
        return np.zeros((sphere5_m(sphere5), 8))

    be = Recorder(sphere5)
    out = host_loop(be, lambda: be.start(), 4, busy, cpu_time=True)
    assert out.cpu_latencies is not None and out.cpu_latencies.shape == (4,)
    assert np.all(out.cpu_latencies > 0) and np.all(out.cpu_latencies <= out.latencies + 1e-3)
    be2 = Recorder(sphere5)
    assert host_loop(be2, lambda: be2.start(), 2, busy).cpu_latencies is None


def sphere5_m(robot) -> int:  # type: ignore[no-untyped-def]
    return len(robot.muscles)
