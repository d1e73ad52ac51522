"""The sampling procedure of Section 4.3.2: every muscle held at a force setpoint by its ECU's force control
while the limb moves through the workspace; samples of (q, theta, f) recorded at a fixed rate into a
session/1 file.

Written once against the backend interface (the host loop of :mod:`msk.app.loop`): on the simulator a
:class:`msk.sim.hand.WorkspaceHand` moves the limb (the ``driver``, :func:`hand_driver`); on a real robot
a person does.  :func:`execute_collect` builds the backend (:mod:`msk.app.backends`) and the hand.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from msk.app.loop import host_loop
from msk.backend.backend import Backend, Measurement
from msk.core.errors import InputError
from msk.core.interrupt import DeferredInterrupt
from msk.ecu import low_level as ll
from msk.io.control_toml import DEFAULT_COLLECT_OMEGA, DEFAULT_HAND_SPEED, CollectSettings, load_control_params
from msk.io.session import SessionWriter
from msk.model.robot import Robot
from msk.model.workspace import Workspace
from msk.sim.plant import Plant

__all__ = ["DEFAULT_COLLECT_OMEGA", "DEFAULT_HAND_SPEED", "MIN_IN_BAND", "CollectSettings", "CollectSummary",
           "collect_gains", "collect_settings", "in_band_problem", "record_session"]


@dataclass
class CollectSummary:
    """What a session recorded: rows, coverage (share of workspace cells visited), robot-time duration [s],
    wall time [s], the share of rows with every force inside the band, and how it ended."""

    path: str
    rows: int
    coverage: float
    cells_visited: int
    cells_total: int
    duration: float
    wall_time: float
    in_band: float
    force_setpoint: float
    force_band: float
    rate_hz: float
    exit_reason: str = "completed"
    fault: dict[str, Any] | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d.update(d.pop("extra"))
        return d


def collect_settings(robot: Robot) -> CollectSettings:
    """The ``[collect]`` settings of the robot's control.toml (force_omega [rad/s], hand_speed [rad/s]; the
    defaults :data:`DEFAULT_COLLECT_OMEGA`, :data:`DEFAULT_HAND_SPEED` where it sets none), read by
    :func:`msk.io.control_toml.load_control_params`."""
    return load_control_params(robot).collect


#: A session with fewer samples than this share inside the force band is refused: too few for a fit.
MIN_IN_BAND = 0.05


def collect_gains(robot, gain_set=None) -> tuple[np.ndarray, list[str]]:  # type: ignore[no-untyped-def]
    """ECU gains for sampling, and the notes to print about them.

    The state-space force control of Section 5.1.2 with the fast omega of ``[collect] force_omega`` (default
    100 rad/s: sampling holds small forces far from the voltage limit, and a slow loop lets the force leave
    the band whenever the limb moves).  Without ``gain_set`` the design settings come from the robot's
    control.toml; with one (a gains.toml of msk tune-force) its per-muscle zeta, pole3, operating force and
    ECU period are kept and only omega is raised to the sampling loop's -- tune-force's omega (about 12 rad/s)
    would hold almost no sample in the force band.  If that design is not feasible for a muscle, the
    muscle's own design (the robot's defaults, or the gain set's gains) is used and a note says so.
    """
    from msk.control.gains import default_ecu_gains, design_robot, muscle_gains
    from msk.control.gains import gain_set as make_gain_set
    from msk.core.errors import DesignError
    from msk.ecu.gainset import GainSet, ecu_gains

    omega = collect_settings(robot).force_omega
    notes: list[str] = []
    if gain_set is None:
        try:
            # only the state feedback is used while sampling: a fixed PD gain skips the PD baseline's tuning
            designs = design_robot(robot, omega=omega, steps=False, pd_kp=0.0)
        except DesignError:
            return default_ecu_gains(robot), [f"the sampling force loop (omega {omega:g} rad/s) is not feasible; "
                                              "sampling with the robot's default force control"]
        return ecu_gains(robot, make_gain_set(robot, designs, source="collect force control")), notes
    chosen = []
    kept: list[str] = []
    for g in gain_set.muscles:
        try:
            (d,) = design_robot(robot, [g.name], period=gain_set.period, zeta=g.zeta, omega=omega, pole3=g.pole3,
                                operating_force=g.operating_force, steps=False, pd_kp=0.0)
            chosen.append(muscle_gains(d, robot.muscle(g.name)))
        except DesignError:
            kept.append(g.name)
            chosen.append(g)
    slow = sorted({f"{g.omega:g}" for g in gain_set.muscles if g.omega < omega})
    if slow:
        notes.append(f"sampling uses the fast force loop of [collect] force_omega = {omega:g} rad/s with the "
                     f"zeta, pole3 and operating force of {gain_set.source or 'the gains file'}; its own omega "
                     f"({', '.join(slow)} rad/s) would hold too few samples in the force band")
    if kept:
        notes.append(f"muscle(s) {', '.join(kept)}: the sampling force loop is not feasible; their gains-file "
                     "design is used")
    return ecu_gains(robot, GainSet(robot=robot.name, period=gain_set.period, muscles=tuple(chosen),
                                    source="collect force control")), notes


def in_band_problem(summary: CollectSummary) -> str | None:
    """Why a recorded session is too poor to fit (one line), or None: fewer than :data:`MIN_IN_BAND` of its
    samples hold every force inside the band (msk fit-jacobian keeps only those)."""
    if summary.rows == 0 or summary.in_band >= MIN_IN_BAND:
        return None
    return (f"only {100 * summary.in_band:.1f}% of the samples hold every force within +-{summary.force_band:g} N "
            f"of {summary.force_setpoint:g} N (msk fit-jacobian needs at least {100 * MIN_IN_BAND:.0f}%): the force "
            "loop is too slow for the limb's motion; lower the hand speed (--speed or [collect] hand_speed), "
            "raise [collect] force_omega, or widen --force-band")


def record_session(backend: Backend, path: str | Path, duration: float, rate: float, force: float,
                   source: str, alpha0: np.ndarray | None = None, gains: np.ndarray | None = None,
                   driver: Callable[[float, Measurement], None] | None = None, force_band: float = 1.0,
                   progress: Callable[[CollectSummary], None] | None = None,
                   metadata: dict[str, Any] | None = None, yes: bool = False, blocks: bool = True) -> CollectSummary:
    """Record a session of ``duration`` [s] at ``rate`` [Hz] with every muscle force-controlled at ``force``
    [N], writing ``path`` as it goes (an interruption keeps every row written before it).

    ``gains`` (m x G) default to :func:`collect_gains` (the state-space force control of msk tune-force);
    ``driver(t, measurement)`` runs before every high-level period (the simulated hand, :func:`hand_driver`).
    With ``blocks`` a simulated session driven by its hand runs its periods in compiled blocks
    (:func:`_blocks_loop`); False: one period at a time through :func:`msk.app.loop.host_loop` (the reference).
    """
    with DeferredInterrupt() as ctrl_c:  # Ctrl-C ends the loop between two periods, never mid-write
        try:
            return _record(backend, path, duration, rate, force, source, alpha0, gains, driver, force_band,
                           progress, metadata, ctrl_c, yes, blocks)
        finally:
            backend.shutdown()


#: Bytes per session row and muscle / joint coordinate (float64 columns): the size estimate of --yes.
_ROW_BYTES_PER_MUSCLE = 3 * 8
_ROW_BYTES_PER_Q = 8


def check_session_options(robot, host_period: float, duration: float, rate: float, force: float,  # type: ignore[no-untyped-def]
                          force_band: float, yes: bool = False) -> int:
    """Refuse (exit 2, naming the option) session options that are not finite, out of range, that record
    no sample, or whose size is absurd without ``yes``; returns the host periods per sample."""
    from msk.core import checks

    checks.positive(duration, "--duration")
    host_rate = 1.0 / host_period
    checks.in_range(rate, "--rate", 0.0, host_rate, lo_open=True, unit="Hz")
    every = host_rate / rate
    if abs(every - round(every)) > 1e-6:
        raise InputError(f"--rate {rate:g} Hz must divide the host rate {host_rate:g} Hz")
    checks.finite(force, "--force")
    fmaxs = np.array([mu.force_max for mu in robot.muscles])
    if force > fmaxs.min():
        raise InputError(f"--force {force} N exceeds the smallest force_max ({fmaxs.min()} N)")
    if force < 0:
        raise InputError(f"--force must not be negative, got {force}")
    checks.positive(force_band, "--force-band")
    rows = duration * rate
    if rows < 1:
        raise InputError(f"--duration {duration:g} s at --rate {rate:g} Hz records no sample; give at least "
                         f"{1.0 / rate:g} s")
    checks.size_guard(f"--duration {duration:g} s at {rate:g} Hz", rows,
                      _ROW_BYTES_PER_MUSCLE * len(robot.muscles) + _ROW_BYTES_PER_Q * robot.skeleton.nq + 16, yes)
    return int(round(every))


def _record(backend: Backend, path: str | Path, duration: float, rate: float, force: float, source: str,
            alpha0: np.ndarray | None, gains: np.ndarray | None, driver: Callable[[float, Measurement], None] | None,
            force_band: float, progress: Callable[[CollectSummary], None] | None,
            metadata: dict[str, Any] | None, ctrl_c: DeferredInterrupt, yes: bool = False,
            blocks: bool = True) -> CollectSummary:
    from msk.sim.blocks import HostBlocks

    robot = backend.robot
    every = check_session_options(robot, backend.host_period, duration, rate, force, force_band, yes)
    ws = Workspace(robot)
    g = collect_gains(robot)[0] if gains is None else gains
    n_periods = int(round(duration / backend.host_period))
    summary = CollectSummary(str(path), 0, 0.0, 0, ws.n_cells, 0.0, 0.0, 0.0, force, force_band, rate)
    visited: set[int] = set()
    in_band = 0
    t_start = 0.0
    wall0 = time.perf_counter()
    meta = {"msk.force_band": str(force_band), "msk.duration": str(float(duration))}
    meta.update(metadata or {})
    writer = SessionWriter(path, robot, rate, force, source, extra_metadata=meta)

    def start() -> Measurement:
        nonlocal t_start
        meas = backend.start(alpha0, forces=force)
        backend.configure(ll.MODE_FORCE_SS, g)
        backend.command(np.full(len(robot.muscles), force))
        t_start = meas.t
        return meas

    def step(k: int, meas: Measurement) -> None:  # the setpoints are held; the hand moves the limb
        if driver is not None:
            driver(meas.t, meas)

    def sample(k: int, meas: Measurement) -> None:
        if (k + 1) % every:
            return
        row(meas.t, meas.alpha, meas.theta, meas.force, meas.current,
            bool(np.all(np.abs(meas.force - force) <= force_band)))

    def rows(k0: int, r: Any, n: int) -> None:  # periods k0 .. k0 + n - 1 of a block (msk.sim.blocks)
        nonlocal in_band
        first = (every - 1 - k0) % every
        if first >= n:
            return
        sel = slice(first, n, every)
        alpha = r.alpha[sel]
        # the block's rows written at once (the same rows and journal flushes as row() one at a time)
        writer.write_rows(r.t[sel] - t_start, alpha, r.theta[sel], r.force[sel], r.current[sel])
        visited.update(ws.cells(alpha).tolist())
        in_band += int(np.all(np.abs(r.force[sel] - force) <= force_band, axis=1).sum())
        _summarise(float(r.t[sel][-1]))

    def _summarise(t: float) -> None:
        summary.rows = writer.rows
        summary.duration = t - t_start
        summary.cells_visited = len(visited)
        summary.coverage = len(visited) / max(ws.n_cells, 1)
        summary.in_band = in_band / max(summary.rows, 1)
        if progress is not None:
            progress(summary)

    def row(t: float, alpha: np.ndarray, theta: np.ndarray, f: np.ndarray, current: np.ndarray,
            inside: bool) -> None:
        nonlocal in_band
        writer.write(t - t_start, alpha, theta, f, current)
        visited.add(ws.cell(alpha))
        if inside:
            in_band += 1
        _summarise(t)

    try:
        # the collector stays on over long sessions (the hand's and the writer's objects)
        if blocks and isinstance(driver, HandDriver) and driver.plant is getattr(backend, "plant", None) \
                and HostBlocks.supports(backend):
            # the simulator and its hand: the same periods in compiled blocks (msk.sim.blocks)
            exit_reason, fault = _blocks_loop(backend, start, n_periods, driver, rows, ctrl_c)
        else:
            out = host_loop(backend, start, n_periods, step, after=sample, ctrl_c=ctrl_c, gc_free=False)
            exit_reason, fault = out.exit_reason, out.fault
        summary.exit_reason = exit_reason
        summary.fault = fault.to_dict() if fault is not None else None
    finally:
        try:
            writer.update_metadata({"msk.exit_reason": summary.exit_reason, "msk.rows": str(writer.rows)})
        finally:
            writer.close()
    summary.rows = writer.rows_written
    summary.wall_time = time.perf_counter() - wall0
    return summary


class HandDriver:
    """The simulated person's hand of ``msk collect`` acting on a plant (:func:`hand_driver`): called as
    ``driver(t, measurement)`` before every high-level period."""

    def __init__(self, robot: Robot, plant: Plant, seed: int, speed: float) -> None:
        from msk.sim.hand import WorkspaceHand

        self.hand = WorkspaceHand(robot, Workspace(robot), np.random.default_rng([seed, 3]), speed=speed)
        self.plant = plant
        self.carried = plant.robot.skeleton   # the limb as it is (a --plant deviation changes its weight)
        self.calls = 0

    def __call__(self, t: float, meas: Measurement) -> None:
        self.calls += 1
        if self.calls % 2 == 1:  # a person's hand: its target moves at 100 Hz (3 mrad steps at 0.3 rad/s)
            a, v = self.hand.target(t)
            self.plant.set_hand(a, v, self.hand.stiffness, self.hand.damping)
            self.plant.tau_ext[:] = self.carried.gravity(self.plant.state.alpha)  # the person also carries the limb
        if self.calls % 10 == 0:  # 20 Hz is plenty to steer the hand towards unvisited cells
            self.hand.note_visit(meas.alpha)


def hand_driver(robot: Robot, plant: Plant, seed: int, speed: float) -> HandDriver:
    """The simulated person's hand of ``msk collect`` (a :class:`msk.sim.hand.WorkspaceHand` with peak joint
    speed ``speed`` [rad/s], its path seeded by ``seed``) acting on ``plant``: its target moves at 100 Hz,
    the person carries the limb's weight, and it steers towards unvisited workspace cells at 20 Hz."""
    return HandDriver(robot, plant, seed, speed)


#: Host periods per compiled block of :func:`_blocks_loop` at most (1 s of robot time at 200 Hz; a block also
#: ends where the hand starts a new segment)
BLOCK_PERIODS = 200


def _blocks_loop(backend: Backend, start: Callable[[], Measurement], n_periods: int, drv: HandDriver,
                 rows: Callable[[int, Any, int], None], ctrl_c: DeferredInterrupt) -> tuple[str, Any]:
    """The host loop of a simulated session in blocks of host periods (:class:`msk.sim.blocks.HostBlocks`):
    the same periods, hand and rows as :func:`msk.app.loop.host_loop` with ``drv`` as its step, in one
    compiled call per block.  The hand's targets of a block are computed before it (they depend on time
    only); a block ends before the hand starts a new segment, whose waypoint depends on the cells visited
    so far.  ``rows(k0, readings, n)`` sees what the host reads after periods k0 .. k0 + n - 1
    (:class:`msk.sim.blocks.BlockReadings`).
    Returns (exit reason, fault or None)."""
    from msk.backend.faults import Fault
    from msk.core.errors import FaultError
    from msk.sim.blocks import HostBlocks

    hand, plant = drv.hand, drv.plant
    exit_reason, fault = "completed", None
    t0 = 0.0
    try:
        meas = start()
        t0 = meas.t
        blocks = HostBlocks(backend, hand.stiffness, hand.damping)
        ticks, dt = blocks.ticks, plant.options.ecu_period
        last_alpha = meas.alpha
        k = 0
        while k < n_periods:
            ctrl_c.check()
            nb = min(BLOCK_PERIODS, n_periods - k)
            # the hand moves its target at every second period of the driver (100 Hz), at the robot time of the
            # period's start; the block ends before the first such period past the hand's segment, whose
            # waypoint needs this block's visits.  hand_rows[p]: the row of the period's target (-1: none new)
            ns = np.arange(nb)
            moves = (drv.calls + 1 + ns) % 2 == 1
            t_start = plant._t0 + (plant._ticks + ns * ticks) * dt   # (the same floats as one at a time)
            first = hand.target(float(t_start[0])) if moves[0] else None   # it may start a new segment
            moves[0] = False
            past = np.flatnonzero(moves & (t_start >= hand.segment_end()))
            n = int(past[0]) if past.size else nb
            sel = np.flatnonzero(moves[:n])
            hand_rows = np.full(nb, -1, dtype=np.int64)
            hand_rows[sel] = np.arange(sel.shape[0]) + (1 if first is not None else 0)
            if first is not None:
                hand_rows[0] = 0
            times = t_start[sel]
            hq, hv = hand.targets(times)
            if first is not None:
                hq = np.concatenate([first[0][None, :], hq])
                hv = np.concatenate([first[1][None, :], hv])
            err = None
            try:
                r = blocks.run(n, hand_rows[:n], hq, hv)
            except FaultError as e:   # the rows of the periods before the fault are written first
                r, err = blocks.readings_before_fault, e
                n = r.t.shape[0]
            # the hand notes the pose before every 10th period of the driver
            noted = np.flatnonzero((drv.calls + 1 + np.arange(n)) % 10 == 0)
            drv.calls += n
            if noted.shape[0]:
                before = np.concatenate([np.asarray(last_alpha, dtype=float)[None, :], r.alpha[:n - 1]])
                hand.note_visits(before[noted])
            rows(k, r, n)
            if err is not None:
                raise err
            last_alpha = r.alpha[n - 1]
            k += n
    except KeyboardInterrupt:
        exit_reason = "interrupted"
    except FaultError as e:
        exit_reason = "fault"
        fault = Fault.from_error(e).since(t0)
    finally:
        backend.shutdown()
    return exit_reason, fault


@dataclass
class CollectConfig:
    """Everything ``msk collect`` needs (see ``msk collect --help``)."""

    output: str
    robot: str = "anthrob"
    target: str = "sim"
    can: Any = None                     # msk.deploy.target.CanOptions for target "can" (None: the defaults)
    duration: float = 300.0
    rate: float = 50.0
    force: float = 2.0
    force_band: float = 1.0
    seed: int = 0
    gains: str | None = None            # gains.toml of msk tune-force (its omega raised), or None: control.toml
    friction: str | None = None
    speed: float | None = None          # the simulated hand's peak speed [rad/s]; None: control.toml, else 0.8
    yes: bool = False                   # record even when the size estimate is absurd (--yes)
    plant: str | None = None            # --plant: a plant-deviation file or a name under the robot's plants/
    blocks: bool = True                 # sim: host periods in compiled blocks (False: one at a time, the reference)


@dataclass
class PreparedCollect:
    """A session ready to record (:func:`prepare_collect`): the robot, the backend (built; it owns a bus on
    ``--target can``), the ECU gains (:func:`collect_gains`), the hand (None on a robot), the session's extra
    metadata and the notes to print about the gains."""

    config: CollectConfig
    robot: Robot
    backend: Backend
    gains: np.ndarray
    driver: Callable[[float, Measurement], None] | None
    metadata: dict[str, Any]
    notes: list[str]
    plant: dict[str, Any] | None = None   # --plant: the drawn plant deviation


def prepare_collect(cfg: CollectConfig) -> PreparedCollect:
    """Check the configuration and build the backend (:mod:`msk.app.backends`) and, where the robot is
    simulated, the hand that moves it."""
    from msk.app.backends import make_backend
    from msk.core import checks
    from msk.io.control_toml import DEFAULT_HOST_PERIOD
    from msk.model.robot import load_robot
    from msk.sim.plant import PlantOptions

    checks.integer(cfg.seed, "--seed", lo=0)
    r = load_robot(cfg.robot)
    output = Path(cfg.output)
    if output.exists() and output.is_dir():
        raise InputError(f"-o {output}: is a directory")
    # before the backend exists (a bus may open); record_session checks again with the backend's own period
    check_session_options(r, DEFAULT_HOST_PERIOD, cfg.duration, cfg.rate, cfg.force, cfg.force_band, cfg.yes)
    from msk.io.gains_toml import load_gains

    gain_set = None
    if cfg.gains is not None:
        from msk.app.run import check_gains
        from msk.io.control_toml import load_control_params

        gain_set = load_gains(cfg.gains, r)
        check_gains(gain_set, r, load_control_params(r).ecu_period, str(cfg.gains))
    g, notes = collect_gains(r, gain_set)
    speed = cfg.speed
    if speed is None:
        speed = collect_settings(r).hand_speed
    checks.positive(speed, "--speed")
    # the backend last: once it exists (a bus may be open) nothing here raises before the session owns it
    built = make_backend(r, cfg.target, PlantOptions(friction=cfg.friction), seed=cfg.seed, can=cfg.can,
                         output=output, deviation=cfg.plant)
    # simulated: a hand moves the limb (on a robot, you do)
    drive = hand_driver(r, built.plant, cfg.seed, speed) if built.plant is not None else None
    meta = {"msk.seed": str(cfg.seed)}
    if built.plant is not None:
        meta["msk.friction"] = built.plant.friction.name
    meta.update({k: v if isinstance(v, str) else json.dumps(v) for k, v in built.log_metadata().items()})
    return PreparedCollect(cfg, r, built.backend, g, drive, meta, notes, built.deviation)


def execute_collect(prep: PreparedCollect, progress: Callable[[CollectSummary], None] | None = None
                    ) -> CollectSummary:
    """Record the prepared session (the library side of ``msk collect``); the summary's extra names the
    robot, target, seed and CAN log, the notes about the gains and why the session is too poor to fit
    (``too_poor``, None if it is not, :func:`in_band_problem`)."""
    cfg = prep.config
    summary = record_session(prep.backend, cfg.output, cfg.duration, cfg.rate, cfg.force, cfg.target,
                             gains=prep.gains, driver=prep.driver, force_band=cfg.force_band, progress=progress,
                             metadata=prep.metadata, yes=cfg.yes, blocks=cfg.blocks)
    summary.extra.update(robot=prep.robot.name, target=cfg.target, seed=cfg.seed, can_log=prep.backend.can_log,
                         notes=prep.notes, too_poor=in_band_problem(summary), plant=prep.plant)
    return summary
