"""The simulator behind the :class:`~msk.backend.backend.Backend` interface: the host calls the
:class:`~msk.sim.rig.SimRig` (plant, emulated ECUs with the state machine of Fig. B.1, joint sensors)
directly, without a bus; fault injection for drills and tests.

``bus-garbage`` needs a bus and is refused here (``--target can`` has it, :mod:`msk.deploy`).
"""

from __future__ import annotations

import numpy as np

from msk.backend.backend import Backend, Measurement
from msk.backend.faults import Injection
from msk.core.errors import FaultError, InputError
from msk.ecu.state import EcuState
from msk.model.robot import Robot
from msk.sim.plant import PlantOptions
from msk.sim.rig import SimRig


class SimBackend(Backend):
    """The built-in simulator as a backend (see module docstring)."""

    def __init__(self, robot: Robot, options: PlantOptions | None = None, host_period: float = 5e-3,
                 seed: int = 0, injections: list[Injection] | tuple[Injection, ...] = ()) -> None:
        options = options or PlantOptions()
        super().__init__(robot, host_period, options.ecu_period)
        self.options = options
        self.seed = int(seed)
        self.rig = SimRig(robot, options, seed)
        self.plant = self.rig.plant
        self.sensors = self.rig.sensors
        self.fsm = self.rig.fsm
        self._heartbeat = True
        self._period = 0
        self.inject(injections)

    # ---- Backend implementation --------------------------------------------------------------------------
    def _start(self, alpha0: np.ndarray | None, forces: float | np.ndarray) -> Measurement:
        self.rig.reset(alpha0, forces)
        t = self.rig.t
        for f in self.fsm:
            f.initialize(t)
            f.on_msg(t)
        self.rig.sync_motors()
        meas = self._measurement(np.zeros(self.m))
        # the initial state is known: row 0 of a run log gets the load-end force too, not NaN
        meas.extra["force_load"] = np.array(self.plant.f_load, dtype=float)
        meas.extra["force_drive"] = np.array(self.plant.f_drive, dtype=float)
        return meas

    def _configure(self, mode: np.ndarray, gains: np.ndarray) -> None:
        t = self.rig.t
        was_on = [f.motor_on for f in self.fsm]
        self.plant.configure_ecus(mode, gains)
        for f, on in zip(self.fsm, was_on, strict=True):
            f.initialize(t)
            if on or not self._started:
                f.on_msg(t)
        self.rig.sync_motors()

    def _command(self, setpoint: np.ndarray) -> None:
        self.plant.setpoint[:] = setpoint

    def _time(self) -> float:
        return self.rig.t

    def _shutdown(self) -> None:
        self.shutdown_motors()
        self.plant.voltage[:] = 0.0

    # ---- fault drills ---------------------------------------------------------------------------------------
    def _stop_heartbeat(self, t: float) -> None:
        self._heartbeat = False

    def _silence_node(self, node: int, t: float) -> None:
        for f, mu in zip(self.fsm, self.robot.muscles, strict=True):
            if mu.ecu_node == node:
                f.hardware_failure(t, "ECU stopped answering (injected)")

    def _nan_sensor(self, muscle: int, t: float) -> None:
        self.rig.nan_muscles.add(muscle)

    def _rupture_tendon(self, muscle: int, t: float) -> None:
        self.plant.rupture(muscle)

    def _slip_tendon(self, muscle: int, slip: float, t: float) -> None:
        self.plant.slip(muscle, slip)

    def _switch_off(self, muscle: int) -> None:
        self.fsm[muscle].off_msg(self.rig.t)
        self.rig.sync_motors()

    def _bus_garbage(self, t: float) -> None:  # pragma: no cover - refused by validate_injection
        raise InputError("--inject bus-garbage: the simulator has no bus; use --target can")

    def _step(self) -> Measurement:
        t0 = self.rig.t
        self._period += 1
        nan = self.rig.nan_muscles
        # the host broadcasts its heartbeat every period; the ECUs' 200 ms timeout is checked every 10 ms
        # (the state machines are Python objects: no need to touch them at the 200 Hz rate)
        if self._period % 2 == 0 or nan or not self._heartbeat:
            for f in self.fsm:
                if self._heartbeat:
                    f.heartbeat(t0)
                f.tick(t0)
            # an ECU whose force sensor fails (NaN) detects a hardware failure and goes silent
            for i in nan:
                self.fsm[i].hardware_failure(t0, "force sensor reads NaN (injected)")
            self.rig.sync_motors()
        rec = self.rig.advance(self.ticks_per_period)
        # the period's mean voltage: numpy's mean (sum over the ticks, then / their count), without its wrapper
        volt = np.add.reduce(rec.voltage, axis=0)
        volt /= rec.voltage.shape[0]
        meas = self._measurement(volt, copy=False)
        meas.extra["force_load"] = rec.f_load[-1].copy()
        meas.extra["force_drive"] = rec.f_drive[-1].copy()
        self._detect_faults(meas.t)
        return meas

    def _detect_faults(self, t: float) -> None:
        """The host notices ECUs that stopped replying (fail-silent, Fig. B.1) and ends the job."""
        error = EcuState.ERROR
        for f in self.fsm:
            if f.state is error:
                break
        else:
            return
        silent = [(f, mu) for f, mu in zip(self.fsm, self.robot.muscles, strict=True) if not f.replies]
        if not silent:
            return
        f, mu = silent[0]
        reason = f.error_reason or "error state"
        if "HeartBeat" in reason:
            kind = "heartbeat-loss"
        elif "NaN" in reason:
            kind = "sensor-nan"
        else:
            kind = "ecu-silent"
        self.shutdown_motors()
        raise FaultError(kind, f"fault at t = {t:.3f} s: ECU node {mu.ecu_node} ({mu.name}) stopped replying "
                               f"({reason}); motors off", t=t, source=f"ECU node {mu.ecu_node} ({mu.name}): {reason}",
                         t_motors_off=f.t_error if f.t_error is not None else t)

    def shutdown_motors(self) -> None:
        for f in self.fsm:
            f.off_msg(self.rig.t)
        self.plant.enabled[:] = False

    def _measurement(self, voltage: np.ndarray, copy: bool = True) -> Measurement:
        jr = self.rig.joints()
        theta, theta_dot, force, current = self.rig.muscle_readings()
        return Measurement(t=self.rig.t, alpha=jr.alpha, v=jr.v, joint_time=jr.sample_time, joint_fresh=jr.fresh,
                           theta=theta, theta_dot=theta_dot, force=force, current=current,
                           voltage=np.asarray(voltage, dtype=float).copy() if copy else voltage)
