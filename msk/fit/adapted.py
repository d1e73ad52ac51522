"""The adapted muscle model of ``msk run --adapt-model --save-model DIR``: the fitted model with the online
correction folded into its polynomial, written as an ordinary model directory (docs/contracts.md, "Fitted
muscle model"; loadable with ``--jacobian DIR`` and readable by ``msk report``; old readers load it as it is).

The correction of :mod:`msk.control.adaptation` is a polynomial ``delta_i = sum_e w_ie z^e`` in monomials of
the model's own normalised chart ``z`` (same Qref, centre and scale), and the model's polynomial part is a
tensor Legendre polynomial in the same ``z`` (Eq. 4.61).  Each monomial ``z_j^k`` is a combination of
``P_0 .. P_k`` (``numpy.polynomial.legendre.poly2leg``), so the sum is again a tensor Legendre polynomial:
the folded model is exactly ``l_model + delta`` and its Jacobian exactly ``L_model + d delta / d v``.
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path
from typing import Any

import numpy as np
from numpy.polynomial import legendre

from msk.core.errors import InputError
from msk.fit.model import MuscleModel
from msk.fit.model_file import save_model


def monomials_to_legendre(exponents: np.ndarray, weights: np.ndarray) -> dict[tuple[int, ...], np.ndarray]:
    """Rewrite ``sum_e W[:, e] prod_j z_j^e_j`` (exponents (p, n), weights (m, p)) in the tensor Legendre
    basis ``prod_j P_k_j(z_j)``: {Legendre exponent tuple: coefficients (m,)}."""
    out: dict[tuple[int, ...], np.ndarray] = {}
    for e, w in zip(np.asarray(exponents), np.asarray(weights).T, strict=True):
        if not np.any(w):
            continue
        per = [legendre.poly2leg([0.0] * int(k) + [1.0]) for k in e]      # z^k = sum_i c_i P_i
        terms: list[tuple[tuple[int, ...], float]] = [((), 1.0)]
        for c in per:
            terms = [(t + (i,), v * float(ci)) for t, v in terms for i, ci in enumerate(c) if ci != 0.0]
        for t, v in terms:
            out[t] = out.get(t, 0.0) + v * w
    return out


def fold_correction(model: MuscleModel, exponents: np.ndarray, weights: np.ndarray,
                    record: dict[str, Any] | None = None) -> MuscleModel:
    """The model plus the correction ``W phi(z)`` (monomials of the model's normalised chart) folded into its
    polynomial coefficients; ``record`` goes into the metadata as ``adaptation``."""
    W = np.asarray(weights, dtype=float)
    if W.shape[0] != model.m or np.asarray(exponents).shape[1] != model.n_chart:
        raise InputError(f"the correction ({W.shape[0]} muscles, {np.asarray(exponents).shape[1]} chart "
                         f"variables) does not match the model ({model.m}, {model.n_chart})")
    table = {tuple(int(x) for x in e): k for k, e in enumerate(model.poly_exponents)}
    exps = [tuple(int(x) for x in e) for e in model.poly_exponents]
    coef = [model.poly_coef[:, k].copy() for k in range(len(exps))]
    for t, c in monomials_to_legendre(exponents, W).items():
        if t not in table:
            table[t] = len(exps)
            exps.append(t)
            coef.append(np.zeros(model.m))
        coef[table[t]] = coef[table[t]] + c
    meta = dict(model.metadata)
    if record is not None:
        meta["adaptation"] = record
    return dataclasses.replace(model, poly_exponents=np.array(exps, dtype=np.int64).reshape(len(exps), -1),
                               poly_coef=np.column_stack(coef), metadata=meta)


def check_model_output(directory: str | Path, overwrite: bool) -> None:
    """``--save-model DIR`` never replaces an existing directory's contents unless ``--overwrite``."""
    d = Path(directory)
    if d.exists() and not d.is_dir():
        raise InputError(f"--save-model {d}: exists and is not a directory")
    if d.is_dir() and any(d.iterdir()) and not overwrite:
        raise InputError(f"--save-model {d}: exists and is not empty; give --overwrite to replace it, or choose "
                         "another name")


def save_adapted_model(model: MuscleModel, monitor: Any, directory: str | Path, run_log: str = "",
                       overwrite: bool = False) -> Path:
    """Write the adapted model (``model`` with the monitor's correction folded in) to ``directory``: the
    model's own metadata record is kept, ``adaptation`` (the run log, the monitor's summary) and ``source``
    (the model it was adapted from) are added."""
    check_model_output(directory, overwrite)
    record = {"run_log": run_log, "source": str(model.metadata.get("robot_path", "")), **monitor.summary()}
    folded = fold_correction(model, monitor.basis.exponents, monitor.W, record)
    d = Path(directory)
    if d.is_dir() and overwrite:
        shutil.rmtree(d)
    skip = {"schema", "robot", "muscles", "muscle_models", "nq", "nv", "joints", "mlp_stacks", "domains",
            "created", "msk_version"}
    extra = {k: v for k, v in folded.metadata.items() if k not in skip}
    extra["files"] = {"summary": "summary.md", "plots": []}
    out = save_model(folded, d, extra)
    try:
        (out / "summary.md").write_text(adapted_summary(folded, record))
    except OSError as e:
        from msk.core.errors import DataFileError

        raise DataFileError(out, f"cannot write summary.md: {e}") from e
    return out


def adapted_summary(model: MuscleModel, record: dict[str, Any]) -> str:
    """summary.md of an adapted model: what the run learned, per muscle (the fit's own metrics in
    metadata.json are those of the model it was adapted from)."""
    lines = [f"# Adapted muscle model of {model.robot_name}", "",
             f"Adapted online by `msk run --adapt-model` (run log `{record.get('run_log', '')}`), from the model "
             f"fitted on {len(model.metadata.get('sessions', []))} session(s); the correction (degree "
             f"{record.get('basis', {}).get('degree')}) is folded into the polynomial.  The metrics in "
             "metadata.json are those of the original fit.", "",
             "| muscle | updates | frozen RMS first rep [mm] | frozen RMS last rep [mm] | adapted RMS last rep [mm] "
             "| offset [mm] | shape [mm] |", "|---|---|---|---|---|---|---|"]
    for mu in record.get("muscles", []):
        lines.append(f"| {mu['name']} | {mu['updates']} | {mu['rms_frozen_first_mm']:.3f} | "
                     f"{mu['rms_frozen_last_mm']:.3f} | {mu['rms_adapted_last_mm']:.3f} | {mu['offset_mm']:.3f} | "
                     f"{mu['shape_mm']:.3f} |")
    return "\n".join(lines) + "\n"
