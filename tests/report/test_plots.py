"""msk.report.plots and msk.report.html: PNGs written and non-empty, the HTML page self-contained."""

from __future__ import annotations

import base64
import json
import re

import numpy as np
import pytest
from run_synth import make_run_log  # the synthetic run/1 logs of the metrics tests

from msk.report.artifacts import build_report
from msk.report.html import render_html, write_html
from msk.report.plots import envelope, log_scale_wanted, muscle_joints, plot_comparison, write_plots

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("report")
    runs = [make_run_log(d / "dsc.parquet", deltas=(0.05, 0.03), noise=0.01),
            make_run_log(d / "cfc.parquet", controller="cfc", deltas=(0.1, 0.08), noise=0.02, seed=1),
            make_run_log(d / "arm.parquet", robot="anthrob", deltas=(0.1, 0.08))]
    model = d / "model"
    model.mkdir()
    (model / "metadata.json").write_text(json.dumps({
        "schema": "muscle-model/1", "robot": "anthrob",
        "metrics": [{"name": "biceps", "model": "mlp", "n_train": 100, "n_val": 20, "rmse": 3e-4, "mae": 2e-4,
                     "r2": 0.99}]}))
    (model / "lengths.png").write_bytes(PNG_MAGIC + b"not really a png but bytes to embed")
    tune = d / "tune.json"
    step = {"rise_time": 0.01, "overshoot": 0.02, "settling_time": 0.03, "steady_state_error": 0.0,
            "peak_voltage": 12.0}
    tune.write_text(json.dumps({"period": 0.001, "muscles": [{"name": "m1", "step": step, "pd": step}]}))
    return d, runs, model, tune


@pytest.fixture(scope="module")
def written(inputs):
    d, runs, model, tune = inputs
    report = build_report([*runs, model, tune])
    out = d / "out"
    progress = []
    plots = write_plots(report, out, lambda done, n, what: progress.append((done, n)))
    page = write_html(out / "report.html", report, plots)
    return report, plots, page, progress


def test_plots_written_and_non_empty(written):
    report, plots, _, progress = written
    names = sorted(p.path.name for p in plots)
    assert "comparison.png" in names
    for kind in ("trajectory", "errors", "forces"):
        assert len([n for n in names if n.endswith(f"-{kind}.png")]) == len(report.runs)
    for p in plots:
        data = p.path.read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 10_000, p.path
        assert p.caption and p.title
    assert progress[-1][0] == progress[-1][1]  # progress reached the end


def test_captions_say_what_is_shown(written):
    _, plots, _, _ = written
    by = {p.path.name.rsplit("-", 1)[-1]: p for p in plots if p.path.name.startswith("run01")}
    assert "quaternion" in by["trajectory.png"].caption and "dashed" in by["trajectory.png"].caption
    assert "Eq. 5.23" in by["errors.png"].caption and "geodesic angle" in by["errors.png"].caption
    assert "active" in by["forces.png"].caption and "inactive" in by["forces.png"].caption
    arm = next(p for p in plots if p.path.name.startswith("run03") and p.path.name.endswith("trajectory.png"))
    assert "revolute" in arm.caption


def test_html_is_self_contained(written):
    report, plots, page, _ = written
    text = page.read_text(encoding="utf-8")
    assert "http://" not in text and "https://" not in text
    assert "<script" not in text and "<link" not in text and "@import" not in text
    srcs = re.findall(r'src="([^"]*)"', text)
    assert len(srcs) == len(plots) + 1  # and the model directory's own plot
    for s in srcs:
        assert s.startswith("data:image/png;base64,")
        assert base64.b64decode(s.split(",", 1)[1]).startswith(PNG_MAGIC)
    assert not re.findall(r'href="(?!#)', text)
    for p in plots:
        assert p.caption.split(":")[0] in text or p.title in text
    for name in ("Trajectory tracking per run", "Tracking per joint", "Low-level force tracking",
                 "Run health", "Fitted muscle model", "Force controllers", "biceps"):
        assert name in text


def test_html_marks_the_best_figures(written):
    report, plots, _, _ = written
    text = render_html(report, plots)
    assert 'class="num best"' in text


def test_run_without_muscles_or_extended_columns(tmp_path):
    r = make_run_log(tmp_path / "bare.parquet", drop=("qp_fallback", "step_latency", "overrun")
                     + tuple(f"{p}.m{i}" for p in ("force", "force_ref", "voltage") for i in range(1, 6)))
    report = build_report([r])
    plots = write_plots(report, tmp_path / "out")
    assert sorted(p.path.name.rsplit("-", 1)[-1] for p in plots) == ["comparison.png", "errors.png",
                                                                     "trajectory.png"]
    text = write_html(tmp_path / "out" / "page.html", report, plots).read_text()
    assert "Low-level force tracking" not in text and "Run health" in text


def test_envelope_keeps_the_extremes():
    t = np.arange(100_000, dtype=float)
    y = np.sin(t / 1000.0)
    y[54_321] = 7.0
    y[12_345] = -3.0
    tt, yy = envelope(t, y, max_points=2000)
    assert len(tt) <= 2100 and yy.max() == 7.0 and yy.min() == -3.0
    assert np.all(np.diff(tt) > 0)
    assert envelope(t[:10], y[:10])[0].shape == (10,)


def test_log_scale_when_one_run_is_more_than_ten_times_better(tmp_path):
    assert log_scale_wanted([0.01, 0.3]) and log_scale_wanted([0.3, np.nan, 0.02])
    assert not log_scale_wanted([0.05, 0.3]) and not log_scale_wanted([0.0, 1.0])
    assert not log_scale_wanted([0.5])
    far = build_report([make_run_log(tmp_path / "dsc.parquet", deltas=(0.01, 0.01)),
                        make_run_log(tmp_path / "cfc.parquet", controller="cfc", deltas=(0.6, 0.6))])
    plot = plot_comparison(far.ranked_runs(), tmp_path / "far.png")
    assert "Logarithmic axis" in plot.caption and "mean ‖dq‖" in plot.caption.split("Logarithmic")[1]
    near = build_report([make_run_log(tmp_path / "a.parquet", deltas=(0.05, 0.05)),
                         make_run_log(tmp_path / "b.parquet", controller="cfc", deltas=(0.1, 0.1))])
    assert "Logarithmic" not in plot_comparison(near.ranked_runs(), tmp_path / "near.png").caption


def test_forces_grouped_by_joint_and_runs_overlaid(written):
    report, plots, _, _ = written
    arm = next(r for r in report.runs if r.summary["robot"] == "anthrob")
    groups = muscle_joints(arm)
    assert list(groups) == ["shoulder", "elbow"]
    assert "biceps" in groups["shoulder"] and "biceps" in groups["elbow"]   # spans both: in both panels
    assert "triceps" in groups["elbow"] and "triceps" not in groups["shoulder"]
    forces = next(p for p in plots if p.path.name.startswith("run03") and p.path.name.endswith("forces.png"))
    assert "one panel per joint" in forces.caption
    overlay = [p for p in plots if p.path.name == "overlay.png"]
    assert len(overlay) == 1 and overlay[0].path.stat().st_size > 10_000
    assert "of every run over time" in overlay[0].caption


def test_tendon_events_are_marked_on_the_time_plots(tmp_path):
    from matplotlib.figure import Figure

    from msk.io.runlog import read_run_log
    from msk.report.artifacts import AnalysedRun
    from msk.report.metrics import summarize_run
    from msk.report.plots import _event_lines, plot_errors, plot_forces, plot_trajectory

    events = [{"kind": "rupture", "muscle": "m1", "t": 0.5, "t_detected": 0.515, "action": "degraded"},
              {"kind": "slip", "muscle": "m0", "t": None, "t_detected": 1.2, "action": "relearned"}]
    p = make_run_log(tmp_path / "ev.parquet", metadata={"msk.events": json.dumps(events)})
    log = read_run_log(p)
    summary = summarize_run(log)
    assert summary["events"] == events
    run = AnalysedRun(log, summary, "ev")
    for fn in (plot_trajectory, plot_errors, plot_forces):
        plot = fn(run, tmp_path / f"{fn.__name__}.png")
        assert "rupture of m1 detected at 0.515 s, injected at 0.500 s (degraded)" in plot.caption
        assert "slip of m0 detected at 1.200 s (relearned)" in plot.caption
    # the lines themselves: on every panel the detection times (dashed) and the one injection time (dotted)
    fig = Figure()
    axes = list(fig.subplots(2, 1)[:])
    _event_lines(axes, events)
    for ax in axes:
        xs = sorted((float(ln.get_xdata()[0]), ln.get_linestyle()) for ln in ax.get_lines())
        assert xs == [(0.5, ":"), (0.515, "--"), (1.2, "--")]
    labels = [t.get_text().strip() for t in axes[0].texts]
    assert labels == ["rupture m1 (degraded)", "slip m0 (relearned)"] and not axes[1].texts
    # a nominal run: no markers, nothing in the caption
    plain = make_run_log(tmp_path / "plain.parquet")
    lg = read_run_log(plain)
    assert "tendon events" not in plot_errors(AnalysedRun(lg, summarize_run(lg), "p"), tmp_path / "p.png").caption
