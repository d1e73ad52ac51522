"""``msk run``: a controller on a backend, along a trajectory, with state estimation, a safety guard, the
run/1 log and the run summary of docs/contracts.md.

The loop (:func:`msk.app.loop.host_loop`), once per high-level period (5 ms):

1. estimate the state, once per measurement (the first starts the controller and its first step): joint
   sensors, velocities where a sensor reports them, the high-gain observer of Eq. 8.1-8.2 for the slow
   joints (the Anthrob's 60 Hz shoulder motion capture), backward differences elsewhere;
2. the trajectory's reference (Eq. 5.37-5.39) and the controller's high-level step -> ECU setpoints;
3. the guard: commanded forces are clamped to [f_min, f_max] (the force distribution and the ECUs), the
   ECUs clamp the voltage; a tracking error or a state outside its bounds ends the run as a fault
   (motors off, exit 1, the log kept);
4. one log row, and the next period's reference (it depends on no measurement: computed once the command
   is out, outside the step latency); the backend advances one period.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from msk.app.loop import host_loop
from msk.backend.backend import Backend, Measurement
from msk.backend.events import EventLog, Monitor, shifted
from msk.control.controller import Controller, HostState
from msk.core.errors import FaultError, InputError
from msk.core.interrupt import DeferredInterrupt
from msk.core.jsonsafe import json_safe
from msk.io.runlog import RunRow, RunWriter, joints_metadata
from msk.model.robot import Robot
from msk.model.skeleton import difference_into, normalize_into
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
    events: list[dict[str, Any]] = field(default_factory=list)   # msk.backend.events.Event.to_dict of each

    @property
    def real_time_factor(self) -> float:
        return self.duration / self.wall_time if self.wall_time > 0 else float("inf")

    def to_dict(self) -> dict[str, Any]:
        return {"controller": self.controller, "robot": self.robot, "target": self.target,
                "exit_reason": self.exit_reason, "fault": self.fault, "duration": self.duration,
                "wall_time": self.wall_time, "real_time_factor": self.real_time_factor,
                "step_latency": self.step_latency, "log": self.log, "can_log": self.can_log,
                "metrics": self.metrics, "events": self.events, **self.extra}


@njit(cache=True)
def _sensor_estimate(jt: NDArray[np.int64], alpha_m: np.ndarray, v_m: np.ndarray, prev: np.ndarray, has_prev: bool,
                     dt: float, alpha: np.ndarray, v: np.ndarray, diff: np.ndarray) -> None:
    """The joint state without an observer, in one compiled pass: ``alpha`` = the sensors' angles, normalised
    (unit quaternions, w >= 0) [rad]; ``v`` = the sensors' velocities [rad/s], a non-finite one replaced by the
    backward difference (alpha - prev) / dt on the configuration manifold (:func:`difference_into`), or 0 with
    no previous pose."""
    for i in range(alpha.shape[0]):
        alpha[i] = alpha_m[i]
    normalize_into(jt, alpha)
    missing = False
    for i in range(v.shape[0]):
        v[i] = v_m[i]
        if not math.isfinite(v[i]):
            missing = True
    if not missing:
        return
    if has_prev:
        difference_into(jt, prev, alpha, diff)
    for i in range(v.shape[0]):
        if not math.isfinite(v[i]):
            v[i] = diff[i] / dt if has_prev else 0.0


@njit(cache=True)
def _finite_sum(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether the sum of ``a``'s and ``b``'s entries is finite (False when any is NaN or infinite; True can
    also mean huge entries that cancel: the caller checks each entry then)."""
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i]
    for i in range(b.shape[0]):
        s += b[i]
    return math.isfinite(s)


class StateEstimator:
    """Joint state for the controller: sensors, the high-gain observer for the configured joints, backward
    differences where neither gives a velocity."""

    def __init__(self, robot: Robot, host_period: float, observer: Any = None) -> None:
        self.sk = robot.skeleton
        self.dt = host_period
        self.observer = observer
        self._prev: np.ndarray | None = None
        self._jt = self.sk.joint_table
        self._nq, self._nv = self.sk.nq, self.sk.nv

    def estimate(self, meas: Measurement, accel_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        obs = self.observer
        nq, nv = self._nq, self._nv
        y = np.asarray(meas.alpha, dtype=float)
        vm = np.asarray(meas.v, dtype=float)
        if obs is not None:
            g = np.asarray(accel_ref, dtype=float)
            if y.shape == (nq,) and vm.shape == (nv,) and g.shape == (nv,):
                # = observer.step(normalize(alpha), gamma0, v_meas=v with NaN where not finite), its estimate
                # normalised again: one compiled call
                a_est, v_est, _, _ = obs.advance(y, g, vm, n_normalize=2, out_norm=1, vm_nan=True)
                return a_est, v_est
            alpha = np.array(y)                               # (shapes the observer refuses, with its message)
            normalize_into(self._jt, alpha)
            est = obs.step(alpha, gamma0=accel_ref, v_meas=np.where(np.isfinite(vm), vm, np.nan))
            return self.sk.normalize(est.alpha), np.array(est.v)
        if y.shape != (nq,) or vm.shape != (nv,):
            raise InputError(f"joint measurement of shape {y.shape} / {vm.shape}, the skeleton has nq = {nq}, "
                             f"nv = {nv}")
        alpha, v = np.empty(nq), np.empty(nv)
        prev = self._prev
        # = alpha normalised, v with its non-finite entries the backward difference (alpha - prev) / dt
        _sensor_estimate(self._jt, y, vm, alpha if prev is None else prev, prev is not None, self.dt, alpha, v,
                         np.empty(nv))
        self._prev = alpha
        return alpha, v


def _load_force(meas: Measurement, backend: Backend, m: int) -> np.ndarray:
    """The load-end force of every muscle [N]: the simulator's, or that of the emulated ECUs' plant on
    ``--target can --emulate-ecus`` (lockstep: the same instant); NaN on a real robot, which has no sensor
    for it (docs/contracts.md, run/1)."""
    f = meas.extra.get("force_load")
    if f is not None:
        return np.asarray(f, dtype=float)
    em = getattr(getattr(backend, "link", None), "emulator", None)
    f_load = getattr(getattr(em, "plant", None), "f_load", None)  # an emulator in its own process has none
    if f_load is not None:
        return np.array(f_load, dtype=float)
    return np.full(m, np.nan)


def run_controller(robot: Robot, controller: Controller, backend: Backend, trajectory: Any, log_path: Path,
                   target: str, observer: Any = None, guard: Guard | None = None,
                   metadata: dict[str, Any] | None = None,
                   progress: Callable[[float, float], None] | None = None,
                   monitors: Sequence[Monitor] = (), lengths: Any = None, cpu_time: bool = False) -> RunResult:
    """Run ``controller`` on ``backend`` along ``trajectory`` and write the run/1 log to ``log_path``.
    ``monitors`` (:class:`msk.backend.events.Monitor`) see every period's measurement and add the tendon
    events they detect to the run's :class:`~msk.backend.events.EventLog` (the summary's ``events``); the
    rupture watch (:class:`msk.control.rupture.RuptureWatch`) always runs first.  ``lengths``
    (:class:`msk.control.adaptation.LengthMonitor`, optional) sees every period's estimated pose, spindle
    angles and forces right after the period's command (outside the step latency: the correction it learns and
    the slips it detects take effect from the next period on, 5 ms later) and adds the slips it detects.
    ``cpu_time`` (a diagnostic of the benchmarks) adds the step's CPU time (:func:`msk.app.loop.host_loop`) to
    the result's ``extra`` as ``step_cpu_time``."""
    from msk.control.rupture import RuptureWatch

    watch = RuptureWatch(controller, backend)
    monitors = [watch, *monitors]
    guard = guard or Guard()
    sk = robot.skeleton
    host_period = backend.host_period
    if abs(host_period - controller.host_period) > 1e-12:
        raise InputError(f"the controller's host period ({controller.host_period} s) differs from the backend's "
                         f"({host_period} s)")
    gen = trajectory.generator(host_period)
    n = gen.n_ticks
    m = len(robot.muscles)
    estimator = StateEstimator(robot, host_period, observer)
    # initial pose and tension: the trajectory's start, each muscle at the static forces that hold it
    alpha0 = sk.normalize(trajectory.start)
    L0 = controller.kin.jacobian(alpha0)
    f0 = controller.distributor.solve(L0, sk.gravity(alpha0)).f
    log = RunWriter(log_path, robot, controller.name, target, host_period, backend.ecu_period,
                    getattr(trajectory, "name", ""), metadata, rows_per_group=1000)
    t0 = 0.0
    # what the period's step computed, for its log row and the guard
    cur: dict[str, Any] = {}
    # the tendon events; the injections (robot time) are known before start and counted from t0 after it
    injections = backend.pending_injections
    events = EventLog()

    def start() -> Measurement:
        nonlocal t0, events
        meas = backend.start(alpha0, forces=f0)
        events = EventLog(shifted(injections, meas.t))
        backend.configure(controller.low_level_mode, controller.ecu_gains())
        t0 = meas.t
        # the first measurement is estimated once: the same estimate starts the controller and its first step
        ref = gen.at(0)
        alpha, v = estimator.estimate(meas, ref.a)
        cur["first"] = (alpha, v)
        controller.reset(HostState(meas.t, alpha, v, meas.theta, meas.theta_dot, meas.force))
        return meas

    def step(k: int, meas: Measurement) -> np.ndarray:
        ref = gen.at(k)
        first = cur.pop("first", None)
        alpha, v = first if first is not None else estimator.estimate(meas, ref.a)
        force = meas.force
        if not (type(force) is np.ndarray and force.dtype == np.float64 and force.ndim == 1
                and _finite_sum(alpha, force)) and not (  # a finite sum: all finite
                np.all(np.isfinite(alpha)) and np.all(np.isfinite(force))):
            raise FaultError("sensor-nan", f"non-finite sensor reading at t = {meas.t - t0:.3f} s", t=meas.t,
                             source="sensors")
        cmd = controller.step(HostState(meas.t - t0, alpha, v, meas.theta, meas.theta_dot, meas.force), ref)
        cur["ref"], cur["alpha"], cur["v"], cur["cmd"] = ref, alpha, v, cmd
        return cmd.setpoint

    def record(k: int, meas: Measurement, latency: float) -> None:
        # the state at the start of the period, the reference, the command
        ref, alpha, v, cmd = cur["ref"], cur["alpha"], cur["v"], cur["cmd"]
        if lengths is not None:
            # the length monitor's period, once the command is out: the model at this pose is in its cache
            # (the controller's step evaluated it); what it learns or detects is used from the next period on.
            # Not lost, not off (rupture.NORMAL); None (all) until a tendon was lost once
            active = np.array([ts.state == 0 for ts in watch.tendons]) if watch.lost_count else None
            for d in lengths.observe(meas.t - t0, alpha, meas.theta, meas.force, ref.rep, active, v):
                events.add("slip", robot.muscle_names[d.muscle], d.t, "relearned" if lengths.applied else "degraded")
        log.write(RunRow(t=meas.t - t0, rep=ref.rep, alpha=alpha, alpha_ref=ref.alpha, v=v, v_ref=ref.v,
                         dq=sk.error_fixed(alpha, ref.alpha), force=meas.force, force_ref=cmd.force_ref,
                         force_load=_load_force(meas, backend, m), theta=meas.theta, voltage=meas.voltage,
                         qp_fallback=float(cmd.qp_fallback), step_latency=latency,
                         overrun=float(latency > host_period)))
        if k + 1 < n:
            # the next period's reference (Eq. 5.37-5.39 depends on no measurement), now that the command is
            # out: the next step finds it in the generator (ReferenceGenerator.at keeps the last tick)
            gen.at(k + 1)

    def check(k: int, meas: Measurement) -> None:
        ref, alpha, v, cmd = cur["ref"], cur["alpha"], cur["v"], cur["cmd"]
        dq = cmd.info.get("dq")  # the controllers' own Eq. 5.23 error, else computed here
        dq = sk.error(alpha, ref.alpha) if dq is None else np.asarray(dq, dtype=float)
        err = math.sqrt(float(dq @ dq))                       # = np.linalg.norm(dq) (NaN stays NaN)
        if err > guard.max_error or math.sqrt(float(v @ v)) > guard.max_velocity:
            what = (f"tracking error {err:.3f} rad > {guard.max_error} rad" if err > guard.max_error
                    else f"joint speed {np.linalg.norm(v):.2f} rad/s > {guard.max_velocity} rad/s")
            raise FaultError("bound-exceeded", f"{what} at t = {meas.t - t0:.3f} s; motors off", t=meas.t,
                             source="guard")

    def after(k: int, meas: Measurement) -> None:
        for monitor in monitors:
            monitor(meas.t - t0, meas, cur["cmd"].force_ref, events)
        if progress is not None:
            progress(meas.t - t0, n * host_period)

    # Ctrl-C ends the loop between two periods (never inside a log write or a bus exchange), and the
    # shutdown and the log's footer below run to their end
    with DeferredInterrupt() as ctrl_c:
        try:
            out = host_loop(backend, start, n, step, record, check, after, ctrl_c=ctrl_c, gc_free=True,
                            cpu_time=cpu_time)
        except BaseException:
            log.close()
            raise
        lat = latency_stats(out.latencies) if out.periods else {"p50": 0.0, "p99": 0.0, "max": 0.0, "mean": 0.0}
        ctl_summary = json_safe(controller.summary())
        adaptation = json_safe(lengths.summary()) if lengths is not None and lengths.applied else None
        wall, duration = out.wall_time, out.duration
        timing = {**lat, "overruns": int(np.sum(out.latencies > host_period)), "wall_time": wall,
                  "real_time_factor": duration / wall if wall > 0 else None}
        fault = out.fault.to_dict() if out.fault is not None else None
        try:
            log.update_metadata({"msk.timing": json.dumps(timing), "msk.exit_reason": out.exit_reason,
                                 "msk.fault": json.dumps(fault), "msk.controller_summary": json.dumps(ctl_summary),
                                 "msk.events": json.dumps(json_safe(events.to_list())),
                                 "msk.adaptation": json.dumps(adaptation)})
        finally:
            log.close()
    from msk.io.runlog import read_run_log
    from msk.report.metrics import run_metrics

    frame = read_run_log(log_path).frame
    metrics = run_metrics(frame, joints_metadata(robot)) if len(frame) else []
    extra: dict[str, Any] = {"controller_summary": ctl_summary, "tendons": watch.summary()}
    if out.cpu_latencies is not None and out.periods:
        extra["step_cpu_time"] = latency_stats(out.cpu_latencies)
    if adaptation is not None:
        extra["adaptation"] = adaptation
    bus = backend.summary()
    if bus is not None:
        extra["can"] = bus.to_dict()
    return RunResult(controller.name, robot.name, target, out.exit_reason, fault, duration, wall,
                     {"p50": lat["p50"], "p99": lat["p99"], "max": lat["max"]}, str(log_path),
                     backend.can_log, metrics, extra, json_safe(events.to_list()))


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
    yes: bool = False                   # run even when the run log's size estimate is absurd (--yes)
    plant: str | None = None            # --plant: a plant-deviation file or a name under the robot's plants/
    adapt_model: bool = False           # --adapt-model: the controller's muscle model is re-fitted online
    save_model: str | None = None       # --save-model DIR: the adapted model, written when the run ends
    monitor: bool = True                # the length monitor (slip events) on the fitted or geometric model
    overwrite: bool = False             # --overwrite: --save-model may replace an existing directory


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
    names = list(getattr(mm, "muscle_names", robot.muscle_names))
    if names != robot.muscle_names:
        missing = [n for n in robot.muscle_names if n not in names]
        extra = [n for n in names if n not in robot.muscle_names]
        what = (f"it has no muscle {missing[0]!r}" if missing
                else f"it has muscle {extra[0]!r}, which the robot has not" if extra
                else "its muscles are in another order")
        raise InputError(f"--jacobian {spec}: the model's muscles ({', '.join(names)}) do not match robot "
                         f"{robot.name}'s ({', '.join(robot.muscle_names)}): {what}; fit a model for this robot")
    return mm, str(spec)


def check_gains(gains: Any, robot: Robot, ecu_period: float, source: str) -> None:
    """Refuse gains designed for another ECU period (they are other gains: the discrete design of
    Eq. 5.9-5.13 depends on it; the message names both periods), and gains whose state feedback makes a
    force loop unstable (:func:`msk.control.gains.check_force_loops`)."""
    from msk.control.gains import check_force_loops

    period = float(getattr(gains, "period", ecu_period))
    if abs(period - ecu_period) > 1e-9 * max(abs(ecu_period), 1e-12):
        raise InputError(f"{source}: the gains were designed for an ECU period of {period:g} s, but control.toml "
                         f"[periods] ecu is {ecu_period:g} s; re-run msk tune-force for this period")
    check_force_loops(gains, robot, source)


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


@dataclass
class PreparedRun:
    """Everything a run is made of (:func:`prepare_run`): the robot, its control parameters
    (msk.io.control_toml.ControlParams), the trajectory, the controller, the backend, the observer (None: off),
    the run log's path and its metadata."""

    robot: Robot
    params: Any
    trajectory: Any
    controller: Controller
    backend: Backend
    observer: Any
    output: Path
    metadata: dict[str, Any]
    plant: dict[str, Any] | None = None   # --plant: the drawn plant deviation
    monitor: Any = None                   # msk.control.adaptation.LengthMonitor (None: off)
    model: Any = None                     # the muscle model (before any adaptation)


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


def build_monitor(robot: Robot, kin: Any, host_period: float, adapt: bool, degree: int = 3,
                  n_poses: int = 150, seed: int = 0) -> Any:
    """The length monitor of a run (:class:`msk.control.adaptation.LengthMonitor`).

    The correction lives in the fitted model's own chart (its Qref, centre and scale: it folds into the
    model's polynomial); under ``--adapt-model`` it is the moved-anchor subspace of robot.toml's path model
    (:func:`msk.control.adaptation.anchor_subspace`, on ``n_poses`` poses of the model's domain), else (the
    monitor only watches for slips) the plain polynomial of degree 1.  The domain guard is the model's coverage
    grids."""
    from msk.control.adaptation import AdaptationSettings, ChartBasis, LengthMonitor, anchor_subspace, domain_poses
    from msk.control.torque_balance import TorqueBalance

    domain = None
    if hasattr(kin, "poly_center"):
        basis = ChartBasis.for_skeleton(robot.skeleton, degree if adapt else 1, kin.ref_quats, kin.poly_center,
                                        kin.poly_scale)
        domain = _chart_domain(kin)
    else:
        basis = ChartBasis.for_skeleton(robot.skeleton, degree if adapt else 1)
    # the host's pose estimate (the observer on the slow joints) is paired with the same period's lengths:
    # measured on the Anthrob, pairing it with the lengths of the fit's pose delay (3 periods) before is worse
    # (docs/adaptation.md)
    per = [0] * len(robot.muscles)
    subspace = None
    if adapt:
        def pose_in_domain(a: np.ndarray) -> bool:
            basis.features(a, jacobian=False)
            return domain is None or domain(basis.last_chart)

        poses = domain_poses(basis, n_poses, np.random.default_rng(seed), pose_in_domain, robot.skeleton.nq)
        subspace = anchor_subspace(robot, basis, poses)
    rmse = None
    metrics = getattr(kin, "metadata", {}).get("metrics")
    if isinstance(metrics, list):
        by_name = {str(mu.get("name")): mu.get("rmse") for mu in metrics if isinstance(mu, dict)}
        rmse = [float(by_name.get(n) or 0.0) for n in robot.muscle_names]
    settings = AdaptationSettings()
    torque = None
    if adapt and settings.torque:
        # the momentum balance: the torques L^T f the muscles produced (docs/adaptation.md)
        torque = TorqueBalance(robot.skeleton, len(robot.muscles) * subspace.shape[1], host_period,
                               settings.torque_time_constant)
    return LengthMonitor(robot, kin, basis, host_period, settings, delays=per, applied=adapt, domain=domain,
                         subspace=subspace, model_rmse=rmse, torque=torque)


def _chart_domain(model: Any) -> Callable[[np.ndarray], bool]:
    """The fitted model's domain guard (``in_domain``: every group of joints within one grid cell of sampled
    poses, msk.fit.domain) on a chart point, without re-evaluating the features."""
    import math

    grids = [(list(zip(g.vars.tolist(), g.lower.tolist(), g.cell.tolist(), g.shape.tolist(), g._strides.tolist(),
                       strict=True)), g._inside) for g in model.domains]

    def inside(c: np.ndarray) -> bool:
        cl = c.tolist()
        for dims, keys in grids:
            key = 0
            for v, lo, ce, n, stride in dims:
                k = math.floor((cl[v] - lo) / ce)
                if k < 0 or k >= n:
                    return False
                key += k * stride
            if key not in keys:
                return False
        return True
    return inside


def _controller_kinematics(kin: Any, monitor: Any) -> Any:
    """What the controller evaluates: the adapted model under ``--adapt-model``, else the model itself (through
    the monitor's cache when it watches: one evaluation per pose for both)."""
    if monitor is not None:
        from msk.control.adaptation import AdaptedKinematics

        return AdaptedKinematics(monitor)
    return kin


def prepare_run(cfg: RunConfig) -> PreparedRun:
    """Build robot, parameters, kinematics, controller, backend, trajectory and observer from a config."""
    from msk.app.backends import TARGETS, make_backend
    from msk.control.controller import ControlContext, controller_class
    from msk.control.trajectory import default_trajectory, load_trajectory
    from msk.core import checks
    from msk.io.control_toml import load_control_params, parse_overrides
    from msk.model.robot import load_robot

    checks.integer(cfg.seed, "--seed", lo=0)
    checks.positive(cfg.max_error, "--max-error")
    if cfg.repeat is not None:
        checks.integer(cfg.repeat, "--repeat", lo=1)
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
    check_gains(gains, robot, params.ecu_period, gains_source)
    if cfg.save_model is not None and not cfg.adapt_model:
        raise InputError("--save-model needs --adapt-model (it writes the model adapted during the run)")
    if cfg.save_model is not None and not hasattr(kin, "poly_coef"):
        raise InputError(f"--save-model needs a fitted muscle model (--jacobian DIR or the robot's shipped "
                         f"model/), not {kin_source}")
    if cfg.save_model is not None:
        from msk.fit.adapted import check_model_output

        check_model_output(cfg.save_model, cfg.overwrite)
    monitor = build_monitor(robot, kin, params.host_period, cfg.adapt_model) if cfg.monitor or cfg.adapt_model \
        else None
    ctx = ControlContext(robot, params, _controller_kinematics(kin, monitor), gains, options)
    controller = cls(ctx)
    if cfg.target not in TARGETS:
        raise InputError(f"--target must be sim or can, got {cfg.target!r}")
    from msk.backend.faults import Injection
    from msk.sim.plant import PlantOptions

    popts = PlantOptions(friction=cfg.friction, force_sensor=cfg.force_sensor, muscle_model=cfg.muscle_model,
                         ecu_period=params.ecu_period)
    injections = [Injection.parse(s) for s in cfg.injections]
    total = traj.duration * traj.repetitions
    rows = total / params.host_period
    m, nq, nv = len(robot.muscles), robot.skeleton.nq, robot.skeleton.nv
    checks.size_guard(f"a run of {total:.3g} s ({traj.repetitions} x {traj.duration:g} s)", rows,
                      8.0 * (12 * m + 4 * nq + 6 * nv + 8), cfg.yes)
    seen: set[tuple[str, str | None, float]] = set()
    for spec, inj in zip(cfg.injections, injections, strict=True):
        if inj.t >= total:
            raise InputError(f"--inject {spec}: t = {inj.t:g} s is at or after the run's end ({total:g} s); "
                             "it would never happen")
        key = (inj.kind, inj.arg, inj.t)
        if key in seen:
            raise InputError(f"--inject {spec}: given twice")
        seen.add(key)
    from msk.io.outputs import fresh_name

    output = Path(cfg.output) if cfg.output else fresh_name(f"msk-run-{robot.name}-{cfg.controller}.parquet")
    if output.is_dir():
        raise InputError(f"-o {output}: is a directory")
    observer = None
    use_obs = cfg.observer if cfg.observer is not None else params.observer is not None
    if use_obs:
        from msk.control.observer import HighGainObserver

        observer = HighGainObserver.from_params(robot.skeleton, params.require("observer"), params.host_period)
    # the backend last: once it exists (a bus may be open) nothing here raises before the run owns it
    # --plant perturbs a copy of the robot for the simulated plant only; the controller, the fitted model and
    # the gains above keep the nominal description
    built = make_backend(robot, cfg.target, popts, params.host_period, cfg.seed, injections, cfg.can, output,
                         deviation=cfg.plant)
    meta = {"msk.plant": built.metadata, "msk.kinematics": kin_source, "msk.gains": gains_source,
            "msk.control": str(params.path) if params.path else "", "msk.overrides": list(cfg.overrides),
            "msk.observer": observer is not None, "msk.injections": list(cfg.injections),
            "msk.can_log": built.backend.can_log or "", **built.log_metadata()}
    if monitor is not None:
        meta["msk.adapt_model"] = bool(cfg.adapt_model)
    return PreparedRun(robot, params, traj, controller, built.backend, observer, output, meta, built.deviation,
                       monitor, kin)


def execute_run(cfg: RunConfig, progress: Callable[[float, float], None] | None = None) -> RunResult:
    """Prepare and run (the library side of ``msk run``)."""
    run = prepare_run(cfg)
    try:
        result = run_controller(run.robot, run.controller, run.backend, run.trajectory, run.output, cfg.target,
                                run.observer, Guard(max_error=cfg.max_error), run.metadata, progress,
                                lengths=run.monitor)
        result.extra["plant"] = run.plant
        if cfg.save_model is not None and run.monitor is not None:
            from msk.fit.adapted import save_adapted_model

            save_adapted_model(run.model, run.monitor, cfg.save_model, run_log=str(run.output),
                               overwrite=cfg.overwrite)
            result.extra["saved_model"] = str(cfg.save_model)
        return result
    finally:
        run.backend.shutdown()  # already done when the run started; safe twice
