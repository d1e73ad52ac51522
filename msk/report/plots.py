"""PNG plots of runs, in the style of the thesis' figures; matplotlib's Agg canvas (no display, no pyplot).

Per run:

* ``trajectory`` — reference (dashed) and measured joint trajectories: each spherical joint's quaternion
  components and its rotation vector (axis * angle), revolute joint angles (Fig. 6.7 and 8.4-8.8, top);
* ``errors`` — the velocity error v_ref - v and the Eq. 5.23 error dq over time, each component and its
  norm, and the geodesic angle error of each spherical joint (Fig. 6.7 and 8.4-8.8, lower panels);
* ``forces`` — measured forces against their references (dashed), one panel per joint with the muscles
  spanning it, and the motor voltages (Fig. 6.6).

The three time plots mark the run's tendon events (``msk.events``: rupture, slip) with labelled vertical
lines at their detection times, and dotted ones at their injection times.

Over all runs: ``comparison`` — bars of the mean and max errors per run and repetition (Fig. 7.4, 8.3), on
a log axis when the largest bar is more than ten times the smallest; ``overlay`` — the error norms of every
run over time on the same axes.  Per gains file (``msk tune-force -o gains.toml``): ``steps`` — its step
responses simulated on the robot's muscles (Fig. 5.3).

Every function returns a :class:`Plot` (path, title, caption); the caption says what the plot shows and is
used by the HTML page.  Long logs are drawn through a min/max envelope of at most :data:`MAX_POINTS`
points per line, which keeps every peak visible.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from msk.core.errors import DataFileError
from msk.report.metrics import (
    error_series,
    geodesic_angles,
    joint_columns,
    rotation_vectors,
)

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from msk.report.artifacts import AnalysedRun, ForceTuning, Report

Array = NDArray[np.float64]
MAX_POINTS = 20000
DPI = 110
_QUAT_COLORS = {"w": "black", "x": "tab:red", "y": "tab:green", "z": "tab:blue"}
_AXIS_COLORS = ("tab:red", "tab:green", "tab:blue")


@dataclass(frozen=True)
class Plot:
    """A written PNG and what it shows."""

    path: Path
    title: str
    caption: str
    section: str = "runs"     # where the HTML page shows it: "runs", "force" (force-controller designs), "sweep"


# ------------------------------------------------------------------------------------------------ helpers

def _figure(rows: int, width: float = 9.0, row_height: float = 2.2) -> tuple[Figure, list[Axes]]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, 0.8 + row_height * rows), layout="constrained")
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    return fig, list(axes)


def _save(fig: Figure, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=DPI, metadata={"Software": None})


def envelope(t: Array, y: Array, max_points: int = MAX_POINTS) -> tuple[Array, Array]:
    """At most ``max_points`` samples of a line that keep its shape: each bucket's minimum and maximum."""
    n = t.shape[0]
    if n <= max_points:
        return t, y
    size = int(np.ceil(n / (max_points // 2)))
    nb = n // size
    body = y[: nb * size].reshape(nb, size)
    lo = np.argmin(np.where(np.isnan(body), np.inf, body), axis=1)
    hi = np.argmax(np.where(np.isnan(body), -np.inf, body), axis=1)
    base = np.arange(nb) * size
    idx = np.unique(np.concatenate([base + lo, base + hi, np.arange(nb * size, n)]))
    return t[idx], y[idx]


def _line(ax: Axes, t: Array, y: Array, **kw: Any) -> None:
    tt, yy = envelope(t, y)
    ax.plot(tt, yy, **kw)


def _rep_lines(ax: Axes, t: Array, rep: Array) -> None:
    """Dotted vertical lines where a new repetition of the trajectory starts."""
    if rep.size < 2:
        return
    starts = np.nonzero(np.diff(rep) != 0)[0] + 1
    for i in starts:
        ax.axvline(t[i], color="0.6", lw=0.8, ls=":", zorder=0)


_EVENT_COLORS = {"rupture": "tab:red", "slip": "tab:orange"}


def _event_lines(axes: list[Axes], events: list[dict[str, Any]]) -> None:
    """A vertical line at each tendon event's detection time on every panel (dashed red: rupture, orange:
    slip), labelled ``KIND MUSCLE (ACTION)`` on the top panel; a thin dotted line of the same colour at its
    injection time when there was one."""
    if not events:
        return
    from matplotlib.transforms import blended_transform_factory

    for ev in events:
        col = _EVENT_COLORS.get(str(ev.get("kind")), "tab:purple")
        td, ti = ev.get("t_detected"), ev.get("t")
        for ax in axes:
            if td is not None:
                ax.axvline(float(td), color=col, lw=1.1, ls="--", zorder=1)
            if ti is not None and td is not None and abs(float(td) - float(ti)) > 0:
                ax.axvline(float(ti), color=col, lw=0.8, ls=":", zorder=1)
        if td is not None:
            top = axes[0]
            top.text(float(td), 1.0, f" {ev.get('kind')} {ev.get('muscle')} ({ev.get('action')})",
                     transform=blended_transform_factory(top.transData, top.transAxes), color=col,
                     fontsize="x-small", ha="left", va="bottom", rotation=0, clip_on=False)


def events_caption(events: list[dict[str, Any]]) -> str:
    """The sentence a time plot's caption gets for its tendon events (empty without any)."""
    if not events:
        return ""
    parts = []
    for ev in events:
        inj = "" if ev.get("t") is None else f", injected at {float(ev['t']):.3f} s"
        parts.append(f"{ev.get('kind')} of {ev.get('muscle')} detected at {float(ev['t_detected']):.3f} s{inj} "
                     f"({ev.get('action')})")
    return (" Dashed vertical lines mark the tendon events (red: rupture, orange: slip) where detected, dotted "
            "ones of the same colour where injected: " + "; ".join(parts) + ".")


def _finish(ax: Axes, ylabel: str, legend: bool = True, ncol: int = 1) -> None:
    ax.set_ylabel(ylabel)
    ax.grid(True, lw=0.4, alpha=0.5)
    if legend and ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small", ncol=ncol, frameon=False)


def slug(text: str) -> str:
    """A file-name-safe version of a label."""
    s = re.sub(r"[^A-Za-z0-9._-]+", "-", text).strip("-.")
    return s or "run"


def _col(frame: Any, name: str) -> Array:
    return frame[name].to_numpy(dtype=float)


# ---------------------------------------------------------------------------------------------- per run

def plot_trajectory(run: AnalysedRun, path: Path) -> Plot:
    """Reference (dashed) and measured joint trajectories of one run."""
    frame, joints = run.log.frame, run.joints
    t, rep = _col(frame, "t"), _col(frame, "rep")
    sph = [j for j in joints if j.get("kind") == "spherical"]
    rev = [j for j in joints if j.get("kind") != "spherical"]
    fig, axes = _figure(2 * len(sph) + (1 if rev else 0))
    k = 0
    for j in sph:
        ax = axes[k]
        for c in ("w", "x", "y", "z"):
            col = _QUAT_COLORS[c]
            _line(ax, t, _col(frame, f"q.{j['name']}.{c}"), color=col, lw=1.2, label=f"{c}")
            _line(ax, t, _col(frame, f"q_ref.{j['name']}.{c}"), color=col, lw=1.0, ls="--")
        _rep_lines(ax, t, rep)
        _finish(ax, f"{j['name']}\nquaternion")
        ax = axes[k + 1]
        q = frame[joint_columns(j, "q")].to_numpy(dtype=float)
        qr = frame[joint_columns(j, "q_ref")].to_numpy(dtype=float)
        rv, rvr = rotation_vectors(q), rotation_vectors(qr)
        for i, c in enumerate("xyz"):
            _line(ax, t, rv[:, i], color=_AXIS_COLORS[i], lw=1.2, label=f"θ·n{c}")
            _line(ax, t, rvr[:, i], color=_AXIS_COLORS[i], lw=1.0, ls="--")
        _rep_lines(ax, t, rep)
        _finish(ax, f"{j['name']}\nrotation vector [rad]")
        k += 2
    if rev:
        ax = axes[k]
        colors = _colors(len(rev))
        for j, col in zip(rev, colors, strict=True):
            _line(ax, t, _col(frame, f"q.{j['name']}"), color=col, lw=1.2, label=j["name"])
            _line(ax, t, _col(frame, f"q_ref.{j['name']}"), color=col, lw=1.0, ls="--")
        _rep_lines(ax, t, rep)
        _finish(ax, "revolute\nangle [rad]")
    _event_lines(axes, run.log.events)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{run.label}: joint trajectories, reference dashed")
    _save(fig, path)
    parts = []
    if sph:
        parts.append("the unit quaternion (w, x, y, z) of each spherical joint and its rotation vector "
                     "(rotation axis times angle from the home pose, on the hemisphere w ≥ 0)")
    if rev:
        parts.append("the angle of each revolute joint")
    return Plot(path, f"{run.label}: joint trajectories",
                f"Run {run.label} ({run.summary['controller'] or 'controller unknown'}, "
                f"{run.summary['robot']}): "
                f"reference (dashed) and measured (solid) {' and '.join(parts)} over time; dotted "
                "vertical lines "
                "mark the start of each repetition of the trajectory (as Fig. 6.7 and 8.4-8.8, top)."
                + events_caption(run.log.events))


def plot_errors(run: AnalysedRun, path: Path) -> Plot:
    """Velocity error, Eq. 5.23 error and geodesic angle over time."""
    frame, joints = run.log.frame, run.joints
    t, rep = _col(frame, "t"), _col(frame, "rep")
    s = error_series(frame, joints)
    sph = [j for j in joints if j.get("kind") == "spherical"]
    fig, axes = _figure(3 if sph else 2)
    v_cols = [c for j in joints for c in joint_columns(j, "v")]
    vr_cols = [c for j in joints for c in joint_columns(j, "v_ref")]
    dv = frame[vr_cols].to_numpy(dtype=float) - frame[v_cols].to_numpy(dtype=float)
    nv = dv.shape[1]
    dq = frame[[f"dq.{k}" for k in range(nv)]].to_numpy(dtype=float)
    names = _component_names(joints)
    colors = _colors(nv)
    for ax, comp, norm, sym, unit in ((axes[0], dv, s.dv, "dv", "rad/s"), (axes[1], dq, s.dq, "dq", "rad")):
        for i in range(nv):
            _line(ax, t, comp[:, i], color=colors[i], lw=0.9, alpha=0.8, label=f"{sym} {names[i]}")
        _line(ax, t, norm, color="black", lw=1.4, label=f"‖{sym}‖")
        ax.axhline(0.0, color="0.3", lw=0.5)
        _rep_lines(ax, t, rep)
        _finish(ax, f"{sym} [{unit}]")
    if sph:
        ax = axes[2]
        for j, col in zip(sph, _colors(len(sph)), strict=True):
            a = geodesic_angles(frame[joint_columns(j, "q")].to_numpy(dtype=float),
                                frame[joint_columns(j, "q_ref")].to_numpy(dtype=float))
            _line(ax, t, a, color=col, lw=1.3, label=j["name"])
        ax.set_ylim(bottom=0.0)
        _rep_lines(ax, t, rep)
        _finish(ax, "angle error\n[rad]")
    _event_lines(axes, run.log.events)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{run.label}: tracking errors")
    _save(fig, path)
    means = ", ".join(f"rep {m['rep']}: mean ‖dq‖ {m['dq_mean']:.4f} rad" for m in run.summary["metrics"]
                      if m["dq_mean"] is not None)
    return Plot(path, f"{run.label}: tracking errors",
                f"Run {run.label}: the velocity error v_ref - v (top) and the Eq. 5.23 position error dq "
                "(centre), each component in colour and its norm in black"
                + (", and the geodesic angle error 2 atan2(|ε|, |η|) of each spherical joint (bottom)" if sph
                   else "")
                + f", over time (as Fig. 6.7 and 8.4-8.8). {means}." + events_caption(run.log.events))


def muscle_joints(run: AnalysedRun) -> dict[str, list[str]] | None:
    """The muscles spanning each joint of the run's robot (robot.toml ``joints`` of each muscle), in joint
    order; ``None`` when the robot cannot be loaded (then the forces are grouped as active / inactive)."""
    from msk.core.errors import MskError
    from msk.model.robot import load_robot

    name = run.summary.get("robot")
    if not name:
        return None
    try:
        robot = load_robot(name)
    except (MskError, OSError):
        return None
    logged = {m["muscle"] for m in run.summary["muscles"]}
    groups = {j.name: [m.name for m in robot.muscles if j.name in m.joints and m.name in logged]
              for j in robot.skeleton.joints}
    groups = {j: ms for j, ms in groups.items() if ms}
    covered = {m for ms in groups.values() for m in ms}
    return groups if groups and covered == logged else None


def plot_forces(run: AnalysedRun, path: Path) -> Plot | None:
    """Forces against references, one panel per joint with the muscles spanning it (a muscle spanning two
    joints is in both), and the voltages (Fig. 6.6)."""
    frame = run.log.frame
    muscles = run.summary["muscles"]
    if not muscles:
        return None
    t, rep = _col(frame, "t"), _col(frame, "rep")
    active = [m["muscle"] for m in muscles if m["active"]]
    inactive = [m["muscle"] for m in muscles if not m["active"]]
    volt = [m["muscle"] for m in muscles if f"voltage.{m['muscle']}" in frame.columns]
    by_joint = muscle_joints(run)
    if by_joint is not None:
        groups = [(f"{j}\nforce [N]", names) for j, names in by_joint.items()]
    else:
        groups = [(f"{kind}\nforce [N]", names) for kind, names in (("active", active), ("inactive", inactive))
                  if names]
    panels = groups + ([("voltage [V]", volt)] if volt else [])
    fig, axes = _figure(len(panels), width=10.0)
    colors = dict(zip([m["muscle"] for m in muscles], _colors(len(muscles)), strict=True))
    ncol = 2 if max(len(n) for _, n in panels) > 8 else 1
    for k, (ax, (label, names)) in enumerate(zip(axes, panels, strict=True)):
        for name in names:
            if k == len(groups):  # the voltage panel
                _line(ax, t, _col(frame, f"voltage.{name}"), color=colors[name], lw=1.0, label=name)
            else:
                tag = "" if name in active else " (inactive)"
                _line(ax, t, _col(frame, f"force.{name}"), color=colors[name], lw=1.2, label=name + tag)
                _line(ax, t, _col(frame, f"force_ref.{name}"), color=colors[name], lw=1.0, ls="--")
        _rep_lines(ax, t, rep)
        _finish(ax, label, ncol=ncol)
    _event_lines(axes, run.log.events)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{run.label}: muscle forces (solid) and their references (dashed)")
    _save(fig, path)
    worst = max((m for m in muscles if m["rmse"] is not None), key=lambda m: m["rmse"], default=None)
    grouping = ("one panel per joint with the muscles spanning it (a muscle spanning two joints appears in "
                "both)" if by_joint is not None else "the active muscles above the inactive ones")
    return Plot(path, f"{run.label}: muscle forces",
                f"Run {run.label}: measured (solid) and commanded (dashed) muscle forces, {grouping}"
                + (", and the motor voltage of each muscle in the same colour (bottom)" if volt else "")
                + " (as Fig. 6.6). A muscle is active when its reference rises more than max(1 N, 10 % of "
                  "the largest rise) above the force floor; the inactive ones ("
                + (", ".join(inactive) or "none")
                + ") hold the floor. Dotted vertical lines mark the start of each repetition."
                + (f" Largest force-tracking RMSE: {worst['muscle']}, {worst['rmse']:.3f} N." if worst
                   else "") + events_caption(run.log.events))


def _log_axis(ax: Axes) -> None:
    """A logarithmic y axis labelled at 1, 2 and 5 times each power of ten, in plain numbers (0.02, 0.1)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    ax.set_yscale("log")
    ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
    ax.yaxis.set_minor_formatter(NullFormatter())


def log_scale_wanted(values: list[float], ratio: float = 10.0) -> bool:
    """Whether bars of ``values`` need a log axis: all finite ones positive and max/min > ``ratio``."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    return bool(v.size >= 2 and np.all(v > 0) and v.max() / v.min() > ratio)


def plot_comparison(runs: list[AnalysedRun], path: Path) -> Plot:
    """Bars of the mean and max errors per run and repetition (Fig. 7.4, 8.3)."""
    with_angle = any(m["angle_mean"] is not None for r in runs for m in r.summary["metrics"])
    quantities = [("dv", "‖dv‖ [rad/s]"), ("dq", "‖dq‖ [rad]")] + ([("angle", "angle [rad]")] if with_angle
                                                                      else [])
    from matplotlib.figure import Figure

    fig = Figure(figsize=(max(7.0, 2.0 + 2.2 * len(runs)), 0.8 + 2.4 * len(quantities)),
                 layout="constrained")
    axes = fig.subplots(len(quantities), 2, squeeze=False)
    reps = sorted({m["rep"] for r in runs for m in r.summary["metrics"]})
    width = 0.8 / max(1, len(reps))
    x = np.arange(len(runs))
    colors = _colors(len(reps))
    logs: list[str] = []
    for qi, (key, label) in enumerate(quantities):
        for si, stat in enumerate(("mean", "max")):
            ax = axes[qi, si]
            every: list[float] = []
            for ri, rp in enumerate(reps):
                vals = []
                for r in runs:
                    m = next((m for m in r.summary["metrics"] if m["rep"] == rp), None)
                    v = m.get(f"{key}_{stat}") if m else None
                    vals.append(np.nan if v is None else v)
                every += vals
                ax.bar(x + (ri - (len(reps) - 1) / 2) * width, vals, width * 0.95, color=colors[ri],
                       label=f"rep {rp}")
            if log_scale_wanted(every):
                _log_axis(ax)
                ax.set_ylabel("log scale", fontsize="small")
                logs.append(f"{stat} {label}")
            ax.set_xticks(x, [r.label for r in runs], rotation=20 if len(runs) > 3 else 0, ha="right"
                          if len(runs) > 3 else "center", fontsize="small")
            ax.set_title(f"{stat} {label}", fontsize="medium")
            ax.grid(True, axis="y", lw=0.4, alpha=0.5)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=min(len(reps), 6), fontsize="small",
                   frameon=False)
    fig.suptitle("Controller comparison: mean and max tracking errors per repetition", x=0.02, ha="left")
    _save(fig, path)
    order = ", ".join(f"{r.rank}. {r.label}" for r in runs)
    return Plot(path, "Controller comparison",
                "Mean (left) and maximum (right) of the velocity error ‖dv‖, the Eq. 5.23 error ‖dq‖"
                + (" and the geodesic angle error" if with_angle else "")
                + f" for each run, one bar per repetition of the trajectory (as Fig. 7.4 and 8.3); lower is "
                f"better. Runs in rank order: {order}."
                + (f" Logarithmic axis (the largest bar is more than 10 times the smallest): {', '.join(logs)}."
                   if logs else ""))


def plot_overlay(runs: list[AnalysedRun], path: Path) -> Plot:
    """The tracking errors of every run on the same axes: ‖dv‖, ‖dq‖ (Eq. 5.23) and the geodesic angle
    over time, one colour per run (log axis when the runs differ more than tenfold)."""
    series = [(r, error_series(r.log.frame, r.joints)) for r in runs]
    with_angle = any(e.angle is not None for _, e in series)
    quantities = [("dv", "‖dv‖ [rad/s]"), ("dq", "‖dq‖ [rad]")] + ([("angle", "angle error [rad]")]
                                                                     if with_angle else [])
    fig, axes = _figure(len(quantities), width=10.0)
    colors = _colors(len(runs))
    logs = []
    for ax, (key, label) in zip(axes, quantities, strict=True):
        means = []
        for (run, e), col in zip(series, colors, strict=True):
            y = getattr(e, key)
            if y is None:
                continue
            t = _col(run.log.frame, "t")
            _line(ax, t, y, color=col, lw=1.0, alpha=0.9, label=f"{run.rank}. {run.label}")
            finite = y[np.isfinite(y)]
            means.append(float(np.mean(finite)) if finite.size else np.nan)
        if log_scale_wanted(means):
            _log_axis(ax)
            label += "\n(log scale)"
            logs.append(label.split(" [")[0])
        _finish(ax, label)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("Tracking errors of all runs on the same axes")
    _save(fig, path)
    return Plot(path, "Tracking errors of all runs",
                "The velocity error ‖dv‖, the Eq. 5.23 error ‖dq‖"
                + (" and the geodesic angle error (the largest of the spherical joints)" if with_angle else "")
                + " of every run over time, one colour per run (numbered by rank)."
                + (f" Logarithmic axis where the runs' mean errors differ more than tenfold: "
                   f"{', '.join(logs)}." if logs else ""))


def plot_gain_steps(tuning: ForceTuning, path: Path) -> Plot | None:
    """The step responses of a gains/1 file (``msk tune-force -o gains.toml``) simulated on the robot's
    non-linear muscles (:func:`msk.report.artifacts.gain_steps`): the 5 -> 10 N (left) and 5 -> 80 N
    (right) force steps of the state feedback (top) and the PD baseline (bottom), one colour per set of
    gains (Fig. 5.3, all muscles on four panels)."""
    from matplotlib.figure import Figure

    designs = tuning.designs
    if not designs:
        return None
    fig = Figure(figsize=(11.0, 6.6), layout="constrained")
    axes = fig.subplots(2, 2, sharex="col", squeeze=False)
    colors = _colors(len(designs))
    settle = [getattr(d, attr)[key].figures.settling_time for d in designs for attr in ("steps", "pd_steps")
              for key in ("small", "large")]
    settle = settle if all(np.isfinite(x) for x in settle) else []  # one never settles: the whole window
    for c, key in enumerate(("small", "large")):
        for r, (law, attr) in enumerate((("state feedback", "steps"), ("PD + feed-forward", "pd_steps"))):
            ax = axes[r, c]
            resps = [getattr(d, attr)[key] for d in designs]
            t_end = max(float(x.t[-1]) for x in resps)
            refs = sorted({(x.f0, x.f1) for x in resps})  # steps are scaled to each muscle's range
            for k, (f0, f1) in enumerate(refs):
                ax.plot([-0.04 * t_end, 0.0, 0.0, t_end], [f0, f0, f1, f1], "k--", lw=0.8,
                        label="reference" if (r, c, k) == (0, 0, 0) else None)
            for d, col in zip(designs, colors, strict=True):
                resp = getattr(d, attr)[key]
                ax.plot(np.r_[-0.04 * t_end, resp.t], np.r_[resp.f0, resp.force], color=col, lw=1.2,
                        label=d.name if (r, c) == (0, 0) else None)
            ends = sorted({f1 for _, f1 in refs})
            starts = sorted({f0 for f0, _ in refs})
            ax.set_title(f"{law}: {_span(starts)} N -> {_span(ends)} N", fontsize="medium")
            if settle:  # up to the slowest settling, not the whole simulated window
                ax.set_xlim(-0.04 * t_end, min(t_end, 1.25 * max(settle)))
            ax.grid(True, lw=0.4, alpha=0.5)
            if c == 0:
                ax.set_ylabel("force [N]")
            if r == 1:
                ax.set_xlabel("time after the reference step [s]")
    fig.legend(loc="outside right upper", fontsize="small", frameon=False)
    fig.suptitle(f"Force steps with the gains of {tuning.path.name} on the non-linear muscles "
                 f"(ECU period {tuning.period * 1e3:g} ms)" if tuning.period else
                 f"Force steps with the gains of {tuning.path.name}", x=0.02, ha="left")
    _save(fig, path)
    groups = "; ".join(", ".join(d.members) for d in designs if len(d.members) > 1)
    return Plot(path, f"Force steps of {tuning.path.name}", section="force", caption=
                f"The gains of {tuning.path} ({tuning.robot}) simulated on each muscle's non-linear model "
                "with its length held fixed, as msk tune-force does: the 5 -> 10 N (left) and 5 -> 80 N "
                "(right; both scaled to each muscle's force range) force steps of the state-feedback law "
                "(top) and of the PD baseline with feed-forward (bottom), one colour per muscle (as "
                "Fig. 5.3; the figures are in the table of force controllers)."
                + (f" Muscles with the same actuator, spring and gains are drawn once: {groups}." if groups
                   else ""))


def _span(values: list[float]) -> str:
    """``5`` for one value, ``54..80`` for several (the smallest and the largest)."""
    return f"{values[0]:g}" if len(values) == 1 else f"{values[0]:g}..{values[-1]:g}"


def _colors(n: int) -> list[Any]:
    from matplotlib import colormaps

    if n <= 10:
        return [colormaps["tab10"](i) for i in range(n)]
    tab20 = colormaps["tab20"]  # the ten dark colours first, then their light partners
    order = list(range(0, 20, 2)) + list(range(1, 20, 2))
    return [tab20(order[i % 20]) for i in range(n)]


def _component_names(joints: list[dict[str, Any]]) -> list[str]:
    names = []
    for j in joints:
        if j.get("kind") == "spherical":
            names += [f"{j['name']}.{c}" for c in "xyz"]
        else:
            names.append(j["name"])
    return names


# ------------------------------------------------------------------------------------------------- all

PlotTask = tuple[str, Callable[[], "Plot | None"]]


def plot_tasks(report: Report, out_dir: Path) -> list[PlotTask]:
    """The plots of a report as (description, thunk) pairs, so a caller can show progress between them."""
    runs = [r for r in report.ranked_runs() if r.summary["metrics"]]  # a run with no period has no plot
    tasks: list[PlotTask] = []
    if runs:
        tasks.append(("comparison", lambda: plot_comparison(runs, out_dir / "comparison.png")))
    if len(runs) > 1:
        tasks.append(("tracking errors of all runs", lambda: plot_overlay(runs, out_dir / "overlay.png")))
    for i, tuning in enumerate(report.tunings, start=1):
        if tuning.designs:
            tasks.append((f"steps of {tuning.path.name}",
                          lambda tu=tuning, k=i: plot_gain_steps(tu, out_dir / f"steps{k:02d}-"
                                                                           f"{slug(tu.path.stem)}.png")))
    for i, run in enumerate(report.runs, start=1):
        if not run.summary["metrics"]:
            continue
        stem = f"run{i:02d}-{slug(run.label)}"
        tasks += [
            (f"{run.label}: trajectory",
             lambda r=run, s=stem: plot_trajectory(r, out_dir / f"{s}-trajectory.png")),
            (f"{run.label}: errors", lambda r=run, s=stem: plot_errors(r, out_dir / f"{s}-errors.png")),
            (f"{run.label}: forces", lambda r=run, s=stem: plot_forces(r, out_dir / f"{s}-forces.png")),
        ]
    for i, sw in enumerate(report.sweeps, start=1):
        tasks += _sweep_tasks(sw, out_dir / f"sweep{i:02d}-{slug(sw.path.stem)}")
    return tasks


def _sweep_tasks(sw: Any, stem: Path) -> list[PlotTask]:
    """A sweep's plots (msk.report.sweep): the CDF of the runs' mean ||dq||, and against the gain."""
    from msk.report.sweep import plot_cdf, plot_gain

    def gain() -> Plot | None:
        p = plot_gain(sw, Path(f"{stem}-gain.png"))
        return None if p is None else Plot(p, f"sweep {sw.path.name}: mean ||dq|| against the gain",
                                           "Median (solid) and worst (dashed) of the runs' mean ||dq|| per gain "
                                           "value; failed runs are counted, not plotted.", "sweep")

    return [(f"sweep {sw.path.name}: CDF", lambda: Plot(
                plot_cdf(sw, Path(f"{stem}-cdf.png")), f"sweep {sw.path.name}: CDF of mean ||dq||",
                "Fraction of runs whose mean ||dq|| is at most x, per controller; a failed run is at +inf, so a "
                "curve tops out at 1 - failure rate.", "sweep")),
            (f"sweep {sw.path.name}: gain", gain)]


def write_plots(report: Report, out_dir: Path,
                on_progress: Callable[[int, int, str], None] | None = None) -> list[Plot]:
    """Write every plot of a report into ``out_dir`` (created); ``on_progress(done, total, what)``."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise DataFileError(out_dir, f"cannot create the output directory: {e.strerror or e}") from e
    tasks = plot_tasks(report, out_dir)
    plots = []
    for i, (what, make) in enumerate(tasks):
        if on_progress:
            on_progress(i, len(tasks), what)
        try:
            p = make()
        except OSError as e:
            raise DataFileError(out_dir, f"cannot write a plot: {e.strerror or e}") from e
        if p is not None:
            plots.append(p)
    if on_progress:
        on_progress(len(tasks), len(tasks), "done")
    return plots
