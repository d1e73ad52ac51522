"""The full artifact of a fit: the model (:mod:`msk.fit.model_file`), metadata with the metrics, settings,
controllability and sessions, summary.md and the plots.

    DIR/metadata.json   {"schema": "muscle-model/1", "robot", "muscles", "joints", "metrics", "settings",
                         "controllability", "sessions", "warnings", ...}
    DIR/model.npz       the model's arrays (polynomial coefficients, MLP weights, coverage grids)
    DIR/summary.md      a human-readable summary (Table 4.2 layout)
    DIR/*.png           plots (msk.fit.plots)
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from msk.fit.model_file import METADATA, SCHEMA, SUMMARY, save_model

if TYPE_CHECKING:
    from msk.fit.fitting import FitResult


def write_artifact(result: FitResult, directory: str | Path, plots: bool = True) -> dict[str, Any]:
    """Write the model, metadata (metrics, settings, controllability, sessions), summary.md and plots.

    Returns the metadata dict that was written.
    """
    d = Path(directory)
    files: dict[str, Any] = {"plots": []}
    extra = {
        "metrics": [f.to_dict() for f in result.muscles],
        "settings": result.settings.to_dict(),
        "controllability": result.controllability.to_dict(),
        "sessions": [{"path": str(p), "rows": int((result.data.session == k).sum()),
                      "setpoint": float(result.data.setpoints[k])} for k, p in enumerate(result.data.paths)],
        "session_offsets": result.session_offsets.tolist(),
        "pose_delays": dict(result.pose_delays),
        "warnings": list(result.warnings),
        "poor": result.poor,
        "timings": result.timings,
        "robot_path": str(result.data.robot.path),
        "files": files,
    }
    save_model(result.model, d, extra)          # the model first: a plotting problem must not lose it
    plot_files: list[str] = []
    if plots:
        from msk.fit.plots import write_plots

        try:
            plot_files = write_plots(result, d)
        except Exception as e:  # matplotlib backends and fonts fail in many ways; the model is written
            extra["warnings"] = list(result.warnings) + [f"plots not written: {type(e).__name__}: {e}"]
        files["plots"] = plot_files
        save_model(result.model, d, extra)
    (d / SUMMARY).write_text(summary_markdown(result, plot_files))
    return json.loads((d / METADATA).read_text())


def mm(x: float | None, decimals: int = 3) -> str:
    """A length given in metres as millimetres with fixed decimals (``0.00015`` -> ``"0.150"``); a dash for
    ``None`` or a non-finite value."""
    if x is None or not np.isfinite(x):
        return "–"
    return f"{float(x) * 1e3:.{decimals}f}"


def mm2(x: float | None, decimals: int = 4) -> str:
    """A squared length given in m^2 as mm^2 with fixed decimals (``2.25e-08`` -> ``"0.0225"``)."""
    if x is None or not np.isfinite(x):
        return "–"
    return f"{float(x) * 1e6:.{decimals}f}"


def summary_markdown(result: FitResult, plot_files: list[str]) -> str:
    """summary.md: what was fitted from what, Table 4.2 per muscle, controllability, warnings."""
    r = result
    lines = [f"# Muscle model of {r.model.robot_name}", ""]
    lines.append(f"Fitted by `msk fit-jacobian` ({SCHEMA}) from {len(r.data.paths)} session(s):")
    lines.append("")
    for k, p in enumerate(r.data.paths):
        lines.append(f"- `{p}`: {int((r.data.session == k).sum())} samples, setpoint "
                     f"{r.data.setpoints[k]:g} N")
    s = r.settings
    lines += ["", f"Force band +-{s.force_band:g} N, validation fraction {s.val_fraction:g} (blocks of "
              f"{s.block:g} s, {s.guard:g} s guard), spring expansion: {s.spring}, seed {s.seed}.", ""]
    if r.pose_delays:
        lines[-1:-1] = ["Pose readings taken as older than the length samples by "
                        + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in r.pose_delays.items())
                        + f" (sensor latency + half sample period; pose delay mode: {s.pose_delay}).", ""]
    if r.poor:
        lines += [f"**POOR FIT: {', '.join(r.poor)}** -- see the warnings below.", ""]
    lines += ["## Validation errors (Table 4.2)", "",
              "| muscle | model | samples (train/val) | MAE [mm] | MSE [mm^2] | RMSE [mm] | R^2 |",
              "| --- | --- | --- | ---: | ---: | ---: | ---: |"]
    for f in r.muscles:
        flag = " **poor**" if f.poor else ""
        lines.append(f"| {f.name}{flag} | {f.model}: {f.detail} | {f.n_train}/{f.n_val} | {mm(f.mae)} | "
                     f"{mm2(f.mse)} | {mm(f.rmse)} | {f.r2:.6f} |")
    if r.muscles:
        lines.append(f"| average | | | {mm(np.mean([f.mae for f in r.muscles]))} | "
                     f"{mm2(np.mean([f.mse for f in r.muscles]))} | {mm(np.mean([f.rmse for f in r.muscles]))} | |")
    c = r.controllability
    lines += ["", "## Tendon controllability (Section 4.4)", ""]
    lines.append(f"Over {c.n_poses} covered poses: {c.share_uncontrollable:.1%} not tendon controllable "
                 f"({c.share_rank_deficient:.1%} with rank(L^T) < n, {c.share_no_positive_nullspace:.1%} "
                 "without an all-positive null-space force).")
    if c.example is not None:
        lines.append(f"Least controllable pose: alpha = {np.round(c.example['alpha'], 4).tolist()} "
                     f"({c.example['reason']}, margin {c.example['margin']:.3g}).")
    if r.warnings:
        lines += ["", "## Warnings", ""] + [f"- {w}" for w in r.warnings]
    if plot_files:
        lines += ["", "## Plots", ""] + [f"- ![{p}]({p})" for p in plot_files]
    lines += ["", "## Use", "", "```python", "from msk.fit import load_muscle_model",
              "mm = load_muscle_model(DIR)", "mm.lengths(alpha)    # (m,) [m], up to a constant per muscle",
              "mm.jacobian(alpha)   # (m, nv): ldot = L v, tau = -L^T f",
              "mm.in_domain(alpha)  # covered by the samples?",
              "```", ""]
    return "\n".join(lines)
