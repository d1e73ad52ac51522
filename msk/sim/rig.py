"""The simulated robot as seen from its ECUs and sensors: the plant, one Fig. B.1 state machine per muscle,
the joint sensors, and the random sources of the sensor noise.

Two hosts use it: :class:`msk.sim.backend.SimBackend` (the host calls the rig directly) and
:class:`msk.deploy.emulator.EmulatedEcus` (the host talks to the rig's ECUs over a python-can bus).  Both
see the same plant, the same ECU laws and the same noise for one seed.

Determinism: one seed feeds every random source (force-sensor noise, joint-sensor noise) through numpy's
PCG64 generator in a fixed order, so one seed gives one result, bit for bit.
"""

from __future__ import annotations

import numpy as np

from msk.core.errors import InputError
from msk.ecu.state import EcuStateMachine
from msk.model.robot import Robot
from msk.sim.plant import Plant, PlantOptions, TickRecord
from msk.sim.sensors import JointReading, JointSensors


class SimRig:
    """Plant + emulated ECUs' state machines + joint sensors (see module docstring)."""

    def __init__(self, robot: Robot, options: PlantOptions | None = None, seed: int = 0) -> None:
        self.robot = robot
        self.options = options or PlantOptions()
        self.seed = int(seed)
        self.m = len(robot.muscles)
        self.plant = Plant(robot, self.options)
        self._rng_force = np.random.default_rng([self.seed, 1])
        self._rng_joint = np.random.default_rng([self.seed, 2])
        self.sensors = JointSensors(robot, self.options.ecu_period, self._rng_joint,
                                    ideal=not self.options.sensor_noise, offset=self.options.joint_offset)
        self.fsm = [EcuStateMachine(mu.name) for mu in robot.muscles]
        self._force_noise = robot.sensors.force_noise if self.options.sensor_noise else 0.0
        #: muscles whose force sensor reads NaN (fault drills)
        self.nan_muscles: set[int] = set()
        self.ticked = False

    @property
    def t(self) -> float:
        """Robot time [s]."""
        return self.plant.state.t

    def reset(self, alpha0: np.ndarray | None, forces: float | np.ndarray = 0.0) -> None:
        """Put the robot at rest at ``alpha0`` (default: the neutral pose) with each tendon holding ``forces``
        [N]; the joint sensors record the initial pose."""
        sk = self.robot.skeleton
        a0 = sk.neutral() if alpha0 is None else np.asarray(alpha0, dtype=float)
        if a0.shape != (sk.nq,):
            raise InputError(f"initial configuration must have {sk.nq} entries, got {a0.shape}")
        self.plant.reset(a0, forces=forces)
        s = self.plant.state
        self.sensors.record(np.array([s.t]), s.alpha[None, :], s.v[None, :])
        self.ticked = False

    def sync_motors(self) -> None:
        """Only ECUs in their On state drive their motors (Fig. B.1: motorOff on entry to Off and Error)."""
        self.plant.enabled[:] = [f.motor_on for f in self.fsm]

    def advance(self, n: int) -> TickRecord:
        """Run ``n`` ECU ticks (laws + plant); the joint sensors record every tick."""
        noise = (self._rng_force.normal(0.0, self._force_noise, (n, self.m)) if self._force_noise > 0 else None)
        rec = self.plant.run_ticks(n, noise)
        self.sensors.record(rec.t, rec.alpha, rec.v)
        self.ticked = True
        return rec

    def muscle_readings(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """What each ECU's sensors read after the last tick: theta [rad], theta_dot [rad/s], force [N],
        current [A] (before the first tick: the plant's state directly)."""
        p = self.plant
        meas = p.meas
        if self.ticked:
            theta, force = meas[:, 0].copy(), meas[:, 3].copy()
        else:
            theta = p.state.theta.copy()
            force = (p.f_load if p.force_sensor == "load-end" else p.f_drive).copy()
        for i in self.nan_muscles:
            force[i] = np.nan
        return theta, meas[:, 1].copy(), force, meas[:, 2].copy()

    def joints(self) -> JointReading:
        """The joint sensors' newest samples at the current robot time."""
        return self.sensors.read(self.plant.state.t)
