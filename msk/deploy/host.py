"""The host-side CAN driver: the :class:`~msk.backend.backend.Backend` that controllers and ``msk collect``
talk to when ``--target can``.

Lifetime (a context manager; :meth:`shutdown` is safe twice and leaves the motors off):

1. bring-up (:meth:`start`): HeartBeat, then every muscle's MuscleInit sequence (first ... last); each ECU
   must answer with a MuscleStatus (Ack init) and, after MuscleOn, with MuscleStatus (Ack on) and its first
   MuscleSensor frame.  A muscle that does not answer within ``reply_timeout`` is a bring-up failure
   (:class:`~msk.deploy.bus.BusError`, exit 2, naming the ECU), motors off;
2. :meth:`configure` loads the controller's low-level law the same way (MuscleInit ... MuscleOn);
3. every high-level period: :meth:`command` sends each muscle's MuscleCommand, :meth:`step` broadcasts
   the HeartBeat, waits for the period to pass (lockstep with emulated ECUs, or the wall clock) and decodes
   what arrived: MuscleSensor, MuscleStatus, the joint frames;
4. faults: a muscle whose MuscleSensor misses 3 periods in a row (kind ``ecu-silent``, or ``heartbeat-loss``
   when the host's own heartbeat had stopped; lockstep counts the host's periods, real time judges the
   frames' bus timestamps after reading everything queued, so a late host is not an ECU's silence), a
   non-finite sensor value (``sensor-nan``; it never reaches a command) and a non-finite command end the
   job: MuscleOff to all, wait for the acknowledgements, then :class:`~msk.core.errors.FaultError` (exit 1);
5. :meth:`shutdown` (end, fault, Ctrl-C or SIGTERM): MuscleOff to every muscle, retried and, for a
   fail-silent ECU, re-armed with the motor off within the 200 ms heartbeat timeout
   (:meth:`_switch_off_all`); each acknowledgement counted; close the CAN log and the bus.

Real time, the host counts its own lateness: :meth:`deadline` (step latency, overruns, the heartbeat's
jitter on the bus).

Garbage (unknown identifiers, wrong lengths) is counted and ignored (:attr:`counters`).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import can
import numpy as np

from msk.backend.backend import Backend, BusSummary, Measurement
from msk.backend.faults import Injection
from msk.core.errors import FaultError, InputError
from msk.deploy import protocol as pr
from msk.deploy.bus import BusClock, BusError, BusRecorder, GarbageSource
from msk.ecu import low_level as ll
from msk.ecu.state import HEARTBEAT_TIMEOUT
from msk.model.robot import Robot

#: A muscle whose sensor frames miss this many periods in a row is a fault.
MISSED_PERIODS = 3
#: Real time: a bus on which *no* ECU has sent a sensor frame for this long is a fault [s] (half the ECUs'
#: heartbeat timeout).  One ECU silent while the others talk is judged by :data:`MISSED_PERIODS`; every ECU
#: silent at once is what a stalled reader looks like as well (the host's receive path, the PC's bus
#: adapter, and in emulation the ECU or broker process, which a virtual machine stops for up to 24 ms now
#: and then: docs/can.md), so it is given until the ECUs' own watchdog would be halfway.
BUS_SILENT = HEARTBEAT_TIMEOUT / 2
#: The bus-garbage drill lasts this long [s] (a few bursts per period).
GARBAGE_DURATION = 1.0
#: Every stop: MuscleOff to every muscle, repeated to the ones that have not acknowledged, all within the
#: ECUs' heartbeat timeout (200 ms); each round waits this long [s] for the acknowledgements.
OFF_ROUND = 0.05


class Link:
    """How the host's time relates to the ECUs': real hardware runs against the wall clock."""

    realtime = True
    emulator: Any = None

    def place(self, alpha0: np.ndarray | None, forces: float | np.ndarray) -> None:
        """Power-on set-up of a simulated robot (nothing on hardware: the limb is where it is)."""

    def exchange(self) -> None:
        """Let the ECUs answer what was sent (lockstep: they handle it now)."""

    def go(self) -> None:
        """The run begins (real-time emulation: its thread starts)."""

    def period(self, t_end: float) -> None:
        """Robot time advances to ``t_end`` (lockstep: the emulated ECUs run the period)."""

    def check(self) -> None:
        """Raise if the other side failed."""

    def close(self) -> None:
        """Release what the link owns."""


class EmulatorLink(Link):
    """Emulated ECUs on the same python-can bus: lockstep with simulated time (default) or real time."""

    def __init__(self, emulator: Any, realtime: bool = False) -> None:
        self.emulator = emulator
        self.realtime = bool(realtime)

    def place(self, alpha0: np.ndarray | None, forces: float | np.ndarray) -> None:
        self.emulator.place(alpha0, forces)
        if self.realtime:  # powered on: the ECUs answer from now on, robot time runs from go()
            self.emulator.start_realtime()

    def exchange(self) -> None:
        if not self.realtime:
            self.emulator.poll()

    def go(self) -> None:
        if self.realtime:
            self.emulator.release_time()

    def period(self, t_end: float) -> None:
        if not self.realtime:
            self.emulator.advance_to(t_end)

    def check(self) -> None:
        e = self.emulator.thread_error
        if e is not None:
            if isinstance(e, FaultError):
                raise e
            raise FaultError("emulator", f"the emulated ECUs stopped: {e}", source="emulator") from e

    def close(self) -> None:
        self.emulator.close()


class CanBackend(Backend):
    """The host's CAN driver (see module docstring)."""

    target = "can"

    def __init__(self, robot: Robot, bus: can.BusABC, link: Link | None = None, host_period: float = 5e-3,
                 ecu_period: float = 1e-3, injections: list[Injection] | tuple[Injection, ...] = (),
                 can_log: str | Path | None = None, reply_timeout: float = 0.1,
                 garbage: GarbageSource | None = None) -> None:
        super().__init__(robot, host_period, ecu_period)
        self.bus = bus
        self.link = link or Link()
        self.proto = pr.Protocol()
        self.addresses = pr.robot_addresses(robot)
        self._index = {a: i for i, a in enumerate(self.addresses)}
        self.joints = robot.skeleton.joints
        self.reply_timeout = float(reply_timeout)
        self._garbage = garbage
        self._garbage_until = -np.inf
        m, sk = self.m, robot.skeleton
        self.theta = np.full(m, np.nan)
        self.theta_dot = np.full(m, np.nan)
        self.force = np.full(m, np.nan)
        self.current = np.full(m, np.nan)
        self.voltage = np.full(m, np.nan)
        self._last_seen = np.full(m, -1, dtype=np.int64)
        self._seen_stamp = np.full(m, -np.inf)  # real time: the bus timestamp of each muscle's last sensor frame
        # real time, the host's own stalls (see _own_stall): their total [s], its value when each muscle's last
        # sensor frame was read, the frames read since the last judgement, when that judgement was made
        self.stalled = 0.0
        self._stalled_at_seen = np.zeros(m)
        self._seen_fresh = np.zeros(m, dtype=bool)
        self._judged: float | None = None
        self._quiet_last = np.zeros(m)
        self.clock = BusClock()
        self._latency: list[float] = []  # real time: each period's commands sent, after the period began [s]
        self._going = False
        self.alpha = sk.neutral()
        self.v = np.full(sk.nv, np.nan)
        self.joint_time = np.full(len(self.joints), -np.inf)
        self.joint_fresh = np.zeros(len(self.joints), dtype=bool)
        self._joint_seen = np.zeros(len(self.joints), dtype=bool)
        self._acks: dict[int, set[int]] = {pr.ACK_INIT: set(), pr.ACK_ON: set(), pr.ACK_OFF: set()}
        self._ctype = np.zeros(m, dtype=np.int64)
        self._switched_off: set[int] = set()   # muscles switched off during the run (switch_off: a rupture)
        #: muscle name -> robot time [s] its MuscleOff was acknowledged (switch_off)
        self.switched_off_t: dict[str, float] = {}
        self._t = 0.0
        self._period = 0
        self._seq = 0
        self._heartbeat = True
        self._hb_counter = 0
        self.t_last_heartbeat: float | None = None
        self.off_acknowledged: list[str] = []
        self.off_unacknowledged: list[str] = []
        self.off_rearmed: list[str] = []
        self.t_last_heartbeat_wall: float | None = None
        self.t_heartbeat_stopped_wall: float | None = None  # heartbeat-loss: time.time() of the last heartbeat
        self.inject(injections)  # refused (exit 2) before the CAN log is opened
        self._can_log = str(can_log) if can_log else None
        self._wall0 = time.perf_counter()
        self.recorder = BusRecorder(can_log, time.time()) if can_log else None

    # ---- frames -----------------------------------------------------------------------------------------
    @property
    def counters(self) -> pr.Counters:
        return self.proto.counters

    def _send(self, frame: can.Message) -> None:
        try:
            self.bus.send(frame)
        except can.CanError as e:
            raise FaultError("bus", f"CAN send failed at t = {self._t:.3f} s: {e}", t=self._t, source="bus") from e
        if self.recorder is not None:
            self.recorder.record(frame, self._t, rx=False)

    def _drain(self, timeout: float = 0.0) -> None:
        """Handle every frame that has arrived (waiting up to ``timeout`` [s] for the first)."""
        frame = self.bus.recv(timeout=timeout)
        while frame is not None:
            self.clock.observe(frame.timestamp)
            self._handle(frame)  # (before the recorder restamps the frame with robot time)
            if self.recorder is not None:
                self.recorder.record(frame, self._t, rx=True)
            frame = self.bus.recv(timeout=0.0)

    def _handle(self, frame: can.Message) -> None:
        d = self.proto.decode(frame)
        if d is None:
            return
        v = d.values
        if d.name == "MuscleSensor":
            i = self._index.get(d.address)
            if i is None:
                return
            self.theta[i] = v["Theta"]
            self.theta_dot[i] = v["ThetaDot"]
            f = float(v["Force"])
            self.force[i] = np.nan if f >= pr.FORCE_INVALID - 1e-9 else f
            self._last_seen[i] = self._period
            self._seen_stamp[i] = frame.timestamp
            self._seen_fresh[i] = True
        elif d.name == "MuscleStatus":
            i = self._index.get(d.address)
            if i is None:
                return
            self.current[i] = v["Current"]
            self.voltage[i] = v["Voltage"]
            ack = int(v["Ack"])
            if ack in self._acks:
                self._acks[ack].add(i)
        elif d.name in ("JointAngle", "JointQuat", "JointQuatInfo"):
            n = d.address
            if n >= len(self.joints):
                return
            j = self.joints[n]
            if d.name == "JointQuat":
                q = np.array([v["X"], v["Y"], v["Z"], v["W"]])
                nrm = float(np.linalg.norm(q))
                self.alpha[j.idx_q:j.idx_q + 4] = q / nrm if nrm > 0 else np.nan
                self._joint_seen[n] = True
                return
            self.joint_time[n] = self._t - float(v["Age"])
            self.joint_fresh[n] = bool(v["Fresh"])
            valid = bool(v["VelocityValid"])
            if d.name == "JointAngle":
                self.alpha[j.idx_q] = v["Angle"]
                self.v[j.idx_v] = v["Velocity"] if valid else np.nan
                self._joint_seen[n] = True
            else:
                self.v[j.idx_v:j.idx_v + 3] = [v["Wx"], v["Wy"], v["Wz"]] if valid else np.nan

    def _await(self, ack: int, indices: list[int], timeout: float | None = None) -> list[int]:
        """Wait up to ``timeout`` (``reply_timeout``) for the MuscleStatus replies ``ack`` of ``indices``;
        the missing."""
        self.link.exchange()
        deadline = time.perf_counter() + (self.reply_timeout if timeout is None else timeout)
        while True:
            self._drain(timeout=0.0 if not self.link.realtime else 2e-3)
            missing = [i for i in indices if i not in self._acks[ack]]
            if not missing or time.perf_counter() > deadline:
                return missing
            if not self.link.realtime:
                self.link.exchange()
                time.sleep(1e-4)

    def _who(self, i: int) -> str:
        mu = self.robot.muscles[i]
        return f"ECU node {mu.ecu_node} channel {mu.ecu_channel} ({mu.name})"

    def _heartbeat_frame(self, record: bool = True) -> None:
        self._send(self.proto.encode("HeartBeat", 0, {"Counter": self._hb_counter % 256}))
        self._hb_counter += 1
        if record:  # (not the stop's own heartbeats)
            self.t_last_heartbeat = self._t
            self.t_last_heartbeat_wall = time.time()

    def _load_law(self, mode: np.ndarray, gains: np.ndarray) -> None:
        """MuscleInit first ... last for every muscle, then MuscleOn; every reply checked (bring-up)."""
        idx = list(range(self.m))
        self._heartbeat_frame()
        self._acks[pr.ACK_INIT].clear()
        for i in idx:
            for frame in self.proto.init_frames(self.addresses[i], int(mode[i]), gains[i]):
                self._send(frame)
        missing = self._await(pr.ACK_INIT, idx)
        if missing:
            self._bring_up_failed(missing, "MuscleInit")
        self._acks[pr.ACK_ON].clear()
        for i in idx:
            self._send(self.proto.encode("MuscleOn", self.addresses[i], {"Confirm": pr.CONFIRM}))
        missing = self._await(pr.ACK_ON, idx)
        if missing:
            self._bring_up_failed(missing, "MuscleOn")
        self._last_seen[:] = self._period
        self._seen_stamp[:] = self.clock.now()
        for i in idx:
            self._ctype[i] = pr.control_type(int(mode[i]), gains[i])

    def _bring_up_failed(self, missing: list[int], what: str) -> None:
        self._switch_off_all()
        names = "; ".join(self._who(i) for i in missing[:4]) + (f" and {len(missing) - 4} more" if len(missing) > 4
                                                                 else "")
        raise BusError(f"bring-up failed: {names} did not answer {what} within {self.reply_timeout * 1e3:.0f} ms "
                       f"(is it powered, on the bus, and is robot.toml's ecu node right?); motors off")

    def _switch_off_all(self) -> list[int]:
        """MuscleOff to every muscle, each acknowledgement counted; returns the muscles that did not
        acknowledge.

        Within the ECUs' heartbeat timeout (200 ms, a HeartBeat with every round): MuscleOff to all; again
        to the ones that did not acknowledge; then the ones still silent are re-armed with the motor off
        (MuscleInit of the "off" law, which brings an ECU out of its fail-silent Error state into Off,
        Fig. B.1) and sent MuscleOff once more.  Which muscles never acknowledged is kept in
        :attr:`off_unacknowledged` (and which needed re-arming in :attr:`off_rearmed`)."""
        self._acks[pr.ACK_OFF].clear()
        missing = list(range(self.m))
        rearmed: list[int] = []
        for attempt in range(3):
            self._heartbeat_frame(record=False)
            if attempt == 2:  # fail-silent ECUs answer only a new MuscleInit(first): re-arm, motor off
                rearmed = list(missing)
                seqs = [self.proto.init_frames(self.addresses[i], ll.MODE_OFF, np.zeros(ll.G)) for i in missing]
                for seq in seqs:
                    self._send(seq[0])
                self._heartbeat_frame(record=False)  # recorded in Initialize: the ECU reaches Off fresh
                for seq in seqs:
                    for frame in seq[1:]:
                        self._send(frame)
                self._heartbeat_frame(record=False)
            for i in missing:
                self._send(self.proto.encode("MuscleOff", self.addresses[i], {"Confirm": pr.CONFIRM}))
            missing = self._await(pr.ACK_OFF, missing, OFF_ROUND if attempt < 2 else 2 * OFF_ROUND)
            if not missing:
                break
        names = self.robot.muscle_names
        self.off_acknowledged = [names[i] for i in range(self.m) if i not in missing]
        self.off_unacknowledged = [names[i] for i in missing]
        done = set(self.off_rearmed) | {names[i] for i in rearmed if i not in missing}  # (over every stop)
        self.off_rearmed = [n for n in names if n in done]
        return missing

    # ---- Backend implementation -------------------------------------------------------------------------
    def _start(self, alpha0: np.ndarray | None, forces: float | np.ndarray) -> Measurement:
        self.link.place(alpha0, forces)
        self._load_law(np.full(self.m, ll.MODE_OFF), np.zeros((self.m, ll.G)))
        self._drain()
        if not self._joint_seen.all():
            deadline = time.perf_counter() + self.reply_timeout
            while not self._joint_seen.all() and time.perf_counter() < deadline:
                self._drain(timeout=2e-3)
            if not self._joint_seen.all():
                names = [j.name for j, s in zip(self.joints, self._joint_seen, strict=True) if not s]
                self._switch_off_all()
                raise BusError(f"bring-up failed: no joint-sensor frames for {', '.join(names)} within "
                               f"{self.reply_timeout * 1e3:.0f} ms; motors off")
        self._going = False
        return self._measurement()

    def _go(self) -> None:
        """Robot time starts with the first period (real time: the wall clock from now)."""
        self._going = True
        self.link.go()
        self._wall0 = time.perf_counter()
        self._seen_stamp[:] = self.clock.now()  # silence is judged from here on
        self._judged = None
        self._stalled_at_seen[:] = self.stalled

    def _configure(self, mode: np.ndarray, gains: np.ndarray) -> None:
        self._load_law(mode, gains)

    def _command(self, setpoint: np.ndarray) -> None:
        if not np.all(np.isfinite(setpoint)):
            bad = [self.robot.muscles[i].name for i in np.nonzero(~np.all(np.isfinite(setpoint), axis=1))[0]]
            self._raise_fault("nonfinite-command", "host", f"a non-finite command for {', '.join(bad)} was not sent")
        if not self._going:
            self._go()
        self._seq += 1
        for i, a in enumerate(self.addresses):
            if self._ctype[i]:
                self._send(self.proto.command_frame(a, int(self._ctype[i]), setpoint[i], self._seq))
        if self.link.realtime:
            self._latency.append(time.perf_counter() - (self._wall0 + self._t))

    def _time(self) -> float:
        return self._t

    # ---- fault drills ---------------------------------------------------------------------------------------
    def _check_injection(self, inj: Injection) -> None:
        if inj.kind in ("ecu-silent", "sensor-nan") and self.link.emulator is None:  # (real time: the ECU process)
            raise InputError(f"--inject {inj.kind}: staged by the emulated ECUs (--emulate-ecus); on a robot, "
                             "unplug the ECU or the sensor instead")
        if inj.kind in ("rupture", "slip") and self.link.emulator is None:
            raise InputError(f"--inject {inj.kind}: staged by the emulated ECUs' plant (--emulate-ecus); a robot's "
                             "tendons are not the host's to break")
        if inj.kind == "bus-garbage" and self._garbage is None:
            raise InputError("--inject bus-garbage: needs a bus handle of its own for the garbage "
                             "(give the injection to msk.deploy.target.can_backend)")

    def _stop_heartbeat(self, t: float) -> None:
        self._heartbeat = False
        self.t_heartbeat_stopped_wall = self.t_last_heartbeat_wall

    def _silence_node(self, node: int, t: float) -> None:
        self.link.emulator.silence_node(node, t)

    def _nan_sensor(self, muscle: int, t: float) -> None:
        self.link.emulator.nan_sensor(muscle)

    def _bus_garbage(self, t: float) -> None:
        self._garbage_until = t + GARBAGE_DURATION

    def _rupture_tendon(self, muscle: int, t: float) -> None:
        self.link.emulator.rupture_tendon(muscle)

    def _slip_tendon(self, muscle: int, slip: float, t: float) -> None:
        self.link.emulator.slip_tendon(muscle, slip)

    def _switch_off(self, muscle: int) -> None:
        """MuscleOff to one muscle (retried once), its acknowledgement awaited; no MuscleCommand to it from
        now on.  An ECU that does not acknowledge ends the job (kind ``bus``): its motor may still run."""
        self._ctype[muscle] = 0
        if muscle in self._switched_off:
            return
        for _attempt in range(2):
            self._acks[pr.ACK_OFF].discard(muscle)
            self._send(self.proto.encode("MuscleOff", self.addresses[muscle], {"Confirm": pr.CONFIRM}))
            if not self._await(pr.ACK_OFF, [muscle], OFF_ROUND):
                self._switched_off.add(muscle)
                self.switched_off_t[self.robot.muscle_names[muscle]] = round(self._t, 9)
                return
        self._raise_fault("bus", self._who(muscle), f"{self._who(muscle)} did not acknowledge MuscleOff")

    def _step(self) -> Measurement:
        if not self._going:
            self._go()
        t0 = self._t
        t1 = t0 + self.host_period
        if self._heartbeat:
            self._heartbeat_frame()
        if self._garbage is not None and t0 < self._garbage_until:
            self._garbage.burst()
        self.link.period(t1)
        self._period += 1
        self._t = t1
        if self.link.realtime:
            deadline = self._wall0 + t1 + 0.4 * self.host_period
            while True:
                left = deadline - time.perf_counter()
                if left <= 0:
                    break
                self._drain(timeout=min(left, 1e-3))
        self._drain()  # everything queued is read before the ECUs are judged
        self.link.check()
        if self.link.realtime:
            missed, quiet = silent_muscles(self._quiet(), self.host_period)
        else:
            missed = np.nonzero(self._period - self._last_seen >= MISSED_PERIODS)[0]
            quiet = f"for {MISSED_PERIODS} periods"
        if missed.size:
            i = int(missed[0])
            if self.link.realtime:
                q = self._quiet_last
                quiet += f"; its last {q[i] * 1e3:.1f} ms ago on the bus, the newest {q.min() * 1e3:.1f} ms ago"
                if self.stalled:
                    quiet += f", the host stalled {self.stalled * 1e3:.0f} ms in all"

            if not self._heartbeat:
                kind, why = "heartbeat-loss", "after the host's heartbeat stopped"
            else:
                kind, why = "ecu-silent", "the ECU went silent" if missed.size < self.m else "the bus went silent"
            self._raise_fault(kind, f"node {self.robot.muscles[i].ecu_node}",
                              f"{self._who(i)} sent no sensor frame {quiet} ({why})",
                              motors_off=(self.t_last_heartbeat + HEARTBEAT_TIMEOUT + self.host_period
                                          if kind == "heartbeat-loss" and self.t_last_heartbeat is not None
                                          else None))
        bad = np.nonzero(~np.isfinite(self.force) | ~np.isfinite(self.theta))[0]
        if bad.size:
            i = int(bad[0])
            self._raise_fault("sensor-nan", f"node {self.robot.muscles[i].ecu_node}",
                              f"{self._who(i)} reports an invalid sensor value")
        return self._measurement()

    def _quiet(self) -> np.ndarray:
        """Real time: how long each muscle has been quiet on the bus [s], by the frames' timestamps, less the
        time the host itself was stalled since (:attr:`stalled`: a gap of more than two periods between two
        of its judgements counts beyond one period).  A host that was not running could not read; the
        frames it had not read are read first (a stall of the host alone), and when the whole machine
        stopped, the ECUs' frames of that time come once it runs again."""
        now = time.perf_counter()
        if self._judged is not None and now - self._judged > 2 * self.host_period:
            self.stalled += now - self._judged - self.host_period
        self._judged = now
        self._stalled_at_seen[self._seen_fresh] = self.stalled  # (read after the stall)
        self._seen_fresh[:] = False
        self._quiet_last = self.clock.now() - self._seen_stamp - (self.stalled - self._stalled_at_seen)
        return self._quiet_last

    def _raise_fault(self, kind: str, source: str, what: str, motors_off: float | None = None) -> None:
        t = self._t
        self._switch_off_all()
        raise FaultError(kind, f"fault at t = {t:.3f} s: {what}; motors off", t=t, source=source,
                         t_motors_off=min(t, motors_off) if motors_off is not None else t)

    def _measurement(self) -> Measurement:
        fresh = self.joint_fresh.copy()
        self.joint_fresh[:] = False
        return Measurement(t=self._t, alpha=self.alpha.copy(), v=self.v.copy(), joint_time=self.joint_time.copy(),
                           joint_fresh=fresh, theta=self.theta.copy(), theta_dot=self.theta_dot.copy(),
                           force=self.force.copy(), current=self.current.copy(), voltage=self.voltage.copy())

    def _shutdown(self) -> None:
        try:
            try:
                self._switch_off_all()
            except Exception:  # the bus itself failed: the ECUs' heartbeat timeout switches them off
                pass
        finally:
            if self.recorder is not None:
                self.recorder.close()
            if self._garbage is not None:
                self._garbage.close()
            self.link.close()
            self.bus.shutdown()

    def summary(self) -> BusSummary:
        """Bus figures for the run summary: frames logged, garbage ignored, saturated values."""
        em = self.link.emulator
        report = getattr(em, "report", None)
        return BusSummary(self.can_log, self.recorder.frames if self.recorder else None, self.counters.to_dict(),
                          em.counters.garbage if em is not None else None, len(self.off_acknowledged),
                          list(self.off_unacknowledged), list(self.off_rearmed), self.deadline(),
                          ecu_figures(report, self.t_heartbeat_stopped_wall) if report is not None else None,
                          dict(self.switched_off_t))

    def deadline(self) -> dict[str, Any] | None:
        """Real time: the host's deadline figures [s]: each period's commands sent, after the period began
        (``step_latency`` p50/p99/max), ``overruns`` (commands later than their period's end) and, where the
        ECUs report it, ``jitter_p99``: the host's period as the bus stamped its HeartBeat frames
        (|interval - period|, 99th percentile).  None in lockstep."""
        if not self.link.realtime:
            return None
        lat = np.asarray(self._latency)
        out: dict[str, Any] = {"period": self.host_period, "periods": int(lat.size)}
        if lat.size:
            out["step_latency"] = {"p50": float(np.percentile(lat, 50)), "p99": float(np.percentile(lat, 99)),
                                   "max": float(lat.max())}
        out["overruns"] = int(np.sum(lat > self.host_period))
        out["stalled"] = self.stalled
        report = getattr(self.link.emulator, "report", None)
        hb = np.asarray(getattr(report, "heartbeat_intervals", []) or [])
        out["jitter_p99"] = float(np.percentile(np.abs(hb - self.host_period), 99)) if hb.size else None
        return out


def silent_muscles(quiet: np.ndarray, period: float) -> tuple[np.ndarray, str]:
    """Real time: the muscles judged silent, from how long each has been quiet on the bus [s] (the bus's
    clock, the host's own stalls taken out: :meth:`CanBackend._quiet`), and for how long, in words.

    Fig. B.1's rule: a muscle is silent when it has sent nothing for :data:`MISSED_PERIODS` periods *while
    another has talked* (the newest frame on the bus is at least two periods newer than its last one: a
    reader stalled in the middle of one period's frames is not an ECU's silence).  When no muscle has sent
    anything for :data:`BUS_SILENT`, all of them are."""
    if not quiet.size:
        return np.arange(0), ""
    if quiet.min() > BUS_SILENT:
        return np.arange(quiet.size), f"for {BUS_SILENT * 1e3:.0f} ms"
    silent = (quiet > MISSED_PERIODS * period) & (quiet - quiet.min() >= 2 * period)
    return np.nonzero(silent)[0], f"for {MISSED_PERIODS} periods"


def ecu_figures(report: Any, t_last_heartbeat_wall: float | None) -> dict[str, Any]:
    """The emulated ECUs' own figures at the end (real time): their states, whether any motor still runs,
    the lag of their robot time behind the wall clock and, after a heartbeat-loss drill, when the last motor
    went off after the host's last heartbeat [s, wall clock]."""
    offs = [t for t in report.motor_off_wall if t is not None]
    reasons = getattr(report, "error_reasons", None) or []
    return {"states": list(report.states), "motors_on": int(sum(report.motors_enabled)),
            "error_reasons": list(reasons),
            "lag_max": report.lag_max, "garbage": report.garbage, "commands": report.commands,
            "motors_off_after_last_heartbeat": (max(offs) - t_last_heartbeat_wall
                                                if offs and t_last_heartbeat_wall is not None else None)}
