"""PNG plots of runs, in the style of the thesis' figures; matplotlib's Agg canvas (no display, no pyplot).

Per run:

* ``trajectory`` — reference (dashed) and measured joint trajectories: each spherical joint's quaternion
  components and its rotation vector (axis * angle), revolute joint angles (Fig. 6.7 and 8.4-8.8, top);
* ``errors`` — the velocity error v_ref - v and the Eq. 5.23 error dq over time, each component and its
  norm, and the geodesic angle error of each spherical joint (Fig. 6.7 and 8.4-8.8, lower panels);
* ``forces`` — measured forces against their references (dashed) for the active and the inactive muscles
  and the motor voltages (Fig. 6.6).

Over all runs: ``comparison`` — bars of the mean and max errors per run and repetition (Fig. 7.4, 8.3).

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

    from msk.report.artifacts import AnalysedRun, Report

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
                "mark the start of each repetition of the trajectory (as Fig. 6.7 and 8.4-8.8, top).")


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
                + f", over time (as Fig. 6.7 and 8.4-8.8). {means}.")


def plot_forces(run: AnalysedRun, path: Path) -> Plot | None:
    """Forces against references for the active and inactive muscles, and the voltages (Fig. 6.6)."""
    frame = run.log.frame
    muscles = run.summary["muscles"]
    if not muscles:
        return None
    t, rep = _col(frame, "t"), _col(frame, "rep")
    active = [m["muscle"] for m in muscles if m["active"]]
    inactive = [m["muscle"] for m in muscles if not m["active"]]
    volt = [m["muscle"] for m in muscles if f"voltage.{m['muscle']}" in frame.columns]
    panels = [p for p in (("active", active), ("inactive", inactive)) if p[1]] + ([("voltage", volt)] if volt
                                                                                  else [])
    fig, axes = _figure(len(panels))
    colors = dict(zip([m["muscle"] for m in muscles], _colors(len(muscles)), strict=True))
    ncol = 2 if len(muscles) > 8 else 1
    for ax, (kind, names) in zip(axes, panels, strict=True):
        for name in names:
            if kind == "voltage":
                _line(ax, t, _col(frame, f"voltage.{name}"), color=colors[name], lw=1.0, label=name)
            else:
                _line(ax, t, _col(frame, f"force.{name}"), color=colors[name], lw=1.2, label=name)
                _line(ax, t, _col(frame, f"force_ref.{name}"), color=colors[name], lw=1.0, ls="--")
        _rep_lines(ax, t, rep)
        if kind == "voltage":  # same colours as the force panels above
            _finish(ax, "voltage [V]", legend=not (active or inactive), ncol=ncol)
        else:
            _finish(ax, f"{kind}\nforce [N]", ncol=ncol)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{run.label}: muscle forces, reference dashed")
    _save(fig, path)
    worst = max((m for m in muscles if m["rmse"] is not None), key=lambda m: m["rmse"], default=None)
    return Plot(path, f"{run.label}: muscle forces",
                f"Run {run.label}: measured (solid) and commanded (dashed) muscle forces, the active muscles "
                f"({', '.join(active) or 'none'}) and the inactive ones that hold the force floor "
                f"({', '.join(inactive) or 'none'})"
                + (", and the motor voltage of each muscle in the same colour (bottom)" if volt else "")
                + " (as Fig. 6.6). A muscle is active when its reference rises more than max(1 N, "
                  "10 % of the "
                "largest rise) above the floor."
                + (f" Largest force-tracking RMSE: {worst['muscle']}, {worst['rmse']:.3f} N." if worst
                   else ""))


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
    for qi, (key, label) in enumerate(quantities):
        for si, stat in enumerate(("mean", "max")):
            ax = axes[qi, si]
            for ri, rp in enumerate(reps):
                vals = []
                for r in runs:
                    m = next((m for m in r.summary["metrics"] if m["rep"] == rp), None)
                    v = m.get(f"{key}_{stat}") if m else None
                    vals.append(np.nan if v is None else v)
                ax.bar(x + (ri - (len(reps) - 1) / 2) * width, vals, width * 0.95, color=colors[ri],
                       label=f"rep {rp}")
            ax.set_xticks(x, [r.label for r in runs], rotation=20 if len(runs) > 3 else 0, ha="right"
                          if len(runs) > 3 else "center", fontsize="small")
            ax.set_title(f"{stat} {label}", fontsize="medium")
            ax.grid(True, axis="y", lw=0.4, alpha=0.5)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside upper right", ncol=min(len(reps), 6), fontsize="small",
                   frameon=False)
    fig.suptitle("Controller comparison: mean and max tracking errors per repetition", x=0.02, ha="left")
    _save(fig, path)
    order = ", ".join(f"{r.rank}. {r.label}" for r in runs)
    return Plot(path, "Controller comparison",
                "Mean (left) and maximum (right) of the velocity error ‖dv‖, the Eq. 5.23 error ‖dq‖"
                + (" and the geodesic angle error" if with_angle else "")
                + f" for each run, one bar per repetition of the trajectory (as Fig. 7.4 and 8.3); lower is "
                f"better. Runs in rank order: {order}.")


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
    return tasks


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
