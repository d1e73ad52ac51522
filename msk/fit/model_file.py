"""The fitted-muscle-model directory (docs/contracts.md "Fitted muscle model"): the model's own files, written
and read (numpy only).

    DIR/metadata.json   {"schema": "muscle-model/1", "robot", "muscles", "joints", "metrics", "settings",
                         "controllability", "sessions", "warnings", ...}
    DIR/model.npz       the model's arrays (polynomial coefficients, MLP weights, coverage grids)
    DIR/summary.md      a human-readable summary (Table 4.2 layout)
    DIR/*.png           plots (msk.fit.plots)

Reading needs numpy only.  A directory that is not a muscle model, of another schema or with missing or
inconsistent arrays raises :class:`~msk.core.errors.DataFileError` naming the directory and the problem.
"""

from __future__ import annotations

import json
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from msk.core.errors import DataFileError
from msk.core.jsonsafe import json_safe
from msk.fit.domain import DomainGrid
from msk.fit.features import JointLayout
from msk.fit.mlp_stack import MLPStack
from msk.fit.model import MuscleModel

SCHEMA = "muscle-model/1"
METADATA = "metadata.json"
WEIGHTS = "model.npz"
SUMMARY = "summary.md"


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
        (d / METADATA).write_text(json.dumps(json_safe(meta), indent=2) + "\n")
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
    from msk.core.checks import read_text_file

    text = read_text_file(mpath)  # a binary or non-UTF-8 metadata.json: DataFileError naming it
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as e:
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


def load_muscle_model(directory: str | Path) -> MuscleModel:
    """Load a fitted muscle model directory written by ``msk fit-jacobian`` (numpy only, no torch).

    Raises :class:`~msk.core.errors.DataFileError` naming the directory and what is wrong with it.
    """
    return read_model(directory)
