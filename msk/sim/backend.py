"""The simulator behind the :class:`~msk.control.backend.Backend` interface: plant, emulated ECUs with the
state machine of Fig. B.1, joint sensors, and fault injection for drills and tests.

Determinism: one seed feeds every random source (force-sensor noise, joint-sensor noise) through numpy's
PCG64 generator in a fixed order, so one seed gives one result, bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from msk.control.backend import Backend, Measurement
from msk.deploy.ecu_state import EcuStateMachine
from msk.errors import FaultError, InputError
from msk.model.robot import Robot
from msk.sim.plant import Plant, PlantOptions
from msk.sim.sensors import JointSensors

INJECTION_KINDS = ("heartbeat-loss", "ecu-silent", "sensor-nan", "bus-garbage")


@dataclass(frozen=True)
class Injection:
    """A fault to inject at robot time ``t`` [s]: ``kind`` with an optional ``arg`` (a node or a muscle)."""

    kind: str
    t: float
    arg: str | None = None

    @staticmethod
    def parse(spec: str) -> Injection:
        """``KIND[:ARG]@T``, e.g. ``heartbeat-loss@2.0``, ``ecu-silent:3@1.5``, ``sensor-nan:biceps@4``."""
        if "@" not in spec:
            raise InputError(f"--inject {spec!r}: expected KIND[:ARG]@T, e.g. heartbeat-loss@2.0")
        what, _, t_s = spec.rpartition("@")
        kind, _, arg = what.partition(":")
        if kind not in INJECTION_KINDS:
            raise InputError(f"--inject {spec!r}: unknown fault kind {kind!r}; valid: {', '.join(INJECTION_KINDS)}")
        try:
            t = float(t_s)
        except ValueError:
            raise InputError(f"--inject {spec!r}: {t_s!r} is not a time in seconds") from None
        if kind in ("ecu-silent", "sensor-nan") and not arg:
            raise InputError(f"--inject {spec!r}: {kind} needs an argument ({kind}:NODE@T or {kind}:MUSCLE@T)")
        return Injection(kind, t, arg or None)


class SimBackend(Backend):
    """The built-in simulator as a backend (see module docstring)."""

    def __init__(self, robot: Robot, options: PlantOptions | None = None, host_period: float = 5e-3,
                 seed: int = 0, injections: list[Injection] | tuple[Injection, ...] = ()) -> None:
        options = options or PlantOptions()
        super().__init__(robot, host_period, options.ecu_period)
        self.options = options
        self.seed = int(seed)
        self.plant = Plant(robot, options)
        self._rng_force = np.random.default_rng([self.seed, 1])
        self._rng_joint = np.random.default_rng([self.seed, 2])
        self.sensors = JointSensors(robot, options.ecu_period, self._rng_joint, ideal=not options.sensor_noise)
        self.fsm = [EcuStateMachine(mu.name) for mu in robot.muscles]
        self._force_noise = robot.sensors.force_noise if options.sensor_noise else 0.0
        self.injections = sorted(injections, key=lambda i: i.t)
        for inj in self.injections:
            self._validate_injection(inj)
        self._pending = list(self.injections)
        self._heartbeat = True
        self._period = 0
        self._nan_muscles: set[int] = set()
        self.fault: dict[str, object] | None = None

    def _validate_injection(self, inj: Injection) -> None:
        if inj.kind == "ecu-silent":
            nodes = {mu.ecu_node for mu in self.robot.muscles}
            if not (inj.arg or "").isdigit() or int(inj.arg or -1) not in nodes:
                raise InputError(f"--inject ecu-silent:{inj.arg}: no ECU node {inj.arg!r}; nodes: "
                                 f"{', '.join(str(n) for n in sorted(nodes))}")
        if inj.kind == "sensor-nan" and inj.arg not in self.robot.muscle_names:
            raise InputError(f"--inject sensor-nan:{inj.arg}: unknown muscle; muscles: "
                             f"{', '.join(self.robot.muscle_names)}")

    # ---- Backend implementation --------------------------------------------------------------------------
    def _start(self, alpha0: np.ndarray | None, forces: float | np.ndarray) -> Measurement:
        sk = self.robot.skeleton
        a0 = sk.neutral() if alpha0 is None else np.asarray(alpha0, dtype=float)
        if a0.shape != (sk.nq,):
            raise InputError(f"initial configuration must have {sk.nq} entries, got {a0.shape}")
        self.plant.reset(a0, forces=forces)
        t = self.plant.state.t
        for f in self.fsm:
            f.initialize(t)
            f.on_msg(t)
        self.plant.enabled[:] = [f.motor_on for f in self.fsm]
        s = self.plant.state
        self.sensors.record(np.array([t]), s.alpha[None, :], s.v[None, :])
        return self._measurement(np.zeros(self.m))

    def _configure(self, mode: np.ndarray, gains: np.ndarray) -> None:
        t = self.plant.state.t
        was_on = [f.motor_on for f in self.fsm]
        self.plant.configure_ecus(mode, gains)
        for f, on in zip(self.fsm, was_on, strict=True):
            f.initialize(t)
            if on or not self._started:
                f.on_msg(t)
        self.plant.enabled[:] = [f.motor_on for f in self.fsm]

    def _command(self, setpoint: np.ndarray) -> None:
        self.plant.setpoint[:] = setpoint

    def _time(self) -> float:
        return self.plant.state.t

    def _shutdown(self) -> None:
        t = self.plant.state.t
        for f in self.fsm:
            f.off_msg(t)
        self.plant.enabled[:] = False
        self.plant.voltage[:] = 0.0

    def _apply_injections(self, t1: float) -> None:
        """Fire, once each and in time order, the injections due before robot time ``t1`` [s]."""
        while self._pending and self._pending[0].t < t1:
            inj = self._pending.pop(0)
            if inj.kind == "heartbeat-loss":
                self._heartbeat = False
            elif inj.kind == "ecu-silent":
                node = int(inj.arg or 0)
                for f, mu in zip(self.fsm, self.robot.muscles, strict=True):
                    if mu.ecu_node == node:
                        f.hardware_failure(inj.t, "ECU stopped answering (injected)")
            elif inj.kind == "sensor-nan":
                self._nan_muscles.add(self.robot.muscle_names.index(inj.arg or ""))
            elif inj.kind == "bus-garbage":
                for f in self.fsm:
                    f.protocol_error(inj.t, "malformed frame on the bus (injected)")

    def _step(self) -> Measurement:
        p = self.plant
        t0 = p.state.t
        n = self.ticks_per_period
        self._apply_injections(t0 + self.host_period)
        self._period += 1
        # the host broadcasts its heartbeat every period; the ECUs' 200 ms timeout is checked every 10 ms
        # (the state machines are Python objects: no need to touch them at the 200 Hz rate)
        if self._period % 2 == 0 or self._nan_muscles or not self._heartbeat:
            for f in self.fsm:
                if self._heartbeat:
                    f.heartbeat(t0)
                f.tick(t0)
            # an ECU whose force sensor fails (NaN) detects a hardware failure and goes silent
            for i in self._nan_muscles:
                self.fsm[i].hardware_failure(t0, "force sensor reads NaN (injected)")
            p.enabled[:] = [f.motor_on for f in self.fsm]
        noise = (self._rng_force.normal(0.0, self._force_noise, (n, self.m)) if self._force_noise > 0 else None)
        rec = p.run_ticks(n, noise)
        self.sensors.record(rec.t, rec.alpha, rec.v)
        meas = self._measurement(rec.voltage.mean(axis=0))
        meas.extra["force_load"] = rec.f_load[-1].copy()
        meas.extra["force_drive"] = rec.f_drive[-1].copy()
        self._detect_faults(meas.t)
        return meas

    def _detect_faults(self, t: float) -> None:
        """The host notices ECUs that stopped replying (fail-silent, Fig. B.1) and ends the job."""
        silent = [(f, mu) for f, mu in zip(self.fsm, self.robot.muscles, strict=True) if not f.replies]
        if not silent:
            return
        f, mu = silent[0]
        reason = f.error_reason or "error state"
        if "HeartBeat" in reason:
            kind = "heartbeat-loss"
        elif "NaN" in reason:
            kind = "sensor-nan"
        elif "malformed" in reason:
            kind = "bus-garbage"
        else:
            kind = "ecu-silent"
        self.shutdown_motors()
        self.fault = {"kind": kind, "source": f"ECU node {mu.ecu_node} ({mu.name}): {reason}",
                      "t_detected": t, "t_motors_off": f.t_error if f.t_error is not None else t}
        raise FaultError(kind, f"fault at t = {t:.3f} s: ECU node {mu.ecu_node} ({mu.name}) stopped replying "
                               f"({reason}); motors off", t=t, source=f"node {mu.ecu_node}")

    def shutdown_motors(self) -> None:
        for f in self.fsm:
            f.off_msg(self.plant.state.t)
        self.plant.enabled[:] = False

    def _measurement(self, voltage: np.ndarray) -> Measurement:
        p = self.plant
        t = p.state.t
        jr = self.sensors.read(t)
        meas = p.meas
        theta = meas[:, 0].copy()
        force = meas[:, 3].copy()
        if not self._started:
            # before the first tick the ECUs report their sensors directly
            theta = p.state.theta.copy()
            force = (p.f_load if p.force_sensor == "load-end" else p.f_drive).copy()
        for i in self._nan_muscles:
            force[i] = np.nan
        return Measurement(t=t, alpha=jr.alpha, v=jr.v, joint_time=jr.sample_time, joint_fresh=jr.fresh,
                           theta=theta, theta_dot=meas[:, 1].copy(), force=force, current=meas[:, 2].copy(),
                           voltage=np.asarray(voltage, dtype=float).copy())
