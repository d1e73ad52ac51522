"""``--realtime``: the emulated ECUs (with the plant behind them) in a process of their own, against the wall
clock, as on a robot, where the ECUs are computers of their own and only the host shares the PC.

    broker = Broker()                                   # the bus: msk.deploy.broker, 127.0.0.1 only
    ecus = EcuProcess(robot, broker.channel(), plant, seed, host_period, injections)
    host_bus = open_bus("socketcand", broker.channel())  # the host: python-can's socketcand client
    link = ProcessLink(ecus, broker)

The ECU process is a client of the broker like the host; the host's code is the one it runs on hardware,
only the interface and channel differ.  Besides the bus, a pipe carries what a robot does not need: the
power-on set-up of the simulated limb (:meth:`ProcessLink.place`), the moment robot time starts
(:meth:`ProcessLink.go`, one ``time.monotonic()`` instant shared by both processes) and, when the run ends,
the ECUs' own report (:class:`EcuReport`: states, motors, when each motor went off on the wall clock, the
host's heartbeat period as the bus stamped it).

The ECU and broker processes ask for the real-time scheduling policy, and so does the host (at a lower
priority) while the link is open (:func:`raise_priority`).  No orphans: both children are daemon processes
that end when their pipe to the host closes, whichever way the host ends (return, exception, SIGTERM,
SIGKILL); they ignore SIGINT, so that a Ctrl-C in the terminal reaches the host only, which then switches
the motors off over the bus.  :meth:`ProcessLink.close` stops
the ECUs (motors off), collects the report and joins both processes.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from types import SimpleNamespace
from typing import Any

import can
import numpy as np

from msk.backend.faults import Injection, InjectionSchedule
from msk.core.errors import FaultError
from msk.deploy.broker import Broker
from msk.deploy.bus import open_bus
from msk.deploy.emulator import EmulatedEcus
from msk.deploy.host import Link
from msk.ecu.state import EcuState
from msk.model.robot import Robot
from msk.sim.plant import PlantOptions

#: How long the ECU process may take to import and build the plant [s].
START_TIMEOUT = 120.0
#: The ECUs' watchdog runs this often [s] (a real ECU checks every 1 kHz tick).
WATCHDOG_PERIOD = 1e-3
_HEARTBEAT_ID = 0x000
#: The ECU and broker processes' niceness where permitted (see :func:`raise_priority`).
ECU_NICENESS = -10
#: The ECU and broker processes' SCHED_RR priority where permitted (see :func:`raise_priority`).
ECU_RT_PRIORITY = 10
#: The real-time host's SCHED_RR priority where permitted (below the ECUs').
HOST_RT_PRIORITY = 5
#: The drills the ECU process stages itself, on its own clock.
STAGED_BY_ECUS = ("ecu-silent", "sensor-nan", "rupture", "slip")


@dataclass
class EcuReport:
    """What the ECU process reports when it ends (lists per muscle, robot.toml order)."""

    states: list[str] = field(default_factory=list)
    error_reasons: list[str | None] = field(default_factory=list)
    motors_enabled: list[bool] = field(default_factory=list)
    #: time.time() when each motor last went from on to off (None: it never ran)
    motor_off_wall: list[float | None] = field(default_factory=list)
    #: time.time() of the last HeartBeat each ECU recorded (None: none)
    last_heartbeat_wall: float | None = None
    #: the bus timestamps of the host's HeartBeat frames, differenced: the host's period as the bus saw it [s]
    heartbeat_intervals: list[float] = field(default_factory=list)
    commands: int = 0
    garbage: int = 0
    #: the most the ECUs' robot time lagged the wall clock [s] (their own overruns)
    lag_max: float = 0.0
    error: str | None = None

    @property
    def counters(self) -> Any:
        return _Counters(self.garbage)


@dataclass
class _Counters:
    garbage: int


class RealtimeEcus(EmulatedEcus):
    """:class:`EmulatedEcus` run by the ECU process: the Fig. B.1 watchdog judged on the wall clock
    (every :data:`WATCHDOG_PERIOD`, heartbeats stamped when they arrive), every motor-off stamped."""

    def __init__(self, robot: Robot, bus: Any, options: PlantOptions | None = None, seed: int = 0,
                 host_period: float = 5e-3, injections: list[Injection] | tuple[Injection, ...] = ()) -> None:
        super().__init__(robot, bus, options, seed, host_period)
        # the drills the ECUs stage themselves, on their own robot clock (the host's schedule cannot reach
        # into this process): ecu-silent, sensor-nan and the tendon drills (rupture, slip)
        self._drills = InjectionSchedule(i for i in injections if i.kind in STAGED_BY_ECUS)
        self.motor_off_wall: list[float | None] = [None] * self.m
        self._enabled_before = np.zeros(self.m, dtype=bool)
        self.hb_stamps: list[float] = []
        self.last_heartbeat_wall: float | None = None
        self.lag_max = 0.0

    def _period_step(self) -> None:
        for inj in self._drills.due(self.rig.t + self.host_period):
            if inj.kind == "ecu-silent":
                self.silence_node(int(inj.arg or 0), inj.t)
            elif inj.kind == "rupture":
                self.rupture_tendon(self.robot.muscle_names.index(inj.muscle or ""))
            elif inj.kind == "slip":
                self.slip_tendon(self.robot.muscle_names.index(inj.muscle or ""), inj.slip_m)
            else:
                self.nan_sensor(self.robot.muscle_names.index(inj.muscle or ""))
        super()._period_step()

    def _clock(self) -> float:
        """The ECUs' robot time now: the wall clock since :meth:`release_time` (before it: the plant's)."""
        if not self._time_running.is_set():
            return self.rig.t
        return self._t_sim0 + (time.perf_counter() - self._t_wall0)

    def _stamp_motors(self) -> None:
        en = self.plant.enabled
        off = self._enabled_before & ~en
        if off.any():
            now = time.time()
            for i in np.nonzero(off)[0]:
                self.motor_off_wall[int(i)] = now
        self._enabled_before[:] = en

    def _handle(self, frame: can.Message) -> None:
        if frame.arbitration_id == _HEARTBEAT_ID and not frame.is_extended_id and frame.dlc == 1:
            if self._time_running.is_set():
                self.hb_stamps.append(float(frame.timestamp))
            self.last_heartbeat_wall = time.time()
            t = self._clock()
            for f in self.fsm:
                f.heartbeat(t)
            return
        super()._handle(frame)
        self.rig.sync_motors()
        self._stamp_motors()

    def _watchdog(self) -> None:
        t = self._clock()
        for f in self.fsm:
            f.tick(t)
        self.rig.sync_motors()
        self._stamp_motors()

    def release_at(self, t_mono: float) -> None:
        """Robot time starts at ``t_mono`` (``time.monotonic()``, the host's instant)."""
        self._t_wall0 = time.perf_counter() - (time.monotonic() - t_mono)
        self._t_sim0 = self.rig.t
        self._time_running.set()

    def _realtime_loop(self) -> None:
        try:
            while not self._stop.is_set():
                with self._lock:
                    self.poll()
                    self._stamp_motors()
                    if self._time_running.is_set():
                        self._watchdog()
                        due = self._clock()
                        self.lag_max = max(self.lag_max, due - self.rig.t - self.host_period)
                        while self.rig.t + self.host_period <= due + 1e-9:
                            self._period_step()
                            self._stamp_motors()
                            self.poll()
                frame = self.bus.recv(timeout=WATCHDOG_PERIOD)
                if frame is not None:
                    with self._lock:
                        self._handle(frame)
        except BaseException as e:  # reported to the host, which stops the run
            self.thread_error = e

    def report(self) -> EcuReport:
        hb = np.diff(np.asarray(self.hb_stamps))
        return EcuReport(states=[f.state.value for f in self.fsm], error_reasons=[f.error_reason for f in self.fsm],
                         motors_enabled=[bool(x) for x in self.plant.enabled], motor_off_wall=list(self.motor_off_wall),
                         last_heartbeat_wall=self.last_heartbeat_wall, heartbeat_intervals=hb.tolist(),
                         commands=self.commands, garbage=self.counters.garbage, lag_max=float(self.lag_max),
                         error=repr(self.thread_error) if self.thread_error is not None else None)


def raise_priority(niceness: int = ECU_NICENESS, rt_priority: int = 0) -> Any:
    """Ask for a higher scheduling priority where permitted; returns what to hand :func:`restore_priority`.

    With ``rt_priority`` the round-robin real-time policy (``SCHED_RR``): the processes that stand for the
    ECUs and the bus (computers and wires of their own on a robot; :data:`ECU_RT_PRIORITY`) and the real-time
    host (:data:`HOST_RT_PRIORITY`, below them).  All of them sleep most of each period, and the kernel's
    real-time throttling bounds them anyway.  Else, or where that is refused, ``nice``.  Without the
    permission (not root, no CAP_SYS_NICE) they run at the default priority."""
    if rt_priority and hasattr(os, "sched_setscheduler"):
        try:
            old_policy = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
            os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(rt_priority))
            return ("policy", old_policy)
        except OSError:
            pass
    try:
        old = os.getpriority(os.PRIO_PROCESS, 0)
        if old > niceness:
            os.setpriority(os.PRIO_PROCESS, 0, niceness)
        return old
    except OSError:
        return None


def restore_priority(old: Any) -> None:
    """Undo :func:`raise_priority` (the host's, when its link closes)."""
    try:
        if isinstance(old, tuple):
            os.sched_setscheduler(0, old[1][0], os.sched_param(old[1][1]))
        elif old is not None:
            os.setpriority(os.PRIO_PROCESS, 0, old)
    except OSError:
        pass


def _ecu_main(conn: Connection, channel: str, robot: Robot, plant: PlantOptions, seed: int, host_period: float,
              injections: list[Injection]) -> None:
    """The ECU process: answer the bus until the host says close or its pipe closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the host's to handle (it switches us off)
    raise_priority(rt_priority=ECU_RT_PRIORITY)
    em: RealtimeEcus | None = None
    try:
        em = RealtimeEcus(robot, open_bus("socketcand", channel), plant, seed, host_period, injections)
        em.plant.run_ticks(0)  # the compiled kernels, now
        conn.send(("ready", {"friction": em.plant.friction.name, "force_sensor": em.plant.force_sensor}))
        sent_error = False
        while True:
            if not conn.poll(0.05):
                if em.thread_error is not None and not sent_error:
                    conn.send(("error", f"{type(em.thread_error).__name__}: {em.thread_error}"))
                    sent_error = True
                continue
            msg = conn.recv()
            if msg[0] == "place":
                em.place(msg[1], msg[2])
                em.start_realtime()
                conn.send(("placed",))
            elif msg[0] == "go":
                em.release_at(msg[1])
            elif msg[0] == "close":
                break
    except (EOFError, OSError):
        pass  # the host is gone: stop (its heartbeat has stopped too)
    except BaseException as e:
        try:
            conn.send(("error", f"{type(e).__name__}: {e}"))
        except (OSError, ValueError):
            pass
    finally:
        if em is not None:
            em.close()
            try:
                conn.send(("report", em.report()))
            except (OSError, ValueError):
                pass
        conn.close()


class EcuProcess:
    """The ECU process (see module docstring): started at once, ready when the constructor returns."""

    def __init__(self, robot: Robot, channel: str, plant: PlantOptions | None = None, seed: int = 0,
                 host_period: float = 5e-3, injections: list[Injection] | tuple[Injection, ...] = ()) -> None:
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_ecu_main, name="msk-ecus", daemon=True,
                                   args=(child, channel, robot, plant or PlantOptions(), seed, host_period,
                                         list(injections)))
        self.process.start()
        child.close()
        self.report: EcuReport | None = None
        self.error: str | None = None
        self._closed = False
        #: the plant's description, as the ECU process built it (friction model, force sensor)
        self.plant_info: dict[str, Any] = dict(self._expect("ready", START_TIMEOUT)[1])

    @property
    def pid(self) -> int | None:
        return self.process.pid

    def _expect(self, what: str, timeout: float) -> Any:
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise FaultError("emulator", f"the ECU process did not answer ({what}) within {timeout:.0f} s",
                                 source="emulator")
            try:
                ready = self._conn.poll(min(left, 0.1))
            except (OSError, ValueError):
                ready = False
            if ready:
                try:
                    msg = self._conn.recv()
                except (EOFError, OSError) as e:
                    raise FaultError("emulator", f"the ECU process ended (exit code {self.process.exitcode})",
                                     source="emulator") from e
                if msg[0] == what:
                    return msg
                if msg[0] == "error":
                    self.error = msg[1]
                    raise FaultError("emulator", f"the emulated ECUs stopped: {msg[1]}", source="emulator")
                if msg[0] == "report":
                    self.report = msg[1]
            elif not self.process.is_alive():
                raise FaultError("emulator", f"the ECU process ended (exit code {self.process.exitcode})",
                                 source="emulator")

    def send(self, *msg: Any) -> None:
        try:
            self._conn.send(msg)
        except (OSError, ValueError) as e:
            raise FaultError("emulator", f"the ECU process is gone (exit code {self.process.exitcode})",
                             source="emulator") from e

    def check(self) -> None:
        """Raise if the ECU process failed (cheap: one poll of the pipe)."""
        if self.error is not None:
            raise FaultError("emulator", f"the emulated ECUs stopped: {self.error}", source="emulator")
        try:
            ready = self._conn.poll(0)
        except (OSError, ValueError):
            ready = True
        if ready:
            try:
                msg = self._conn.recv()
            except (EOFError, OSError):
                msg = ("error", f"the ECU process ended (exit code {self.process.exitcode})")
            if msg[0] == "error":
                self.error = str(msg[1])
                raise FaultError("emulator", f"the emulated ECUs stopped: {self.error}", source="emulator")
            if msg[0] == "report":
                self.report = msg[1]

    def close(self) -> EcuReport | None:
        """Stop the ECUs (motors off), collect their report, end the process.  Safe twice."""
        if self._closed:
            return self.report
        self._closed = True
        try:
            self._conn.send(("close",))
            deadline = time.monotonic() + 10.0
            while self.report is None and time.monotonic() < deadline:
                if self._conn.poll(0.1):
                    msg = self._conn.recv()
                    if msg[0] == "report":
                        self.report = msg[1]
                elif not self.process.is_alive():
                    break
        except (EOFError, OSError, ValueError):
            pass
        finally:
            self._conn.close()
            self.process.join(timeout=5.0)
            if self.process.is_alive():
                self.process.kill()
                self.process.join(timeout=5.0)
        return self.report


class RemoteEcus:
    """What the host sees of the ECU process: ``report`` (an :class:`EcuReport`) once the link closed."""

    def __init__(self, proc: EcuProcess) -> None:
        self.proc = proc
        info = proc.plant_info  # the run log's metadata names the plant behind the ECUs
        self.plant = SimpleNamespace(friction=SimpleNamespace(name=info["friction"]),
                                     force_sensor=info["force_sensor"])

    @property
    def report(self) -> EcuReport | None:
        return self.proc.report

    def silence_node(self, node: int, t: float) -> None:
        """ecu-silent: staged by the ECU process itself, on its own clock (given at its start)."""

    def nan_sensor(self, muscle: int) -> None:
        """sensor-nan: staged by the ECU process itself, on its own clock (given at its start)."""

    def rupture_tendon(self, muscle: int) -> None:
        """rupture: staged by the ECU process itself, on its own clock (given at its start)."""

    def slip_tendon(self, muscle: int, slip: float) -> None:
        """slip: staged by the ECU process itself, on its own clock (given at its start)."""

    @property
    def counters(self) -> Any:
        r = self.proc.report
        return r.counters if r is not None else _Counters(0)

    def motors_all_off(self) -> bool:
        r = self.proc.report
        return r is not None and not any(r.motors_enabled) and \
            all(s in (EcuState.OFF.value, EcuState.ERROR.value) for s in r.states)


class ProcessLink(Link):
    """The host's link to an :class:`EcuProcess` on a :class:`~msk.deploy.broker.Broker` (real time)."""

    realtime = True

    def __init__(self, proc: EcuProcess, broker: Broker) -> None:
        self.proc = proc
        self.broker = broker
        self.emulator = RemoteEcus(proc)
        self._niceness = raise_priority(rt_priority=HOST_RT_PRIORITY)  # against the wall clock from now on

    def place(self, alpha0: np.ndarray | None, forces: float | np.ndarray) -> None:
        self.proc.send("place", None if alpha0 is None else np.asarray(alpha0), forces)
        self.proc._expect("placed", 30.0)

    def go(self) -> None:
        self.proc.send("go", time.monotonic())

    def check(self) -> None:
        self.proc.check()

    def close(self) -> None:
        try:
            self.proc.close()
        finally:
            self.broker.close()
            restore_priority(self._niceness)
            self._niceness = None


def heartbeat_jitter(report: EcuReport | None, host_period: float) -> dict[str, float] | None:
    """The host's period as the bus stamped its HeartBeat frames: p50/p99/max of |interval - period| [s]."""
    if report is None or not report.heartbeat_intervals:
        return None
    j = np.abs(np.asarray(report.heartbeat_intervals) - host_period)
    return {"p50": float(np.percentile(j, 50)), "p99": float(np.percentile(j, 99)), "max": float(j.max())}

