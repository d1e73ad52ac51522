"""msk.report.metrics against hand-computed figures of small synthetic run/1 logs.

``make_run_log`` writes a run/1 log of a shipped robot with ParquetLog and the column helpers of
msk.io.runlog, with a *known* error: the measured quaternion is the reference rotated by a constant
angle ``delta`` per repetition, the velocity error is a constant vector, forces miss their references by
a constant offset.  The other report tests import it from here.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from run_synth import AXIS, make_run_log  # noqa: E402

from msk.core.errors import DataFileError, InputError
from msk.io.runlog import read_run_log
from msk.model import quaternion as qa
from msk.report.metrics import (
    METRIC_KEYS,
    geodesic_angles,
    joint_metrics,
    latency_stats,
    muscle_metrics,
    qp_fallbacks,
    rotation_vectors,
    run_metrics,
    summarize_run,
    timing,
)


def test_angle_is_zero_for_equal_quaternions():
    rng = np.random.default_rng(1)
    q = qa.normalize(rng.standard_normal((50, 4)))
    assert np.allclose(geodesic_angles(q, q), 0.0, atol=1e-7)
    assert np.allclose(geodesic_angles(q, -q), 0.0, atol=1e-7)  # same rotation, other sign


@pytest.mark.parametrize("angle", [0.0, 1e-4, 0.3, 1.0, 2.5, math.pi])
def test_angle_equals_the_rotation_angle(angle):
    rng = np.random.default_rng(2)
    q = qa.normalize(rng.standard_normal(4))
    e = qa.from_axis_angle(rng.standard_normal(3), angle)
    for q_ref in (qa.product(q, e), qa.product(e, q)):  # rotated in the moving or in the fixed frame
        assert geodesic_angles(q, q_ref) == pytest.approx(angle, abs=1e-9)
        assert geodesic_angles(q, q_ref) == pytest.approx(qa.geodesic_angle(q, q_ref), abs=1e-12)


def test_angle_is_symmetric_sign_and_scale_invariant_and_in_range():
    rng = np.random.default_rng(3)
    a = qa.normalize(rng.standard_normal((200, 4)))
    b = qa.normalize(rng.standard_normal((200, 4)))
    ab = geodesic_angles(a, b)
    assert np.allclose(ab, geodesic_angles(b, a))
    assert np.allclose(ab, geodesic_angles(-a, b))
    assert np.allclose(ab, geodesic_angles(3.0 * a, 0.5 * b))
    c = qa.normalize(rng.standard_normal(4))  # a common rotation of both leaves the angle
    ca = np.array([qa.product(c, x) for x in a])
    cb = np.array([qa.product(c, x) for x in b])
    assert np.allclose(ab, geodesic_angles(ca, cb))
    assert (ab >= 0).all() and (ab <= math.pi + 1e-12).all()


def test_rotation_vector_of_a_known_rotation():
    q = qa.from_axis_angle(AXIS, 0.7)
    assert np.allclose(rotation_vectors(q), 0.7 * AXIS)
    assert np.allclose(rotation_vectors(-q), 0.7 * AXIS)
    assert np.allclose(rotation_vectors(np.array([1.0, 0, 0, 0])), 0.0)


# ----------------------------------------------------------------------------------------- run_metrics

def test_run_metrics_of_a_known_constant_error(tmp_path):
    log = read_run_log(make_run_log(tmp_path / "run.parquet"))
    m = run_metrics(log.frame, log.joints)
    assert [x["rep"] for x in m] == [0, 1]
    assert all(tuple(x) == METRIC_KEYS for x in m)
    assert all(isinstance(x["rep"], int) for x in m)
    for x, delta in zip(m, (0.1, 0.2), strict=True):
        assert x["angle_mean"] == pytest.approx(delta, abs=1e-9)
        assert x["angle_max"] == pytest.approx(delta, abs=1e-9)
        assert x["dq_mean"] == pytest.approx(math.sin(delta / 2), abs=1e-9)
        assert x["dq_max"] == pytest.approx(math.sin(delta / 2), abs=1e-9)
        assert x["dv_mean"] == pytest.approx(0.05, abs=1e-12)
        assert x["dv_max"] == pytest.approx(0.05, abs=1e-12)


def test_run_metrics_mean_and_max_of_a_varying_error():
    # one revolute joint, dq = 0, 1, 2, 3 in rep 0 and 4, 4 in rep 1; dv = 3-4-5 triangle in rep 1
    joints = [{"name": "j", "kind": "revolute", "nv": 1}]
    frame = pd.DataFrame({"t": np.arange(6.0), "rep": [0, 0, 0, 0, 1, 1], "dq.0": [0, 1, -2, 3, 4, 4],
                          "q.j": 0.0, "q_ref.j": 0.0, "v.j": [0, 0, 0, 0, 1, 1],
                          "v_ref.j": [0, 0, 0, 0, 1, 6]})
    m = run_metrics(frame, joints)
    assert m[0] == {"rep": 0, "dq_mean": 1.5, "dq_max": 3.0, "dv_mean": 0.0, "dv_max": 0.0,
                    "angle_mean": None, "angle_max": None}
    assert m[1]["dq_mean"] == 4.0 and m[1]["dv_mean"] == 2.5 and m[1]["dv_max"] == 5.0


def test_run_metrics_spherical_and_revolute(tmp_path):
    log = read_run_log(make_run_log(tmp_path / "arm.parquet", robot="anthrob", deltas=(0.1, 0.3),
                                    elbow_error=(0.05, 0.02)))
    m = run_metrics(log.frame, log.joints)
    for x, delta, e in zip(m, (0.1, 0.3), (0.05, 0.02), strict=True):
        assert x["dq_mean"] == pytest.approx(math.hypot(math.sin(delta / 2), e), abs=1e-9)
        assert x["dv_mean"] == pytest.approx(math.hypot(0.05, 0.01), abs=1e-12)
        assert x["angle_mean"] == pytest.approx(delta, abs=1e-9)   # only the spherical joint counts
    per = joint_metrics(log.frame, log.joints)
    assert [(p["rep"], p["joint"]) for p in per] == [(0, "shoulder"), (0, "elbow"), (1, "shoulder"),
                                                     (1, "elbow")]
    assert per[1]["dq_mean"] == pytest.approx(0.05) and per[1]["angle_mean"] is None
    assert per[1]["dv_max"] == pytest.approx(0.01)
    assert per[2]["dq_max"] == pytest.approx(math.sin(0.15)) and per[2]["angle_max"] == pytest.approx(0.3)


def test_angle_of_several_spherical_joints_is_the_largest():
    rng = np.random.default_rng(4)
    joints = [{"name": "a", "kind": "spherical", "nv": 3}, {"name": "b", "kind": "spherical", "nv": 3}]
    cols: dict[str, object] = {"t": np.arange(3.0), "rep": 0.0}
    angles = {"a": [0.1, 0.5, 0.2], "b": [0.3, 0.1, 0.2]}
    for name in ("a", "b"):
        ref = qa.normalize(rng.standard_normal((3, 4)))
        q = np.array([qa.product(r, qa.from_axis_angle([0, 0, 1], x)) for r, x in zip(ref, angles[name],
                                                                                      strict=True)])
        for i, c in enumerate("wxyz"):
            cols[f"q.{name}.{c}"], cols[f"q_ref.{name}.{c}"] = q[:, i], ref[:, i]
        for c in "xyz":
            cols[f"v.{name}.{c}"] = cols[f"v_ref.{name}.{c}"] = 0.0
    for k in range(6):
        cols[f"dq.{k}"] = 0.0
    m = run_metrics(pd.DataFrame(cols), joints)[0]
    assert m["angle_max"] == pytest.approx(0.5)
    assert m["angle_mean"] == pytest.approx((0.3 + 0.5 + 0.2) / 3)


def test_nonfinite_rows_are_left_out(tmp_path):
    log = read_run_log(make_run_log(tmp_path / "run.parquet"))
    frame = log.frame.copy()
    frame.loc[5, "dq.1"] = np.nan
    frame.loc[6, "q.ball.w"] = np.nan
    m = run_metrics(frame, log.joints)
    assert m[0]["dq_mean"] == pytest.approx(math.sin(0.05))
    assert m[0]["angle_max"] == pytest.approx(0.1)
    frame.loc[frame["rep"] == 1, "dq.0"] = np.nan
    assert run_metrics(frame, log.joints)[1]["dq_mean"] is None


def test_missing_columns_are_named(tmp_path):
    log = read_run_log(make_run_log(tmp_path / "run.parquet", drop=("dq.2",)))
    with pytest.raises(InputError, match="dq.2"):
        run_metrics(log.frame, log.joints)
    with pytest.raises(DataFileError, match="run.parquet.*dq.2"):
        summarize_run(log)


def test_joints_inferred_without_metadata(tmp_path):
    log = read_run_log(make_run_log(tmp_path / "arm.parquet", robot="anthrob"))
    assert run_metrics(log.frame, []) == run_metrics(log.frame, log.joints)


# ---------------------------------------------------------------------------- muscles, QP, timing

def test_muscle_force_rmse_and_activity(tmp_path):
    log = read_run_log(make_run_log(tmp_path / "run.parquet", force_offset=0.5))
    mm = muscle_metrics(log.frame, log.muscles)
    assert [x["muscle"] for x in mm] == ["m1", "m2", "m3", "m4", "m5"]
    for x in mm:
        assert x["rmse"] == pytest.approx(0.5) and x["mae"] == pytest.approx(0.5)
        assert x["max_error"] == pytest.approx(0.5)
        assert [p["rmse"] for p in x["per_rep"]] == pytest.approx([0.5, 0.5])
    assert [x["active"] for x in mm] == [True, True, False, False, False]
    assert mm[0]["ref_max"] == pytest.approx(30.0, abs=0.01) and mm[2]["ref_max"] == pytest.approx(2.0)


def test_muscle_rmse_of_a_varying_error():
    frame = pd.DataFrame({"t": np.arange(4.0), "rep": 0.0, "force.a": [1.0, 2.0, 3.0, 4.0],
                          "force_ref.a": [1.0, 0.0, 3.0, 5.0]})
    x = muscle_metrics(frame, ["a", "absent"])
    assert len(x) == 1 and x[0]["rmse"] == pytest.approx(math.sqrt((0 + 4 + 0 + 1) / 4))
    assert x[0]["max_error"] == 2.0 and x[0]["active"]  # its reference rises 5 N above the floor


def test_qp_fallbacks_and_timing(tmp_path):
    lat = np.concatenate([np.full(398, 1e-3), [7e-3, 9e-3]])  # two overruns of the 5 ms period
    log = read_run_log(make_run_log(tmp_path / "run.parquet", latency=lat))
    qp = qp_fallbacks(log.frame)
    assert qp["count"] == 8 and qp["steps"] == 400 and qp["fraction"] == pytest.approx(0.02)
    assert [p["count"] for p in qp["per_rep"]] == [4, 4]
    tm = summarize_run(log)["timing"]
    assert tm["source"] == "columns" and tm["overruns"] == 2 and tm["steps"] == 400
    assert tm["p50"] == pytest.approx(1e-3) and tm["max"] == pytest.approx(9e-3)
    assert tm["p99"] == pytest.approx(np.percentile(lat, 99))
    assert latency_stats(np.array([np.nan]))["p50"] is None


def test_extended_columns_may_be_absent(tmp_path):
    meta = {"msk.timing": {"step_latency": {"p50": 1e-4, "p99": 3e-4, "max": 5e-4}, "overruns": 1,
                           "wall_time": 2.0, "real_time_factor": 1.0}}
    log = read_run_log(make_run_log(tmp_path / "run.parquet", drop=("qp_fallback", "step_latency", "overrun"),
                                    metadata=meta))
    s = summarize_run(log)
    assert s["qp_fallback"] is None
    assert s["timing"]["source"] == "metadata" and s["timing"]["p99"] == 3e-4 and s["timing"]["overruns"] == 1
    assert s["timing"]["wall_time"] == 2.0
    bare = make_run_log(tmp_path / "bare.parquet", drop=("qp_fallback", "step_latency", "overrun"))
    log2 = read_run_log(bare)
    assert timing(log2.frame, {}) is None and summarize_run(log2)["timing"] is None


def test_summary_keys(tmp_path):
    s = summarize_run(read_run_log(make_run_log(tmp_path / "run.parquet", controller="cfc")))
    assert {"log", "controller", "robot", "metrics", "joints", "muscles", "qp_fallback", "timing"} <= set(s)
    assert s["controller"] == "cfc" and s["robot"] == "sphere5" and s["rows"] == 400
    assert s["duration"] == pytest.approx(399 * 0.005)


def test_batch_angles_and_rotation_vectors_match_explicit_formulas():
    """scipy-based batch figures against formulas written out here: 2 arccos|a.b| for unit quaternions and
    the log map 2 atan2(|eps|, eta) eps / |eps| on the eta >= 0 hemisphere; NaN rows stay NaN."""
    rng = np.random.default_rng(12)
    a = qa.normalize(rng.standard_normal((500, 4)))
    b = qa.normalize(rng.standard_normal((500, 4)))
    dots = np.abs(np.einsum("ij,ij->i", a, b))
    keep = dots < 0.99                                                         # arccos is well conditioned
    assert np.allclose(geodesic_angles(a, b)[keep], 2.0 * np.arccos(dots[keep]), atol=1e-12, rtol=0)
    h = np.where(a[:, :1] < 0, -a, a)
    n = np.linalg.norm(h[:, 1:], axis=1)
    want = h[:, 1:] * (2.0 * np.arctan2(n, h[:, 0]) / n)[:, None]
    assert np.allclose(rotation_vectors(a), want, atol=1e-12, rtol=0)
    a[3, 0] = np.nan
    assert np.isnan(geodesic_angles(a, b)[3]) and np.isnan(rotation_vectors(a)[3]).all()
    assert np.isfinite(geodesic_angles(a, b)[[2, 4]]).all()
