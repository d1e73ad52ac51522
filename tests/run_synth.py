"""Synthetic run/1 logs with known tracking errors, shared by the report tests (tests/report, tests/cli)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from msk import load_robot
from msk.io.parquet import ParquetLog
from msk.io.runlog import joints_metadata, run_columns
from msk.model import quaternion as qa

AXIS = np.array([math.cos(math.pi / 6), math.sin(math.pi / 6), 0.0])  # the sphere5 step axis (Fig. 6.3)


def make_run_log(path: Path, robot: str = "sphere5", controller: str = "dsc", deltas=(0.1, 0.2),
                 dv=(0.03, 0.04, 0.0), elbow_error=(0.05, 0.02), force_offset=0.5, n: int = 200,
                 dt: float = 0.005, drop: tuple[str, ...] = (), noise: float = 0.0, seed: int = 0,
                 latency=None, metadata: dict | None = None) -> Path:
    """A run/1 log with ``len(deltas)`` repetitions of ``n`` rows each.

    Spherical joints: q_ref a step up and down of 0.8 rad about AXIS per repetition, q = q_ref o E with E a
    rotation by ``deltas[rep]`` (+ optional noise) about x: geodesic angle ``deltas[rep]``, ||dq|| (Eq. 5.23)
    ``sin(deltas[rep] / 2)``.  Revolute joints: q = q_ref - elbow_error[rep].  v = v_ref - dv (per spherical
    joint; revolute dv entry 0.01).  Muscles m0, m1 active (ref up to 30 N), the others at 2 N; force =
    force_ref + force_offset.  Columns in ``drop`` are left out.
    """
    r = load_robot(robot)
    cols = [c for c in run_columns(r) if c not in drop]
    rng = np.random.default_rng(seed)
    reps = len(deltas)
    N = n * reps
    t = np.arange(N) * dt
    rep = np.repeat(np.arange(reps), n)
    phase = (np.arange(N) % n) / n
    s = np.sin(np.pi * phase) ** 2                  # 0 -> 1 -> 0 within a repetition
    sdot = np.pi * np.sin(2 * np.pi * phase) / (n * dt)
    data: dict[str, np.ndarray] = {"t": t, "rep": rep.astype(float)}
    k = 0
    for j in r.skeleton.joints:
        if j.is_spherical:
            ang = 0.8 * s
            q_ref = np.array([qa.from_axis_angle(AXIS, a) for a in ang])
            d = np.asarray(deltas, dtype=float)[rep] + noise * rng.standard_normal(N)
            e = np.array([qa.from_axis_angle([1.0, 0.0, 0.0], x) for x in d])
            q = np.array([qa.product(a, b) for a, b in zip(q_ref, e, strict=True)])
            dq = np.array([qa.error_fixed(a, b) for a, b in zip(q, q_ref, strict=True)])
            for i, c in enumerate("wxyz"):
                data[f"q.{j.name}.{c}"] = q[:, i]
                data[f"q_ref.{j.name}.{c}"] = q_ref[:, i]
            v_ref = np.outer(0.8 * sdot, AXIS)
            for i, c in enumerate("xyz"):
                data[f"v_ref.{j.name}.{c}"] = v_ref[:, i]
                data[f"v.{j.name}.{c}"] = v_ref[:, i] - dv[i]
                data[f"dq.{k + i}"] = dq[:, i]
            k += 3
        else:
            q_ref = 0.2 + 1.2 * s
            err = np.asarray(elbow_error, dtype=float)[rep]
            data[f"q_ref.{j.name}"] = q_ref
            data[f"q.{j.name}"] = q_ref - err
            data[f"v_ref.{j.name}"] = 1.2 * sdot
            data[f"v.{j.name}"] = 1.2 * sdot - 0.01
            data[f"dq.{k}"] = err
            k += 1
    for i, m in enumerate(r.muscle_names):
        ref = 2.0 + (28.0 * s if i < 2 else 0.0 * s)
        data[f"force_ref.{m}"] = ref
        data[f"force.{m}"] = ref + force_offset
        data[f"force_load.{m}"] = ref
        data[f"theta.{m}"] = 0.1 * s
        data[f"voltage.{m}"] = 3.0 * sdot * dt * (1 if i < 2 else 0.1)
    data["qp_fallback"] = (np.arange(N) % 50 == 7).astype(float)
    data["step_latency"] = (np.asarray(latency, dtype=float) if latency is not None
                            else 2e-4 + 1e-4 * (np.arange(N) % 10))
    data["overrun"] = (data["step_latency"] > dt).astype(float)
    meta = {"msk.schema": "run/1", "msk.robot": r.name, "msk.controller": controller, "msk.target": "sim",
            "msk.joints": joints_metadata(r), "msk.muscles": r.muscle_names, "msk.host_period": str(dt),
            "msk.exit_reason": "completed"}
    meta.update(metadata or {})
    with ParquetLog(path, cols, meta, rows_per_group=128) as log:
        for row in range(N):
            log.append(np.array([data[c][row] for c in cols]))
    return path


# ----------------------------------------------------------------------------------- quaternion angle


def anthrob_short_trajectory(name: str, duration: float, repetitions: int) -> str:
    """A trajectory.toml for the Anthrob near its start pose: one pose, the shoulder 0.3 rad about -x, the
    elbow at 0.5 rad (the default trajectory lasts 2 x 15 s; the run tests need seconds)."""
    return f"""name = "{name}"
duration = {duration!r}
repetitions = {repetitions}

[start]
shoulder = {{ axis = [0.0, 0.0, 1.0], angle = 0.0 }}
elbow = 0.2

[[poses]]
t = 0.0
shoulder = {{ axis = [-1.0, 0.0, 0.0], angle = 0.3 }}
elbow = 0.5
"""
