"""Robustness figures of a sweep (``msk sweep``, sweep/1): per controller the median, 90th percentile and
worst of each run's mean ||dq|| [rad] (Eq. 5.23, averaged over the repetitions) and the failure rate; the CDF
of mean ||dq|| per controller; for ``--set`` sweeps the figure of merit against the gain.

Statistics are over the runs that completed; a run that faulted or raised counts as a failure and is not in
the median (its tracking figures end at the fault).  In the CDF a failed run sits at +inf, so a controller's
curve tops out at 1 - failure rate.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from msk.io.sweep import SweepTable

#: The figure of merit of a run: its mean ||dq|| [rad] over the repetitions (sweep/1 column ``dq_mean``).
MERIT = "dq_mean"


def _stats(x: np.ndarray) -> dict[str, float | None]:
    x = x[np.isfinite(x)]
    if not len(x):
        return {"median": None, "p90": None, "max": None}
    return {"median": float(np.median(x)), "p90": float(np.percentile(x, 90)), "max": float(np.max(x))}


def robustness(table: SweepTable, figure: str = MERIT, by_gain: bool = False) -> list[dict[str, Any]]:
    """Per controller (and gain point, with ``by_gain``): ``controller``, ``runs``, ``failed`` (exit_reason
    not ``completed``), ``failure_rate``, ``errors`` (exit_reason ``error``), and ``figure``:
    ``{"median", "p90", "max"}`` over the completed runs (None when none completed)."""
    f = table.frame
    out: list[dict[str, Any]] = []
    for c in table.controllers:
        fc = f[f["controller"] == c]
        groups = [(None, fc)] if not by_gain else list(fc.groupby("gain", sort=True))
        for g, rows in groups:
            ok = rows["exit_reason"] == "completed"
            n = int(len(rows))
            failed = int((~ok).sum())
            vals = rows.loc[ok, figure].to_numpy(dtype=float) if figure in rows else np.array([])
            entry: dict[str, Any] = {"controller": c, "runs": n, "failed": failed,
                                     "failure_rate": failed / n if n else None,
                                     "errors": int((rows["exit_reason"] == "error").sum()), figure: _stats(vals)}
            if by_gain:
                entry["gain"] = int(g)
                entry["set"] = {k: _py(rows[k].iloc[0]) for k in table.set_columns}
            out.append(entry)
    return out


def _py(v: Any) -> Any:
    return v.item() if isinstance(v, np.generic) else v


def plot_cdf(table: SweepTable, path: Path) -> Path:
    """The empirical CDF of the runs' mean ||dq|| per controller (failed runs at +inf)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 4.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    f = table.frame
    for c in table.controllers:
        fc = f[f["controller"] == c]
        n = len(fc)
        x = np.sort(fc.loc[fc["exit_reason"] == "completed", MERIT].to_numpy(dtype=float))
        x = x[np.isfinite(x)]
        if not n or not len(x):
            continue
        y = np.arange(1, len(x) + 1) / n
        label = f"{c} ({n - len(x)} of {n} failed)" if len(x) < n else c
        ax.step(np.concatenate([[x[0]], x]), np.concatenate([[0.0], y]), where="post", label=label)
    ax.set_xscale("log")
    from matplotlib.ticker import NullFormatter

    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("mean ||dq|| of a run [rad]")
    ax.set_ylabel("fraction of runs")
    ax.set_ylim(0, 1.02)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right")
    fig.savefig(path, dpi=120, metadata={"Software": None})
    return path


def plot_gain(table: SweepTable, path: Path) -> Path | None:
    """Median and worst mean ||dq|| against the first swept ``--set`` key, per controller (None without
    a numeric key that takes two or more values)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    f = table.frame
    keys = [k for k in table.set_columns if f[k].dtype.kind == "f" and f[k].nunique() > 1]
    if not keys:
        return None
    key = keys[0]
    fig = Figure(figsize=(7.0, 4.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    for c in table.controllers:
        fc = f[(f["controller"] == c)]
        xs, med, worst, fails = [], [], [], []
        for x, rows in fc.groupby(key, sort=True):
            ok = rows["exit_reason"] == "completed"
            v = rows.loc[ok, MERIT].to_numpy(dtype=float)
            v = v[np.isfinite(v)]
            xs.append(float(x))
            med.append(float(np.median(v)) if len(v) else np.nan)
            worst.append(float(np.max(v)) if len(v) else np.nan)
            fails.append(int((~ok).sum()))
        (line,) = ax.plot(xs, med, "o-", label=f"{c} median")
        ax.plot(xs, worst, "v--", color=line.get_color(), alpha=0.7, label=f"{c} worst")
        for x, m, k in zip(xs, med, fails, strict=True):
            if k:
                ax.annotate(f"{k} failed", (x, m if np.isfinite(m) else 0.0), textcoords="offset points",
                            xytext=(3, 6), fontsize=8, color=line.get_color())
    ax.set_yscale("log")
    ax.set_xlabel(key.removeprefix("set."))
    ax.set_ylabel("mean ||dq|| of a run [rad]")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.savefig(path, dpi=120, metadata={"Software": None})
    return path


def sweep_json(table: SweepTable) -> dict[str, Any]:
    """A sweep as ``msk report --json`` documents it."""
    by_gain = len(set(table.frame["gain"])) > 1
    return {"path": str(table.path), "schema": table.metadata.get("msk.schema"),
            "robot": table.metadata.get("msk.robot"), "draws": int(table.frame["draw"].nunique()),
            "runs": int(len(table.frame)), "controllers": robustness(table),
            **({"gain_points": robustness(table, by_gain=True)} if by_gain else {})}
