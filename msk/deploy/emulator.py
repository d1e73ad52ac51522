"""Emulated ECUs on a python-can bus, with the simulator's plant behind them.

Each muscle has the Fig. B.1 state machine (:mod:`msk.ecu.state`) and runs the same low-level laws
as the simulator's ECUs (:mod:`msk.ecu.low_level`, inside :class:`msk.sim.plant.Plant`); a joint-sensor
node sends the joint sensors' samples.  Everything the host knows comes over the bus, decoded from the
frames of :mod:`msk.deploy.protocol`:

* MuscleInit first ... last loads a muscle's law (mode and gains) into its ECU; the reply is a MuscleStatus;
* MuscleOn / MuscleOff switch the motor (replies: MuscleStatus);
* MuscleCommand sets the law's references, held until the next command;
* HeartBeat: an ECU that misses it for more than 200 ms goes to Error (motor off, silent);
* every high-level period each replying ECU sends its MuscleSensor frame (theta, theta_dot, force at the
  period's last tick), every tenth period a MuscleStatus (state, mean current and voltage); the joint-sensor
  node sends JointAngle / JointQuat + JointQuatInfo.

Time: :meth:`EmulatedEcus.advance_to` runs the plant up to a robot time (lockstep with the host, the
default), or :meth:`start_realtime` runs it in a thread against the wall clock.  Garbage frames (unknown
identifiers, wrong lengths) are counted and ignored; they never stop an ECU.
"""

from __future__ import annotations

import threading
import time

import can
import numpy as np

from msk.deploy import protocol as pr
from msk.ecu import low_level as ll
from msk.ecu.state import STATE_CODES, EcuState
from msk.model.robot import Robot
from msk.sim.plant import PlantOptions
from msk.sim.rig import SimRig

#: MuscleStatus every this many high-level periods (besides the replies).
STATUS_EVERY = 10


class EmulatedEcus:
    """The robot's ECUs and joint-sensor node on ``bus`` (see module docstring)."""

    def __init__(self, robot: Robot, bus: can.BusABC, options: PlantOptions | None = None, seed: int = 0,
                 host_period: float = 5e-3) -> None:
        self.robot = robot
        self.bus = bus
        self.rig = SimRig(robot, options, seed)
        self.plant = self.rig.plant
        self.fsm = self.rig.fsm
        self.proto = pr.Protocol()
        self.m = len(robot.muscles)
        self.addresses = pr.robot_addresses(robot)
        self._index = {a: i for i, a in enumerate(self.addresses)}
        self.host_period = float(host_period)
        ratio = self.host_period / self.rig.options.ecu_period
        self.ticks_per_period = int(round(ratio))
        self._params = np.full((self.m, pr.INIT_COUNT), np.nan)
        self._ctype = np.zeros(self.m, dtype=np.int64)
        self._period = 0
        self._volt_mean = np.zeros(self.m)
        self._saturated = np.zeros(self.m, dtype=bool)
        #: ECU nodes that are dead (unpowered, or silent after an ecu-silent drill): they ignore the bus
        self.dead_nodes: set[int] = set()
        self.foreign = 0          # frames for addresses that are not this robot's muscles
        self.commands = 0         # MuscleCommand frames executed
        self._lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._time_running = threading.Event()
        self._t_wall0 = 0.0
        self._t_sim0 = 0.0
        self.thread_error: BaseException | None = None

    @property
    def t(self) -> float:
        return self.rig.t

    @property
    def counters(self) -> pr.Counters:
        return self.proto.counters

    # ---- power on ---------------------------------------------------------------------------------------
    def place(self, alpha0: np.ndarray | None, forces: float | np.ndarray = 0.0) -> None:
        """Power on with the limb at rest at ``alpha0`` and each tendon at ``forces`` [N] (the simulation's
        set-up; on a robot the limb is wherever it is): every ECU Uninitialized, motors off."""
        with self._lock:
            self.rig.reset(alpha0, forces)
            self.rig.sync_motors()
            self._send_joints()

    # ---- the bus ----------------------------------------------------------------------------------------
    def _send(self, name: str, address: int, values: dict[str, float]) -> None:
        self.bus.send(self.proto.encode(name, address, values))

    def _status(self, i: int, ack: int) -> None:
        f = self.fsm[i]
        if not f.replies or self.robot.muscles[i].ecu_node in self.dead_nodes:
            return
        self._send("MuscleStatus", self.addresses[i], {
            "State": STATE_CODES[f.state], "ErrorCode": f.error_code, "Ack": ack, "InitCount": f.init_count,
            "Current": float(self.plant.meas[i, ll.M_CURRENT]) if self.rig.ticked else 0.0,
            "Voltage": float(self._volt_mean[i]), "Seq": self._period % 256})

    def poll(self) -> int:
        """Handle every frame waiting on the bus at the current robot time; returns how many."""
        n = 0
        with self._lock:
            while True:
                frame = self.bus.recv(timeout=0.0)
                if frame is None:
                    break
                n += 1
                self._handle(frame)
            self.rig.sync_motors()
        return n

    def _handle(self, frame: can.Message) -> None:
        d = self.proto.decode(frame)
        if d is None:
            return
        t = self.rig.t
        if d.name == "HeartBeat":
            for f in self.fsm:
                f.heartbeat(t)
            return
        if d.name not in ("MuscleInit", "MuscleOn", "MuscleOff", "MuscleCommand"):
            return  # ECU -> host traffic of other nodes
        i = self._index.get(d.address)
        if i is None:
            self.foreign += 1
            return
        if self.robot.muscles[i].ecu_node in self.dead_nodes:
            return
        f = self.fsm[i]
        v = d.values
        if d.name == "MuscleInit":
            idx, part, count = int(v["Index"]), int(v["Part"]), int(v["Count"])
            if part in (pr.PART_FIRST, pr.PART_FIRST_LAST):
                self._params[i] = np.nan
            f.init_msg(pr.PART_NAMES[part], t, idx, count)
            completed = part in (pr.PART_LAST, pr.PART_FIRST_LAST) and f.state is EcuState.OFF
            if (f.state is EcuState.INITIALIZE or completed) and idx < pr.INIT_COUNT:
                self._params[i, idx] = float(v["Value"])
            if completed:
                self._load(i, t)
                self._status(i, pr.ACK_INIT)
        elif d.name in ("MuscleOn", "MuscleOff"):
            if int(v["Confirm"]) != pr.CONFIRM:
                self.proto.counters.undecodable += 1
                return
            if d.name == "MuscleOn":
                f.on_msg(t)
                self._status(i, pr.ACK_ON)
                if f.replies:  # the first readings come with the acknowledgement
                    self._send_sensor(i, *self.rig.muscle_readings()[:3])
            else:
                f.off_msg(t)
                self._status(i, pr.ACK_OFF)
        else:
            ctype = int(v["ControlType"])
            if f.command_msg(t, type_matches=ctype == self._ctype[i]):
                pr.Protocol.command_setpoint(v, self.plant.setpoint[i])
                self.commands += 1

    def _load(self, i: int, t: float) -> None:
        """MuscleInit(last): the parameters become the muscle's law, or the sequence was a protocol error."""
        p = self._params[i]
        if p.shape[0] != pr.INIT_COUNT or not np.all(np.isfinite(p)) or int(p[0]) not in ll.MODE_NAMES:
            self.fsm[i].protocol_error(t, "protocol error: MuscleInit parameters incomplete or invalid")
            return
        mode = int(p[0])
        self.plant.configure_ecu(i, mode, p[1:])
        self.plant.setpoint[i] = 0.0
        self._ctype[i] = pr.control_type(mode, p[1:])

    # ---- fault drills (scheduled by the host's backend, msk.backend.faults.InjectionSchedule) ------------
    def silence_node(self, node: int, t: float) -> None:
        """ecu-silent: ECU ``node`` fails at robot time ``t`` [s] (Error, motors off) and ignores the bus."""
        with self._lock:
            self.dead_nodes.add(node)
            for f, mu in zip(self.fsm, self.robot.muscles, strict=True):
                if mu.ecu_node == node:
                    f.hardware_failure(t, "ECU stopped answering (injected)")

    def nan_sensor(self, muscle: int) -> None:
        """sensor-nan: muscle index ``muscle``'s force sensor reads NaN from now on."""
        with self._lock:
            self.rig.nan_muscles.add(muscle)

    def rupture_tendon(self, muscle: int) -> None:
        """rupture: muscle index ``muscle``'s tendon breaks now (:meth:`msk.sim.plant.Plant.rupture`: no force
        at either end, the motor spins free); its ECU runs on, as a real one would, until told MuscleOff."""
        with self._lock:
            self.plant.rupture(muscle)

    def slip_tendon(self, muscle: int, slip: float) -> None:
        """slip: muscle index ``muscle``'s tendon slips ``slip`` [m] on its spindle now
        (:meth:`msk.sim.plant.Plant.slip`)."""
        with self._lock:
            self.plant.slip(muscle, slip)

    # ---- time -------------------------------------------------------------------------------------------

    def advance_to(self, t_end: float) -> None:
        """Handle the frames on the bus, then run the plant high-level period by period up to robot time
        ``t_end`` [s], sending each period's sensor frames at its end."""
        with self._lock:
            self.poll()
            while self.rig.t < t_end - 1e-9:
                self._period_step()

    def _period_step(self) -> None:
        t0 = self.rig.t
        for f in self.fsm:
            f.tick(t0)
        self.rig.sync_motors()
        rec = self.rig.advance(self.ticks_per_period)
        self._period += 1
        self._volt_mean[:] = rec.voltage.mean(axis=0)
        self._saturated[:] = np.abs(rec.voltage[-1]) >= self.plant.gains[:, ll.G_VLIM] - 1e-9
        self._send_sensors()

    def _send_sensor(self, i: int, theta: np.ndarray, theta_dot: np.ndarray, force: np.ndarray) -> None:
        f = self.fsm[i]
        fi = force[i]
        self._send("MuscleSensor", self.addresses[i], {
            "Theta": theta[i], "ThetaDot": theta_dot[i],
            "Force": min(max(fi, 0.0), pr.FORCE_INVALID - 0.01) if np.isfinite(fi) else pr.FORCE_INVALID,
            "Seq": self._period % 16, "State": STATE_CODES[f.state], "Saturated": int(self._saturated[i])})

    def _send_sensors(self) -> None:
        theta, theta_dot, force, _ = self.rig.muscle_readings()
        for i, f in enumerate(self.fsm):
            if not f.replies or f.state not in (EcuState.OFF, EcuState.ON) or \
                    self.robot.muscles[i].ecu_node in self.dead_nodes:
                continue
            self._send_sensor(i, theta, theta_dot, force)
            if self._period % STATUS_EVERY == 0:
                self._status(i, pr.ACK_PERIODIC)
        self._send_joints()

    def _send_joints(self) -> None:
        jr = self.rig.joints()
        t = self.rig.t
        for n, j in enumerate(self.robot.skeleton.joints):
            age = max(t - float(jr.sample_time[n]), 0.0)
            vj = jr.v[j.idx_v:j.idx_v + j.nv]
            valid = bool(np.all(np.isfinite(vj)))
            if j.kind == "spherical":
                q = jr.alpha[j.idx_q:j.idx_q + 4]
                self._send("JointQuat", n, {"X": q[0], "Y": q[1], "Z": q[2], "W": q[3]})
                w = vj if valid else np.zeros(3)
                self._send("JointQuatInfo", n, {"Age": age, "Fresh": int(jr.fresh[n]), "VelocityValid": int(valid),
                                                "Wx": w[0], "Wy": w[1], "Wz": w[2]})
            else:
                self._send("JointAngle", n, {"Angle": jr.alpha[j.idx_q], "Velocity": vj[0] if valid else 0.0,
                                             "Age": age, "Fresh": int(jr.fresh[n]), "VelocityValid": int(valid)})

    # ---- real time --------------------------------------------------------------------------------------
    def start_realtime(self) -> None:
        """Answer the bus from a thread: frames at once; robot time runs against the wall clock once
        :meth:`release_time` is called (one high-level period per host period of wall time)."""
        if self._thread is not None:
            return
        self.plant.run_ticks(0)  # load the compiled kernels now, not in the first real-time period
        self._stop.clear()
        self._time_running.clear()
        self._thread = threading.Thread(target=self._realtime_loop, name="msk-emulated-ecus", daemon=True)
        self._thread.start()

    def release_time(self) -> None:
        """Real time: robot time starts to run now."""
        self._t_wall0 = time.perf_counter()
        self._t_sim0 = self.rig.t
        self._time_running.set()

    def _realtime_loop(self) -> None:
        try:
            while not self._stop.is_set():
                if self._time_running.is_set():
                    with self._lock:
                        self.poll()
                        due = self._t_sim0 + (time.perf_counter() - self._t_wall0)
                        while self.rig.t + self.host_period <= due + 1e-9:
                            self._period_step()
                            self.poll()
                # host frames are handled as they arrive, between the periods
                frame = self.bus.recv(timeout=min(self.host_period / 5, 1e-3))
                if frame is not None:
                    with self._lock:
                        self._handle(frame)
                        self.rig.sync_motors()
        except BaseException as e:  # reported by the host, which stops the run
            self.thread_error = e

    def close(self) -> None:
        """Stop the real-time thread, motors off, and leave the bus.  Safe twice."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self.plant.enabled[:] = False
        self.bus.shutdown()
