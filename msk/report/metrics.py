"""Tracking metrics of a run/1 log: the figures of Tables B.5, B.7 and B.9 and of the run summary.

One function is the contract shared by ``msk run --json`` and ``msk report --json`` (docs/contracts.md, "Run
summary" and "msk report --json"): :func:`run_metrics`.  Both commands call it on the same table, so their
figures are identical.  The rest breaks the same errors down (per joint, per muscle) and adds the health
figures of a run (QP fallbacks, step latency, period overruns).

Definitions, per row of the log (one high-level control period):

* ``dq``: the Euclidean norm of the Eq. 5.23 error vector, the ``dq.0 .. dq.<nv-1>`` columns over all
  joints [rad] (Tables B.5-B.9, "Delta q").  For a spherical joint its three components are the vector
  part of the error quaternion, whose norm is ``sin(angle / 2)``.
* ``dv``: the norm of ``v_ref - v`` over all joints [rad/s] (the tables' "Delta q-dot"); a spherical
  joint's three entries are its angular velocity in the moving frame.
* ``angle``: the geodesic angle error [rad] of a spherical joint, ``2 atan2(|eps|, |eta|)`` of the rotation
  ``Q~ o Q_ref`` between the measured and the reference quaternion (thesis' "absolute angle error",
  Fig. 6.7 bottom), in ``[0, pi]``.  With several spherical joints the row's angle is the **largest** of the
  joints' angles (the worst-tracked ball joint at that instant), so that it stays an angle of one rotation
  and equals the single joint's angle when there is one; :func:`joint_metrics` gives each joint's own.
  It is ``None`` when the robot has no spherical joint.

Per repetition (the ``rep`` column) the mean and the maximum over the repetition's rows are taken.  Rows
where a figure is not finite (a NaN sensor value in a fault drill) are left out of that figure's mean and
max; :func:`nonfinite_rows` counts them so a report can say so.  A figure with no finite row is ``None``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from msk.core.errors import DataFileError, InputError
from msk.model import quaternion as quat

if TYPE_CHECKING:
    import pandas as pd

    from msk.io.runlog import RunLog

Array = NDArray[np.float64]

#: Keys of one :func:`run_metrics` entry, in order (docs/contracts.md).
METRIC_KEYS = ("rep", "dq_mean", "dq_max", "dv_mean", "dv_max", "angle_mean", "angle_max")

#: A muscle counts as *active* when its force reference rises above the run's force floor (the smallest
#: reference of any muscle, i.e. the ``force_min`` the force distribution keeps) by more than both of these:
ACTIVE_MIN_RISE = 1.0        # [N]
ACTIVE_MIN_FRACTION = 0.1    # of the largest rise of any muscle in the run

#: Percentiles of the step latency (linear interpolation between order statistics, numpy's default).
LATENCY_PERCENTILES = (50.0, 99.0)


# --------------------------------------------------------------------------------------------- quaternions

def _valid(a: Array) -> NDArray[np.bool_]:
    """Rows (...,) of a quaternion array (..., 4) that are finite and not zero (a NaN reading is neither)."""
    return np.all(np.isfinite(a), axis=-1) & np.any(a != 0.0, axis=-1)


def geodesic_angles(q: Array, q_ref: Array) -> Array:
    """Angle [rad] of the rotation between unit quaternions ``q`` and ``q_ref``, in ``[0, pi]``.

    ``q``, ``q_ref``: (..., 4) arrays in the thesis order ``(eta, eps1, eps2, eps3)`` = (w, x, y, z), the
    order of the log's ``.w .x .y .z`` columns.  The magnitude ``2 atan2(|eps|, |eta|)`` of ``Q~ o Q_ref``
    (Eq. A.18, A.20), computed by scipy's ``Rotation``: symmetric in its arguments, blind to the sign of
    either quaternion (both cover the same rotation) and to a common scale.  NaN where a row is not finite.
    """
    a, b = np.broadcast_arrays(np.asarray(q, dtype=float), np.asarray(q_ref, dtype=float))
    ok = _valid(a) & _valid(b)
    out = np.full(ok.shape, np.nan)
    if ok.any():
        out[ok] = (quat.rotations(a[ok]).inv() * quat.rotations(b[ok])).magnitude()
    return out


def rotation_vectors(q: Array) -> Array:
    """Rotation vectors ``angle * axis`` [rad] of unit quaternions (..., 4) in thesis order (log map).

    scipy's ``Rotation.as_rotvec``: the representative on the hemisphere ``eta >= 0`` (Section 5.2), so
    the angle is in [0, pi].  NaN where a row is not finite.
    """
    a = np.asarray(q, dtype=float)
    ok = _valid(a)
    out = np.full(a.shape[:-1] + (3,), np.nan)
    if ok.any():
        out[ok] = quat.rotations(a[ok]).as_rotvec()
    return out


# ------------------------------------------------------------------------------------------------ columns

def joint_columns(joint: dict[str, Any], prefix: str) -> list[str]:
    """Columns of one joint: ``q``/``q_ref`` give .w/.x/.y/.z (spherical) or the bare name, ``v``/``v_ref``
    .x/.y/.z."""
    name, spherical = joint["name"], joint.get("kind") == "spherical"
    if not spherical:
        return [f"{prefix}.{name}"]
    comps = ("w", "x", "y", "z") if prefix in ("q", "q_ref") else ("x", "y", "z")
    return [f"{prefix}.{name}.{c}" for c in comps]


def infer_joints(columns: list[str]) -> list[dict[str, Any]]:
    """Joints from the ``q_ref.*`` columns, for a log without ``msk.joints`` metadata."""
    joints: list[dict[str, Any]] = []
    seen: set[str] = set()
    for c in columns:
        if not c.startswith("q_ref."):
            continue
        rest = c[len("q_ref."):]
        base, _, comp = rest.rpartition(".")
        if base and comp in ("w", "x", "y", "z") and f"q_ref.{base}.w" in columns:
            if base not in seen:
                seen.add(base)
                joints.append({"name": base, "kind": "spherical", "nv": 3})
        elif rest not in seen:
            seen.add(rest)
            joints.append({"name": rest, "kind": "revolute", "nv": 1})
    return joints


def infer_muscles(columns: list[str]) -> list[str]:
    """Muscle names from the ``force_ref.*`` columns, in column order."""
    return [c[len("force_ref."):] for c in columns if c.startswith("force_ref.")]


def _dq_offsets(joints: list[dict[str, Any]]) -> list[int]:
    offs, k = [], 0
    for j in joints:
        offs.append(k)
        k += int(j.get("nv", 3 if j.get("kind") == "spherical" else 1))
    return offs + [k]


def _block(frame: pd.DataFrame, cols: list[str]) -> Array:
    missing = [c for c in cols if c not in frame.columns]
    if missing:
        more = f" (and {len(missing) - 6} more)" if len(missing) > 6 else ""
        raise InputError(f"missing column(s) {', '.join(missing[:6])}{more}")
    if not cols:
        return np.empty((len(frame), 0))
    return frame[cols].to_numpy(dtype=float)


def _norm(x: Array) -> Array:
    return np.sqrt(np.sum(x * x, axis=1))


def _joints(frame: pd.DataFrame, joints: list[dict[str, Any]] | None) -> list[dict[str, Any]]:
    js = list(joints) if joints else infer_joints(list(frame.columns))
    if not js:
        raise InputError("no joints: neither msk.joints metadata nor q_ref.* columns")
    return js


# ---------------------------------------------------------------------------------------- error series

@dataclass(frozen=True)
class ErrorSeries:
    """Per-row error figures of a run (see the module docstring)."""

    dq: Array            # (N,) norm of Eq. 5.23 over all joints [rad]
    dv: Array            # (N,) norm of v_ref - v over all joints [rad/s]
    angle: Array | None  # (N,) largest geodesic angle of the spherical joints [rad]; None without one


def error_series(frame: pd.DataFrame, joints: list[dict[str, Any]] | None) -> ErrorSeries:
    """Per-row error figures of a run: ``dq`` [rad], ``dv`` [rad/s] (norms over all joints) and ``angle``
    [rad] (largest geodesic angle of the spherical joints, ``None`` without one); see the module docstring.

    ``joints``: the log's ``msk.joints`` list of ``{name, kind, nv}`` (inferred from the columns if empty).
    Raises :class:`InputError` naming missing columns.
    """
    js = _joints(frame, joints)
    nv = _dq_offsets(js)[-1]
    dq = _norm(_block(frame, [f"dq.{k}" for k in range(nv)]))
    v_cols = [c for j in js for c in joint_columns(j, "v")]
    vr_cols = [c for j in js for c in joint_columns(j, "v_ref")]
    dv = _norm(_block(frame, vr_cols) - _block(frame, v_cols))
    angle = None
    sph = [j for j in js if j.get("kind") == "spherical"]
    if sph:
        angles = np.column_stack([_joint_angle(frame, j) for j in sph])
        angle = np.max(angles, axis=1)  # NaN in any joint -> NaN row (left out of the figures)
    return ErrorSeries(dq, dv, angle)


def _joint_angle(frame: pd.DataFrame, joint: dict[str, Any]) -> Array:
    return geodesic_angles(_block(frame, joint_columns(joint, "q")),
                           _block(frame, joint_columns(joint, "q_ref")))


def _stats(x: Array | None) -> tuple[float | None, float | None]:
    if x is None:
        return None, None
    f = x[np.isfinite(x)]
    if f.size == 0:
        return None, None
    return float(np.mean(f)), float(np.max(f))


def repetitions(frame: pd.DataFrame) -> list[int]:
    """The repetition indices present in the log's ``rep`` column, ascending."""
    rep = frame["rep"].to_numpy(dtype=float)
    return [int(r) for r in np.unique(rep[np.isfinite(rep)])]


def _rep_masks(frame: pd.DataFrame) -> list[tuple[int, NDArray[np.bool_]]]:
    rep = frame["rep"].to_numpy(dtype=float)
    return [(r, rep == r) for r in repetitions(frame)]


def _figures(rep: int, dq: Array, dv: Array, angle: Array | None) -> dict[str, Any]:
    dq_mean, dq_max = _stats(dq)
    dv_mean, dv_max = _stats(dv)
    a_mean, a_max = _stats(angle)
    return {"rep": rep, "dq_mean": dq_mean, "dq_max": dq_max, "dv_mean": dv_mean, "dv_max": dv_max,
            "angle_mean": a_mean, "angle_max": a_max}


# ------------------------------------------------------------------------------------------ the contract

def run_metrics(frame: pd.DataFrame, joints: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Tracking figures per repetition: the ``metrics`` list of ``msk run --json`` and ``msk report --json``.

    ``frame``: the run/1 table (pandas, one row per high-level period, with ``rep``, ``dq.*``, ``v.*``,
    ``v_ref.*`` and, for spherical joints, the ``q.*`` / ``q_ref.*`` quaternion columns); ``joints``: the
    log's ``msk.joints`` list of ``{"name", "kind", "nv"}`` in skeleton order (``v`` / ``dq`` order).

    Returns one dict per repetition, ascending, with exactly the keys :data:`METRIC_KEYS`:
    ``rep`` (int), ``dq_mean``, ``dq_max`` [rad] (norm of Eq. 5.23 over all joints), ``dv_mean``, ``dv_max``
    [rad/s] (norm of ``v_ref - v``), ``angle_mean``, ``angle_max`` [rad] (geodesic angle; the largest of
    the spherical joints' angles per row; ``None`` without a spherical joint).  Values are Python floats
    or ``None`` (no finite row).  Raises :class:`msk.core.errors.InputError` naming missing columns.
    """
    s = error_series(frame, joints)
    return [_figures(r, s.dq[m], s.dv[m], None if s.angle is None else s.angle[m])
            for r, m in _rep_masks(frame)]


# ------------------------------------------------------------------------------------------- breakdowns

def joint_metrics(frame: pd.DataFrame, joints: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The figures of :func:`run_metrics` per repetition and per joint.

    One dict per (repetition, joint): ``rep``, ``joint`` (name), ``kind``, and ``dq_mean``, ``dq_max``
    [rad] (norm of the joint's own Eq. 5.23 components: ``|q_ref - q|`` for a revolute joint),
    ``dv_mean``, ``dv_max`` [rad/s], ``angle_mean``, ``angle_max`` [rad] (geodesic angle of a spherical
    joint, ``None`` for a revolute one: its angle error is its ``dq``).
    """
    js = _joints(frame, joints)
    offs = _dq_offsets(js)
    series = []
    for i, j in enumerate(js):
        dq = _norm(_block(frame, [f"dq.{k}" for k in range(offs[i], offs[i + 1])]))
        dv = _norm(_block(frame, joint_columns(j, "v_ref")) - _block(frame, joint_columns(j, "v")))
        angle = _joint_angle(frame, j) if j.get("kind") == "spherical" else None
        series.append((j, dq, dv, angle))
    out: list[dict[str, Any]] = []
    for r, m in _rep_masks(frame):
        for j, dq, dv, angle in series:
            f = _figures(r, dq[m], dv[m], None if angle is None else angle[m])
            out.append({"rep": r, "joint": j["name"], "kind": j.get("kind", "")} |
                       {k: v for k, v in f.items() if k != "rep"})
    return out


def muscle_metrics(frame: pd.DataFrame, muscles: list[str] | None) -> list[dict[str, Any]]:
    """Force tracking of the low-level loop per muscle: measured ``force.<m>`` against ``force_ref.<m>``.

    One dict per muscle present with both columns (robot.toml order): ``muscle``, ``rmse``, ``mae``,
    ``max_error`` [N] over the whole run (finite rows), ``per_rep`` (list of ``{"rep", "rmse"}``),
    ``ref_min``, ``ref_max``, ``force_max`` [N], ``rise`` [N] (how far its reference rises above the run's
    force floor) and ``active`` (bool: ``rise`` above both :data:`ACTIVE_MIN_RISE` and
    :data:`ACTIVE_MIN_FRACTION` of the largest rise, Fig. 6.6's active against inactive forces).
    """
    names = list(muscles) if muscles else infer_muscles(list(frame.columns))
    present = [m for m in names if f"force.{m}" in frame.columns and f"force_ref.{m}" in frame.columns]
    if not present:
        return []
    f = _block(frame, [f"force.{m}" for m in present])
    fr = _block(frame, [f"force_ref.{m}" for m in present])
    with np.errstate(all="ignore"):
        finite_ref = np.where(np.isfinite(fr), fr, np.nan)
        floor = np.nanmin(finite_ref) if np.isfinite(finite_ref).any() else 0.0
        peaks = np.array([np.nanmax(c) if np.isfinite(c).any() else np.nan for c in finite_ref.T])
    rises = peaks - floor
    largest = float(np.nanmax(rises)) if np.isfinite(rises).any() else 0.0
    threshold = max(ACTIVE_MIN_RISE, ACTIVE_MIN_FRACTION * largest)
    masks = _rep_masks(frame)
    out = []
    for i, m in enumerate(present):
        e = f[:, i] - fr[:, i]
        ok = np.isfinite(e)
        per_rep = []
        for r, mask in masks:
            ee = e[mask & ok]
            per_rep.append({"rep": r, "rmse": float(np.sqrt(np.mean(ee * ee))) if ee.size else None})
        ee = e[ok]
        out.append({
            "muscle": m,
            "rmse": float(np.sqrt(np.mean(ee * ee))) if ee.size else None,
            "mae": float(np.mean(np.abs(ee))) if ee.size else None,
            "max_error": float(np.max(np.abs(ee))) if ee.size else None,
            "per_rep": per_rep,
            "ref_min": _finite_or_none(np.nanmin(finite_ref[:, i]) if np.isfinite(fr[:, i]).any() else None),
            "ref_max": _finite_or_none(peaks[i]),
            "force_max": _finite_or_none(np.nanmax(f[:, i]) if np.isfinite(f[:, i]).any() else None),
            "rise": _finite_or_none(rises[i]),
            "active": bool(np.isfinite(rises[i]) and rises[i] > threshold),
        })
    return out


def _finite_or_none(x: Any) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def qp_fallbacks(frame: pd.DataFrame) -> dict[str, Any] | None:
    """How often the force distribution fell back to bounded least squares (``qp_fallback`` column).

    ``{"count", "steps", "fraction", "per_rep": [{"rep", "count"}]}``; ``None`` if the column is absent.
    """
    if "qp_fallback" not in frame.columns:
        return None
    x = frame["qp_fallback"].to_numpy(dtype=float)
    hit = np.isfinite(x) & (x > 0.5)
    steps = int(np.isfinite(x).sum())
    return {"count": int(hit.sum()), "steps": steps, "fraction": float(hit.sum() / steps) if steps else None,
            "per_rep": [{"rep": r, "count": int((hit & m).sum())} for r, m in _rep_masks(frame)]}


def latency_stats(latency: Array) -> dict[str, float | None]:
    """``{"p50", "p99", "max", "mean"}`` [s] of step latencies (finite values; ``None`` if there are none).

    Percentiles interpolate linearly between order statistics (numpy's default); ``msk run`` may use this
    to print the same ``step_latency`` figures as the report.
    """
    x = np.asarray(latency, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"p50": None, "p99": None, "max": None, "mean": None}
    p50, p99 = np.percentile(x, LATENCY_PERCENTILES)
    return {"p50": float(p50), "p99": float(p99), "max": float(np.max(x)), "mean": float(np.mean(x))}


def timing(frame: pd.DataFrame, metadata: dict[str, Any] | None = None) -> dict[str, Any] | None:
    """Step latency [s] and period overruns of the high-level loop.

    From the ``step_latency`` / ``overrun`` columns where present (``source: "columns"``), else from the
    log's ``msk.timing`` metadata (``source: "metadata"``); ``None`` if neither is there.  Keys: ``p50``,
    ``p99``, ``max``, ``mean`` [s], ``overruns`` (count or ``None``), ``steps``, ``host_period`` [s],
    ``wall_time`` [s] and ``real_time_factor`` when the metadata has them, and ``source``.
    """
    md = metadata or {}
    meta_t = md.get("timing") if isinstance(md.get("timing"), dict) else {}
    host_period = _finite_or_none(_to_float(md.get("host_period")))
    out: dict[str, Any] | None = None
    if "step_latency" in frame.columns:
        lat = frame["step_latency"].to_numpy(dtype=float)
        out = dict(latency_stats(lat), steps=int(np.isfinite(lat).sum()), source="columns")
        if "overrun" in frame.columns:
            ov = frame["overrun"].to_numpy(dtype=float)
            out["overruns"] = int((np.isfinite(ov) & (ov > 0.5)).sum())
        elif host_period:
            out["overruns"] = int((lat[np.isfinite(lat)] > host_period).sum())
        else:
            out["overruns"] = _meta_int(meta_t.get("overruns"))
    elif meta_t:
        sl = meta_t.get("step_latency") if isinstance(meta_t.get("step_latency"), dict) else meta_t
        out = {k: _finite_or_none(_to_float(sl.get(k))) for k in ("p50", "p99", "max", "mean")}
        out.update(steps=None, overruns=_meta_int(meta_t.get("overruns")), source="metadata")
        if "overrun" in frame.columns:
            ov = frame["overrun"].to_numpy(dtype=float)
            out["overruns"] = int((np.isfinite(ov) & (ov > 0.5)).sum())
    if out is None:
        return None
    out["host_period"] = host_period
    for k in ("wall_time", "real_time_factor"):
        if k in meta_t:
            out[k] = _finite_or_none(_to_float(meta_t.get(k)))
    return out


def _to_float(x: Any) -> float | None:
    try:
        return None if x is None or isinstance(x, bool) else float(x)
    except (TypeError, ValueError):
        return None


def _meta_int(x: Any) -> int | None:
    f = _to_float(x)
    return int(f) if f is not None and math.isfinite(f) else None


def nonfinite_rows(frame: pd.DataFrame, joints: list[dict[str, Any]]) -> int:
    """Rows whose ``dq``, ``dv`` or ``angle`` figure is not finite (left out of the means and maxima)."""
    s = error_series(frame, joints)
    bad = np.zeros(len(frame), dtype=bool)
    for x in (s.dq, s.dv, s.angle):
        if x is not None:
            bad |= ~np.isfinite(x)
    return int(bad.sum())


# --------------------------------------------------------------------------------------- a whole run

def summarize_run(log: RunLog) -> dict[str, Any]:
    """The ``runs`` entry of ``msk report --json`` for one loaded run log.

    Keys: ``log`` (path), ``controller``, ``robot``, ``target``, ``exit_reason``, ``rows``, ``duration``
    [s], ``nonfinite_rows``, ``metrics`` (:func:`run_metrics`), ``joints`` (:func:`joint_metrics`),
    ``muscles`` (:func:`muscle_metrics`), ``qp_fallback`` (:func:`qp_fallbacks`), ``timing``
    (:func:`timing`) and ``events`` (the log's ``msk.events``: the tendon events, run time [s]).  Raises
    :class:`DataFileError` naming the log when columns are missing.
    """
    frame = log.frame
    joints = log.joints
    try:
        metrics = run_metrics(frame, joints)
        per_joint = joint_metrics(frame, joints)
        bad = nonfinite_rows(frame, joints)
    except InputError as e:
        raise DataFileError(log.path, f"not a complete run log: {e.message}") from e
    t = frame["t"].to_numpy(dtype=float)
    t = t[np.isfinite(t)]
    md = {"timing": log.meta_json("msk.timing", None), "host_period": log.metadata.get("msk.host_period")}
    return {
        "log": str(log.path),
        "controller": log.controller,
        "robot": log.robot,
        "metrics": metrics,
        "target": log.metadata.get("msk.target", ""),
        "exit_reason": log.metadata.get("msk.exit_reason"),
        "rows": int(len(frame)),
        "duration": float(t[-1] - t[0]) if t.size > 1 else 0.0,
        "nonfinite_rows": bad,
        "joints": per_joint,
        "muscles": muscle_metrics(frame, log.muscles),
        "qp_fallback": qp_fallbacks(frame),
        "timing": timing(frame, md),
        "events": log.events,
    }


def rank_key(summary: dict[str, Any]) -> tuple[float, float]:
    """Sort key of a run (lower is better): the mean over repetitions of ``dq_mean``, then of ``dq_max``."""
    def avg(key: str) -> float:
        vals = [m[key] for m in summary.get("metrics", []) if m.get(key) is not None]
        return float(np.mean(vals)) if vals else math.inf
    return avg("dq_mean"), avg("dq_max")
