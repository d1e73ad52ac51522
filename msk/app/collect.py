"""The sampling procedure of Section 4.3.2: every muscle held at a force setpoint by its ECU's force control
while the limb moves through the workspace; samples of (q, theta, f) recorded at a fixed rate into a
session/1 file.

Written once against the backend interface: on the simulator a :class:`msk.sim.hand.WorkspaceHand`
moves the limb (the ``driver``); on a real robot a person does.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from msk.backend.backend import Backend, Measurement
from msk.core.errors import FaultError, InputError
from msk.core.interrupt import DeferredInterrupt
from msk.ecu import low_level as ll
from msk.io.control_toml import DEFAULT_COLLECT_OMEGA, DEFAULT_HAND_SPEED, CollectSettings, load_control_params
from msk.io.session import SessionWriter
from msk.model.robot import Robot
from msk.model.workspace import Workspace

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
                   metadata: dict[str, Any] | None = None) -> CollectSummary:
    """Record a session of ``duration`` [s] at ``rate`` [Hz] with every muscle force-controlled at ``force``
    [N], writing ``path`` as it goes (an interruption keeps every row written before it).

    ``gains`` (m x G) default to :func:`collect_gains` (the state-space force control of msk tune-force);
    ``driver(t, measurement)`` runs before every high-level period (the simulated hand).
    """
    with DeferredInterrupt() as ctrl_c:  # Ctrl-C ends the loop between two periods, never mid-write
        try:
            return _record(backend, path, duration, rate, force, source, alpha0, gains, driver, force_band,
                           progress, metadata, ctrl_c)
        finally:
            backend.shutdown()


def _record(backend: Backend, path: str | Path, duration: float, rate: float, force: float, source: str,
            alpha0: np.ndarray | None, gains: np.ndarray | None, driver: Callable[[float, Measurement], None] | None,
            force_band: float, progress: Callable[[CollectSummary], None] | None,
            metadata: dict[str, Any] | None, ctrl_c: DeferredInterrupt) -> CollectSummary:
    robot = backend.robot
    if not duration > 0:
        raise InputError(f"--duration must be positive, got {duration}")
    host_rate = 1.0 / backend.host_period
    if not rate > 0 or rate > host_rate:
        raise InputError(f"--rate must be in (0, {host_rate:g}] Hz (the host rate), got {rate}")
    every = host_rate / rate
    if abs(every - round(every)) > 1e-6:
        raise InputError(f"--rate {rate:g} Hz must divide the host rate {host_rate:g} Hz")
    every = int(round(every))
    fmaxs = np.array([mu.force_max for mu in robot.muscles])
    if force > fmaxs.min():
        raise InputError(f"--force {force} N exceeds the smallest force_max ({fmaxs.min()} N)")
    if force < 0:
        raise InputError(f"--force must not be negative, got {force}")
    ws = Workspace(robot)
    g = collect_gains(robot)[0] if gains is None else gains
    n_periods = int(round(duration * host_rate))
    summary = CollectSummary(str(path), 0, 0.0, 0, ws.n_cells, 0.0, 0.0, 0.0, force, force_band, rate)
    visited: set[int] = set()
    in_band = 0
    wall0 = time.perf_counter()
    meta = {"msk.force_band": str(force_band), "msk.duration": str(float(duration))}
    meta.update(metadata or {})
    writer = SessionWriter(path, robot, rate, force, source, extra_metadata=meta)
    try:
        meas = backend.start(alpha0, forces=force)
        backend.configure(ll.MODE_FORCE_SS, g)
        backend.command(np.full(len(robot.muscles), force))
        t_start = meas.t
        for k in range(n_periods):
            ctrl_c.check()
            if driver is not None:
                driver(meas.t, meas)
            meas = backend.step()
            if (k + 1) % every == 0:
                writer.write(meas.t - t_start, meas.alpha, meas.theta, meas.force, meas.current)
                visited.add(ws.cell(meas.alpha))
                if np.all(np.abs(meas.force - force) <= force_band):
                    in_band += 1
                summary.rows = writer.rows
                summary.duration = meas.t - t_start
                summary.cells_visited = len(visited)
                summary.coverage = len(visited) / max(ws.n_cells, 1)
                summary.in_band = in_band / max(summary.rows, 1)
                if progress is not None:
                    progress(summary)
    except KeyboardInterrupt:
        summary.exit_reason = "interrupted"
    except FaultError as e:
        summary.exit_reason = "fault"
        summary.fault = {"kind": e.kind, "message": e.message, "t_detected": e.t, "source": e.source}
    finally:
        try:
            writer.update_metadata({"msk.exit_reason": summary.exit_reason, "msk.rows": str(writer.rows)})
        finally:
            writer.close()
    summary.rows = writer.rows_written
    summary.wall_time = time.perf_counter() - wall0
    return summary
