"""``msk run``: a controller on a backend, along a trajectory, with state estimation, a safety guard, the
run/1 log and the run summary of docs/contracts.md.

The loop, once per high-level period (5 ms):

1. estimate the state: joint sensors, velocities where a sensor reports them, the high-gain observer of
   Eq. 8.1-8.2 for the slow joints (the Anthrob's 60 Hz shoulder motion capture), backward differences
   elsewhere;
2. the trajectory's reference (Eq. 5.37-5.39) and the controller's high-level step -> ECU setpoints;
3. the guard: commanded forces are clamped to [f_min, f_max] (the force distribution and the ECUs), the
   ECUs clamp the voltage; a tracking error or a state outside its bounds ends the run as a fault
   (motors off, exit 1, the log kept);
4. one log row; the backend advances one period.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from msk.backend.backend import Backend, Measurement
from msk.control.controller import Controller, HostState
from msk.core.errors import FaultError, InputError
from msk.core.interrupt import DeferredInterrupt
from msk.core.jsonsafe import json_safe
from msk.io.parquet import ParquetLog
from msk.io.runlog import SCHEMA, joints_metadata, run_columns
from msk.io.session import alpha_to_columns
from msk.model.robot import Robot
from msk.report.metrics import latency_stats


@dataclass
class Guard:
    """Bounds that end a run as a fault: the norm of the Eq. 5.23 error [rad] and of the velocity [rad/s]."""

    max_error: float = 1.0
    max_velocity: float = 20.0


@dataclass
class RunResult:
    """The run summary of docs/contracts.md (``to_dict``) plus the controller's own figures."""

    controller: str
    robot: str
    target: str
    exit_reason: str
    fault: dict[str, Any] | None
    duration: float
    wall_time: float
    step_latency: dict[str, float]
    log: str
    can_log: str | None
    metrics: list[dict[str, Any]]
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def real_time_factor(self) -> float:
        return self.duration / self.wall_time if self.wall_time > 0 else float("inf")

    def to_dict(self) -> dict[str, Any]:
        return {"controller": self.controller, "robot": self.robot, "target": self.target,
                "exit_reason": self.exit_reason, "fault": self.fault, "duration": self.duration,
                "wall_time": self.wall_time, "real_time_factor": self.real_time_factor,
                "step_latency": self.step_latency, "log": self.log, "can_log": self.can_log,
                "metrics": self.metrics, **self.extra}


class StateEstimator:
    """Joint state for the controller: sensors, the high-gain observer for the configured joints, backward
    differences where neither gives a velocity."""

    def __init__(self, robot: Robot, host_period: float, observer: Any = None) -> None:
        self.sk = robot.skeleton
        self.dt = host_period
        self.observer = observer
        self._prev: np.ndarray | None = None

    def estimate(self, meas: Measurement, accel_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        alpha = self.sk.normalize(meas.alpha)
        v = np.array(meas.v, dtype=float)
        missing = ~np.isfinite(v)
        if missing.any():
            diff = self.sk.difference(self._prev, alpha) / self.dt if self._prev is not None else np.zeros_like(v)
            v[missing] = diff[missing]
        self._prev = alpha
        if self.observer is not None:
            est = self.observer.step(alpha, gamma0=accel_ref, v_meas=np.where(missing, np.nan, v))
            return self.sk.normalize(est.alpha), np.array(est.v)
        return alpha, v


def run_controller(robot: Robot, controller: Controller, backend: Backend, trajectory: Any, log_path: Path,
                   target: str, observer: Any = None, guard: Guard | None = None,
                   metadata: dict[str, Any] | None = None,
                   progress: Callable[[float, float], None] | None = None) -> RunResult:
    """Run ``controller`` on ``backend`` along ``trajectory`` and write the run/1 log to ``log_path``."""
    guard = guard or Guard()
    sk = robot.skeleton
    host_period = backend.host_period
    if abs(host_period - controller.host_period) > 1e-12:
        raise InputError(f"the controller's host period ({controller.host_period} s) differs from the backend's "
                         f"({host_period} s)")
    gen = trajectory.generator(host_period)
    n = gen.n_ticks
    m = len(robot.muscles)
    cols = run_columns(robot)
    meta = {
        "msk.schema": SCHEMA, "msk.robot": robot.name, "msk.controller": controller.name, "msk.target": target,
        "msk.joints": joints_metadata(robot), "msk.muscles": robot.muscle_names,
        "msk.host_period": str(host_period), "msk.ecu_period": str(backend.ecu_period),
        "msk.trajectory": getattr(trajectory, "name", ""),
        "msk.created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }
    meta.update(metadata or {})
    estimator = StateEstimator(robot, host_period, observer)
    latencies = np.zeros(n)
    exit_reason, fault = "completed", None
    wall0 = time.perf_counter()
    duration = 0.0
    k_done = 0
    t0 = 0.0
    # initial pose and tension: the trajectory's start, each muscle at the static forces that hold it
    alpha0 = sk.normalize(trajectory.start)
    L0 = controller.kin.jacobian(alpha0)
    f0 = controller.distributor.solve(L0, sk.gravity(alpha0)).f
    log = ParquetLog(log_path, cols, meta, rows_per_group=1000)
    row = np.empty(len(cols))
    nq, nv = sk.nq, sk.nv
    # no garbage-collector pauses inside the control loop: the loop's objects are freed by reference
    # counting; what forms cycles is collected when the run ends
    import gc

    gc_was_enabled = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    # Ctrl-C ends the loop between two periods (never inside a log write or a bus exchange), and the
    # shutdown below runs to its end
    ctrl_c = DeferredInterrupt().__enter__()
    try:
        meas = backend.start(alpha0, forces=f0)
        backend.configure(controller.low_level_mode, controller.ecu_gains())
        t0 = meas.t
        ref = gen.at(0)
        alpha, v = estimator.estimate(meas, ref.a)
        controller.reset(HostState(meas.t, alpha, v, meas.theta, meas.theta_dot, meas.force))
        for k in range(n):
            ctrl_c.check()
            tic = time.perf_counter()
            ref = gen.at(k)
            alpha, v = estimator.estimate(meas, ref.a)
            if not (np.all(np.isfinite(alpha)) and np.all(np.isfinite(meas.force))):
                raise FaultError("sensor-nan", f"non-finite sensor reading at t = {meas.t - t0:.3f} s", t=meas.t,
                                 source="sensors")
            state = HostState(meas.t - t0, alpha, v, meas.theta, meas.theta_dot, meas.force)
            cmd = controller.step(state, ref)
            backend.command(cmd.setpoint)
            latencies[k] = time.perf_counter() - tic
            dq_fixed = sk.error_fixed(alpha, ref.alpha)
            # log row: state at the start of the period, the reference, the command
            row[0], row[1] = meas.t - t0, ref.rep
            i = 2
            row[i:i + nq] = alpha_to_columns(robot, alpha)
            i += nq
            row[i:i + nq] = alpha_to_columns(robot, ref.alpha)
            i += nq
            row[i:i + nv] = v
            i += nv
            row[i:i + nv] = ref.v
            i += nv
            row[i:i + nv] = dq_fixed
            i += nv
            row[i:i + m] = meas.force
            i += m
            row[i:i + m] = cmd.force_ref
            i += m
            row[i:i + m] = meas.extra.get("force_load", np.full(m, np.nan))
            i += m
            row[i:i + m] = meas.theta
            i += m
            row[i:i + m] = meas.voltage
            i += m
            row[i] = float(cmd.qp_fallback)
            row[i + 1] = latencies[k]
            row[i + 2] = float(latencies[k] > host_period)
            log.append(row)
            k_done = k + 1
            dq = cmd.info.get("dq")  # the controllers' own Eq. 5.23 error, else computed here
            err = float(np.linalg.norm(sk.error(alpha, ref.alpha) if dq is None else dq))
            if err > guard.max_error or float(np.linalg.norm(v)) > guard.max_velocity:
                what = (f"tracking error {err:.3f} rad > {guard.max_error} rad" if err > guard.max_error
                        else f"joint speed {np.linalg.norm(v):.2f} rad/s > {guard.max_velocity} rad/s")
                raise FaultError("bound-exceeded", f"{what} at t = {meas.t - t0:.3f} s; motors off",
                                 t=meas.t - t0, source="guard")
            meas = backend.step()
            duration = meas.t - t0
            if progress is not None:
                progress(duration, n * host_period)
    except KeyboardInterrupt:
        exit_reason = "interrupted"
    except FaultError as e:
        exit_reason = "fault"
        bfault = getattr(backend, "fault", None)
        fault = dict(bfault) if bfault else {"kind": e.kind, "source": e.source, "t_detected": e.t,
                                             "t_motors_off": e.t}
        if bfault:  # the backend reports robot time; the summary counts from the run's start
            fault["t_detected"] = float(fault["t_detected"]) - t0
            fault["t_motors_off"] = float(fault["t_motors_off"]) - t0
        fault["message"] = e.message
    finally:
        if gc_was_enabled:
            gc.enable()
        gc.unfreeze()
        backend.shutdown()
        wall = time.perf_counter() - wall0
        lat = latency_stats(latencies[:k_done]) if k_done else {"p50": 0.0, "p99": 0.0, "max": 0.0, "mean": 0.0}
        ctl_summary = json_safe(controller.summary())
        timing = {**lat, "overruns": int(np.sum(latencies[:k_done] > host_period)), "wall_time": wall,
                  "real_time_factor": duration / wall if wall > 0 else None}
        try:
            log.update_metadata({"msk.timing": json.dumps(timing), "msk.exit_reason": exit_reason,
                                 "msk.fault": json.dumps(fault), "msk.controller_summary":
                                     json.dumps(ctl_summary)})
        finally:
            log.close()
            ctrl_c.__exit__()
    from msk.io.runlog import read_run_log
    from msk.report.metrics import run_metrics

    frame = read_run_log(log_path).frame
    metrics = run_metrics(frame, joints_metadata(robot)) if len(frame) else []
    extra: dict[str, Any] = {"controller_summary": ctl_summary}
    bus_summary = getattr(backend, "summary", None)
    if callable(bus_summary):
        extra["can"] = bus_summary()
    return RunResult(controller.name, robot.name, target, exit_reason, fault, duration, wall,
                     {"p50": lat["p50"], "p99": lat["p99"], "max": lat["max"]}, str(log_path),
                     getattr(backend, "can_log", None), metrics, extra)


@dataclass
class RunConfig:
    """Everything ``msk run`` needs (see ``msk run --help``)."""

    controller: str = "dsc"
    robot: str = "anthrob"
    target: str = "sim"
    jacobian: str | None = None         # a fitted-model directory, "geometric", or None: the robot's shipped
    gains: str | None = None            # gains.toml of msk tune-force, or None: the robot's shipped/default
    control: str | None = None          # a control.toml to use instead of the robot's
    trajectory: str | None = None       # a trajectory file or a name under the robot's trajectories/
    friction: str | None = None
    force_sensor: str | None = None
    muscle_model: str = "full"
    repeat: int | None = None
    seed: int = 0
    output: str | None = None
    overrides: list[str] = field(default_factory=list)   # --set NAME=VALUE: control parameters or options
    injections: list[str] = field(default_factory=list)
    observer: bool | None = None        # None: on where control.toml has an [observer] section
    options: dict[str, Any] = field(default_factory=dict)   # the controller's options (msk.control.options)
    max_error: float = 1.0
    can: Any = None                     # msk.deploy.target.CanOptions for target "can" (None: the defaults)


def resolve_kinematics(robot: Robot, spec: str | None) -> tuple[Any, str]:
    """The muscle kinematics for a run: ``geometric`` (the exact path model of robot.toml), a fitted-model
    directory, or (None) the model shipped in the robot's ``model/`` directory, else geometric."""
    if spec is None:
        shipped = robot.file("model")
        if (shipped / "metadata.json").is_file():
            spec = str(shipped)
        else:
            spec = "geometric"
    if spec == "geometric":
        from msk.model.path import MusclePaths

        return MusclePaths(robot), "geometric"
    from msk.fit import load_muscle_model

    mm = load_muscle_model(spec)
    model_robot = getattr(mm, "robot", None) or getattr(mm, "robot_name", None)
    if model_robot not in (None, robot.name):
        raise InputError(f"--jacobian {spec}: a muscle model of robot {model_robot!r}, not of {robot.name!r}")
    return mm, str(spec)


def resolve_gains(robot: Robot, spec: str | None) -> tuple[Any, str]:
    """The low-level force/position gains: a gains.toml, or (None) the robot's shipped ``gains.toml``, else the
    design from its control.toml defaults."""
    from msk.control.gains import default_gains
    from msk.io.gains_toml import load_gains

    if spec is None:
        shipped = robot.file("gains.toml")
        if shipped.is_file():
            return load_gains(shipped, robot), str(shipped)
        return default_gains(robot), "control.toml defaults"
    return load_gains(spec, robot), spec


def split_settings(controller: str, settings: dict[str, str],
                   options: dict[str, Any] | None = None) -> tuple[dict[str, str], dict[str, Any]]:
    """``--set`` assignments -> (control-parameter overrides, the controller's options, on top of ``options``).

    A name the controller declares as an option is an option; any other must be a control parameter
    (:func:`msk.io.control_toml.resolve_override_key`), else InputError naming it and listing both kinds.
    """
    from msk.control.options import controller_spec
    from msk.io.control_toml import override_keys, resolve_override_key
    from msk.io.fields import unknown_name

    opt_names = controller_spec(controller).options.names()
    params: dict[str, str] = {}
    opts: dict[str, Any] = dict(options or {})
    for key, val in settings.items():
        if key in opt_names:
            opts[key] = val
            continue
        try:
            resolve_override_key(key)
        except InputError as e:
            if "ambiguous" in e.message:
                raise
            msg = unknown_name(f"--set name for controller {controller}:", repr(key), key,
                               [*opt_names, *override_keys()])
            raise InputError(f"{msg.partition(' valid:')[0]} options of {controller}: {', '.join(opt_names)}; "
                             f"control parameters: {', '.join(override_keys())}") from None
        params[key] = val
    return params, opts


def prepare_run(cfg: RunConfig) -> dict[str, Any]:
    """Build robot, parameters, kinematics, controller, backend, trajectory and observer from a config."""
    from msk.control.controller import ControlContext, controller_class
    from msk.control.trajectory import default_trajectory, load_trajectory
    from msk.io.control_toml import load_control_params, parse_overrides
    from msk.model.robot import load_robot

    cls = controller_class(cfg.controller)
    params_set, options = split_settings(cfg.controller, parse_overrides(cfg.overrides), cfg.options)
    robot = load_robot(cfg.robot)
    params = load_control_params(robot, cfg.control)
    if params_set:
        params = params.with_overrides(**params_set)
    traj = load_trajectory(cfg.trajectory, robot, params) if cfg.trajectory else default_trajectory(robot, params)
    if cfg.repeat is not None:
        if cfg.repeat < 1:
            raise InputError(f"--repeat must be at least 1, got {cfg.repeat}")
        import dataclasses

        traj = dataclasses.replace(traj, repetitions=int(cfg.repeat))
    kin, kin_source = resolve_kinematics(robot, cfg.jacobian)
    gains, gains_source = resolve_gains(robot, cfg.gains)
    ctx = ControlContext(robot, params, kin, gains, options)
    controller = cls(ctx)
    if cfg.target not in ("sim", "can"):
        raise InputError(f"--target must be sim or can, got {cfg.target!r}")
    from msk.backend.faults import Injection
    from msk.sim.plant import PlantOptions

    popts = PlantOptions(friction=cfg.friction, force_sensor=cfg.force_sensor, muscle_model=cfg.muscle_model,
                         ecu_period=params.ecu_period)
    injections = [Injection.parse(s) for s in cfg.injections]
    output = Path(cfg.output) if cfg.output else Path(f"msk-run-{robot.name}-{cfg.controller}.parquet")
    if output.is_dir():
        raise InputError(f"-o {output}: is a directory")
    observer = None
    use_obs = cfg.observer if cfg.observer is not None else params.observer is not None
    if use_obs:
        from msk.control.observer import HighGainObserver

        observer = HighGainObserver.from_params(robot.skeleton, params.require("observer"), params.host_period)
    # the backend last: once it exists (a bus may be open) nothing here raises before the run owns it
    backend: Backend
    if cfg.target == "sim":
        from msk.sim.backend import SimBackend

        backend = SimBackend(robot, popts, host_period=params.host_period, seed=cfg.seed, injections=injections)
        plant_meta = {**popts.to_dict(), "friction": backend.plant.friction.name,
                      "force_sensor": backend.plant.force_sensor, "seed": cfg.seed}
    else:
        import dataclasses

        from msk.deploy.target import CanOptions, can_backend, default_can_log

        copts = cfg.can or CanOptions()
        if copts.can_log is None:
            copts = dataclasses.replace(copts, can_log=default_can_log(output))
        backend = can_backend(robot, copts, popts, params.host_period, cfg.seed, injections)
        em = backend.link.emulator
        plant_meta = {"interface": copts.interface, "channel": copts.channel, "emulated": em is not None,
                      "realtime": copts.realtime, "seed": cfg.seed}
        if em is not None:
            plant_meta.update({**popts.to_dict(), "friction": em.plant.friction.name,
                               "force_sensor": em.plant.force_sensor})
    meta = {"msk.plant": plant_meta, "msk.kinematics": kin_source, "msk.gains": gains_source,
            "msk.control": str(params.path) if params.path else "", "msk.overrides": list(cfg.overrides),
            "msk.observer": observer is not None, "msk.injections": list(cfg.injections),
            "msk.can_log": getattr(backend, "can_log", None) or ""}
    return {"robot": robot, "params": params, "trajectory": traj, "controller": controller, "backend": backend,
            "observer": observer, "output": output, "metadata": meta}


def execute_run(cfg: RunConfig, progress: Callable[[float, float], None] | None = None) -> RunResult:
    """Prepare and run (the library side of ``msk run``)."""
    parts = prepare_run(cfg)
    try:
        return run_controller(parts["robot"], parts["controller"], parts["backend"], parts["trajectory"],
                              parts["output"], cfg.target, parts["observer"], Guard(max_error=cfg.max_error),
                              parts["metadata"], progress)
    finally:
        parts["backend"].shutdown()  # already done when the run started; safe twice
