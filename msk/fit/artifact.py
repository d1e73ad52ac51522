"""The fitted-muscle-model directory (design.md "Fitted muscle model"): write and read.

    DIR/metadata.json   {"schema": "muscle-model/1", "robot", "muscles", "joints", "metrics", "settings",
                         "controllability", "sessions", "warnings", ...}
    DIR/model.npz       the model's arrays (polynomial coefficients, MLP weights, coverage grids)
    DIR/summary.md      a human-readable summary (Table 4.2 layout)
    DIR/*.png           plots (msk.fit.plots)

Reading needs numpy only.  A directory that is not a muscle model, of another schema or with missing or
inconsistent arrays raises :class:`~msk.errors.DataFileError` naming the directory and the problem.
"""

from __future__ import annotations

import json
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from msk.errors import DataFileError
from msk.fit.model import DomainGrid, JointLayout, MLPStack, MuscleModel

if TYPE_CHECKING:
    from msk.fit.fitting import FitResult

SCHEMA = "muscle-model/1"
METADATA = "metadata.json"
WEIGHTS = "model.npz"
SUMMARY = "summary.md"


def _json_safe(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _json_safe(obj.tolist())
    if isinstance(obj, np.generic):
        return _json_safe(obj.item())
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def model_arrays(model: MuscleModel) -> dict[str, np.ndarray]:
    """The arrays of a model, as stored in model.npz."""
    arr: dict[str, np.ndarray] = {
        "ref_quats": model.ref_quats, "offset": model.offset, "poly_center": model.poly_center,
        "poly_scale": model.poly_scale, "poly_exponents": model.poly_exponents, "poly_coef": model.poly_coef,
        "span": model.span,
    }
    for s, st in enumerate(model.mlps):
        for k, (w, b) in enumerate(zip(st.weights, st.biases, strict=True)):
            arr[f"mlp{s}_W{k}"] = w
            arr[f"mlp{s}_b{k}"] = b
        arr[f"mlp{s}_rows"] = st.rows
    for d, g in enumerate(model.domains):
        for key in ("vars", "lower", "cell", "shape", "inside", "near"):
            arr[f"domain{d}_{key}"] = getattr(g, key)
    return arr


def model_metadata(model: MuscleModel) -> dict[str, Any]:
    """The structural part of metadata.json that :func:`read_model` needs."""
    return {
        "schema": SCHEMA,
        "robot": model.robot_name,
        "muscles": list(model.muscle_names),
        "muscle_models": list(model.muscle_kinds),
        "nq": model.nq,
        "nv": model.nv,
        "joints": [{"name": j.name, "kind": j.kind, "idx_q": j.idx_q, "idx_v": j.idx_v, "idx_f": j.idx_f,
                    "idx_c": j.idx_c} for j in model.joints],
        "mlp_stacks": [{"activation": st.activation, "layers": len(st.weights) - 1,
                        "hidden": st.hidden_sizes, "networks": int(st.rows.shape[0]),
                        "outputs": int(st.rows.shape[1])} for st in model.mlps],
        "domains": [g.name for g in model.domains],
        "files": {"weights": WEIGHTS, "summary": SUMMARY},
    }


def save_model(model: MuscleModel, directory: str | Path, extra: dict[str, Any] | None = None) -> Path:
    """Write metadata.json and model.npz of ``model`` into ``directory`` (created if needed)."""
    d = Path(directory)
    try:
        d.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(d / WEIGHTS, **model_arrays(model))
        meta = model_metadata(model)
        meta["created"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
        from msk import __version__

        meta["msk_version"] = __version__
        for k, v in (extra or {}).items():
            if k not in meta:
                meta[k] = v
            elif k == "files":
                meta["files"].update(v)
        (d / METADATA).write_text(json.dumps(_json_safe(meta), indent=2) + "\n")
    except OSError as e:
        raise DataFileError(d, f"cannot write the model directory: {e}") from e
    return d


def read_model(directory: str | Path) -> MuscleModel:
    """Load a model directory (numpy only)."""
    d = Path(directory)
    if not d.is_dir():
        raise DataFileError(d, "not a directory (expected the output directory of msk fit-jacobian)")
    mpath = d / METADATA
    if not mpath.is_file():
        raise DataFileError(d, f"no {METADATA}: not a muscle model directory written by msk fit-jacobian")
    try:
        meta = json.loads(mpath.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise DataFileError(mpath, f"cannot read the model metadata: {e}") from e
    if not isinstance(meta, dict) or meta.get("schema") != SCHEMA:
        got = meta.get("schema") if isinstance(meta, dict) else None
        raise DataFileError(d, f"schema {got!r} is not a muscle model (expected {SCHEMA!r})")
    wpath = d / str(meta.get("files", {}).get("weights", WEIGHTS))
    if not wpath.is_file():
        raise DataFileError(d, f"the weights file {wpath.name} is missing")
    try:
        with np.load(wpath, allow_pickle=False) as z:
            arr = {k: z[k] for k in z.files}
    except Exception as e:  # zipfile/numpy errors on a corrupt file
        raise DataFileError(wpath, f"cannot read the model weights: {e}") from e
    try:
        joints = [JointLayout(j["name"], j["kind"], int(j["idx_q"]), int(j["idx_v"]), int(j["idx_f"]),
                              int(j["idx_c"])) for j in meta["joints"]]
        stacks = []
        for s, info in enumerate(meta.get("mlp_stacks", [])):
            n = int(info["layers"]) + 1
            stacks.append(MLPStack([arr[f"mlp{s}_W{k}"] for k in range(n)],
                                   [arr[f"mlp{s}_b{k}"] for k in range(n)],
                                   arr[f"mlp{s}_rows"].astype(np.int64), str(info["activation"])))
        domains = []
        for g, name in enumerate(meta.get("domains", [])):
            domains.append(DomainGrid(name, arr[f"domain{g}_vars"].astype(np.int64), arr[f"domain{g}_lower"],
                                      arr[f"domain{g}_cell"], arr[f"domain{g}_shape"].astype(np.int64),
                                      arr[f"domain{g}_inside"].astype(np.int64),
                                      arr[f"domain{g}_near"].astype(np.int64)))
        model = MuscleModel(
            robot_name=str(meta["robot"]), muscle_names=list(meta["muscles"]),
            muscle_kinds=list(meta["muscle_models"]), joints=joints, nq=int(meta["nq"]), nv=int(meta["nv"]),
            ref_quats=arr["ref_quats"], offset=arr["offset"], poly_center=arr["poly_center"],
            poly_scale=arr["poly_scale"], poly_exponents=arr["poly_exponents"].astype(np.int64),
            poly_coef=arr["poly_coef"], mlps=stacks, span=arr["span"].astype(bool), domains=domains,
            metadata=meta)
    except (KeyError, ValueError, TypeError, IndexError) as e:
        raise DataFileError(d, f"the model files are incomplete or inconsistent ({type(e).__name__}: {e})") from e
    m = len(model.muscle_names)
    if model.poly_coef.shape[0] != m or model.span.shape != (m, model.nv) or model.offset.shape != (m,):
        raise DataFileError(d, "the model arrays do not match its muscle list")
    return model


# ---- the full artifact of a fit ------------------------------------------------------------------------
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
              "| muscle | model | samples (train/val) | error [m] | MSE [m^2] | RMSE [m] | R^2 |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    for f in r.muscles:
        flag = " **poor**" if f.poor else ""
        lines.append(f"| {f.name}{flag} | {f.model}: {f.detail} | {f.n_train}/{f.n_val} | {f.mae:.3e} | "
                     f"{f.mse:.3e} | {f.rmse:.3e} | {f.r2:.6f} |")
    if r.muscles:
        lines.append(f"| average | | | {np.mean([f.mae for f in r.muscles]):.3e} | "
                     f"{np.mean([f.mse for f in r.muscles]):.3e} | {np.mean([f.rmse for f in r.muscles]):.3e} | |")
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
