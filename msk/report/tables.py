"""The report's tables, built once as neutral :class:`TableSpec` objects and rendered to rich or HTML.

* :func:`tracking_table` — Tables B.5, B.7, B.9: per run and repetition, mean and max of ||dv|| [rad/s],
  ||dq|| [rad] (Eq. 5.23) and the geodesic angle error [rad]; runs ranked, the best figure of each column
  (within a repetition, over the runs) marked;
* :func:`joints_table` — the same figures per joint;
* :func:`muscles_table` — force tracking of the low-level loop per muscle (RMSE of force vs force_ref);
* :func:`health_table` — QP fallbacks, step latency and period overruns;
* :func:`model_table` and :func:`tuning_table` — a fitted model's Table 4.2 metrics and a tune-force
  document's step-response figures.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from msk.report.artifacts import MODEL_FIGURES, STEP_FIGURES, step_figures

if TYPE_CHECKING:
    from rich.table import Table

    from msk.io.sweep import SweepTable
    from msk.report.artifacts import AnalysedRun, ForceTuning, ModelArtifact, Report

DASH = "–"
BEST_MARK = "*"


@dataclass
class TableSpec:
    """A table independent of its rendering: headers, cell texts, which cells are the best of their column."""

    title: str
    columns: list[str]
    rows: list[list[str]] = field(default_factory=list)
    numeric: list[bool] = field(default_factory=list)        # right-aligned columns
    best: set[tuple[int, int]] = field(default_factory=set)   # (row, column) of marked cells
    sections: set[int] = field(default_factory=set)           # rows that start a new group
    caption: str = ""


def fmt(x: Any, spec: str = ".4f") -> str:
    """A number for a table cell; ``None`` / non-finite as a dash."""
    if x is None or isinstance(x, bool):
        return DASH if x is None else ("yes" if x else "no")
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        return format(x, spec) if math.isfinite(x) else DASH
    return str(x)


def _mark_best(spec: TableSpec, values: list[list[float | None]], groups: list[Any],
               cols: Sequence[int]) -> None:
    """Mark, per column and per group (e.g. a repetition), the smallest value when two or more rows
    compete."""
    for c in cols:
        by_group: dict[Any, list[tuple[float, int]]] = {}
        for r, (g, row) in enumerate(zip(groups, values, strict=True)):
            v = row[c]
            if v is not None and math.isfinite(v):
                by_group.setdefault(g, []).append((v, r))
        for entries in by_group.values():
            if len(entries) >= 2:
                low = min(v for v, _ in entries)
                spec.best.update((r, c) for v, r in entries if v == low)


_ERR_HEADERS = [("dv", "mean\n‖dv‖\n[rad/s]"), ("dq", "mean\n‖dq‖\n[rad]"), ("angle", "mean\nangle\n[rad]")]
_ERR_KEYS = [("dv_mean", "dv"), ("dq_mean", "dq"), ("angle_mean", "angle"),
             ("dv_max", "dv"), ("dq_max", "dq"), ("angle_max", "angle")]


def _error_columns(with_angle: bool) -> tuple[list[str], list[str]]:
    keys = [k for k, q in _ERR_KEYS if with_angle or q != "angle"]
    heads = [h.replace("mean", "max") if k.endswith("_max") else h
             for k in keys for q, h in _ERR_HEADERS if k.startswith(q)]
    return keys, heads


def tracking_table(runs: list[AnalysedRun]) -> TableSpec:
    """Tables B.5/B.7/B.9 for the given runs (in the order given: pass them ranked)."""
    with_angle = any(m.get("angle_mean") is not None for r in runs for m in r.summary["metrics"])
    keys, heads = _error_columns(with_angle)
    robots = sorted({r.summary["robot"] for r in runs})
    lead = ["rank", "run"] + (["robot"] if len(robots) > 1 else []) + ["rep"]
    title = "Trajectory tracking per run and repetition" + (f" ({robots[0]})" if len(robots) == 1 else "")
    spec = TableSpec(title, lead + heads)
    n = len(lead)
    spec.numeric = [True] + [False] * (n - 2) + [True] + [True] * len(keys)
    values, groups = [], []
    for run in runs:
        spec.sections.add(len(spec.rows))
        if not run.summary["metrics"]:  # an empty log (a run interrupted before its first period)
            head = [str(run.rank), run.label] + ([run.summary["robot"]] if len(robots) > 1 else [])
            spec.rows.append(head + [DASH] * (1 + len(keys)))
            values.append([None] * (n + len(keys)))
            groups.append(None)
            continue
        for i, m in enumerate(run.summary["metrics"]):
            first = i == 0
            head = [str(run.rank) if first else "", run.label if first else ""]
            if len(robots) > 1:
                head.append(run.summary["robot"] if first else "")
            spec.rows.append(head + [str(m["rep"])] + [fmt(m[k]) for k in keys])
            values.append([None] * n + [m[k] for k in keys])
            groups.append((m["rep"], run.summary["robot"]))
    _mark_best(spec, values, groups, range(n, n + len(keys)))
    spec.caption = (
        "Runs ranked by the mean over repetitions of mean ‖dq‖ (1 = best); * marks the best figure of each "
        "column among the runs of one robot, per repetition. ‖dq‖: norm of the Eq. 5.23 error over "
        "all joints; "
        "‖dv‖: norm of v_ref - v over all joints"
        + ("; angle: geodesic angle 2 atan2(|ε|, |η|) between measured and reference quaternion "
           "(the largest of the spherical joints at each period)." if with_angle else
           "; no spherical joint, so no geodesic angle."))
    return spec


_KIND = {"spherical": "sph", "revolute": "rev"}


def joints_table(runs: list[AnalysedRun]) -> TableSpec:
    """The tracking figures per joint (revolute: ‖dq‖ is |q_ref - q|; spherical: with its own angle)."""
    with_angle = any(j.get("angle_mean") is not None for r in runs for j in r.summary["joints"])
    keys, heads = _error_columns(with_angle)
    spec = TableSpec("Tracking per joint", ["run", "rep", "joint", "kind"] + heads)
    spec.numeric = [False, True, False, False] + [True] * len(keys)
    values, groups = [], []
    for run in runs:
        spec.sections.add(len(spec.rows))
        last_rep = None
        for i, j in enumerate(run.summary["joints"]):
            spec.rows.append([run.label if i == 0 else "", str(j["rep"]) if j["rep"] != last_rep else "",
                              j["joint"], _KIND.get(j["kind"], j["kind"])] + [fmt(j[k]) for k in keys])
            last_rep = j["rep"]
            values.append([None] * 4 + [j[k] for k in keys])
            groups.append((j["rep"], j["joint"], run.summary["robot"]))
    _mark_best(spec, values, groups, range(4, 4 + len(keys)))
    spec.caption = ("Kind: sph a spherical joint, rev a revolute one. Per joint: ‖dq‖ and ‖dv‖ of the "
                    "joint's own components (|q_ref - q| for a revolute joint), the geodesic angle for a "
                    "spherical joint; * marks the best run per repetition and joint.")
    return spec


def muscles_table(runs: list[AnalysedRun]) -> TableSpec:
    """Force tracking of the low-level loop: per muscle RMSE, MAE and largest error of force vs force_ref."""
    spec = TableSpec("Low-level force tracking per muscle",
                     ["run", "muscle", "active", "RMSE\n[N]", "MAE\n[N]", "max |e|\n[N]", "peak ref\n[N]"])
    spec.numeric = [False, False, False, True, True, True, True]
    for run in runs:
        spec.sections.add(len(spec.rows))
        for i, m in enumerate(run.summary["muscles"]):
            spec.rows.append([run.label if i == 0 else "", m["muscle"], "yes" if m["active"] else "no",
                              fmt(m["rmse"], ".3f"), fmt(m["mae"], ".3f"), fmt(m["max_error"], ".3f"),
                              fmt(m["ref_max"], ".2f")])
    spec.caption = ("Measured force against the commanded force_ref of each muscle over the whole run. "
                    "Active: the reference rises more than max(1 N, 10 % of the largest rise) "
                    "above the run's "
                    "force floor (the force_min the force distribution keeps); inactive muscles "
                    "hold the floor.")
    return spec


def _ms(x: Any) -> str:
    return fmt(x * 1e3, ".3f") if isinstance(x, int | float) and x is not None else DASH


def health_table(runs: list[AnalysedRun]) -> TableSpec:
    """QP fallbacks, step latency and period overruns of each run."""
    spec = TableSpec("Run health: force distribution and timing",
                     ["run", "exit", "time\n[s]", "periods", "QP\nfallbacks", "step\np50 [ms]",
                      "step\np99 [ms]", "step\nmax [ms]", "over-\nruns"])
    spec.numeric = [False, False] + [True] * 7
    notes = []
    for run in runs:
        s = run.summary
        qp, tm = s.get("qp_fallback"), s.get("timing")
        qp_txt = DASH if qp is None else (f"{qp['count']} ({100 * qp['fraction']:.1f} %)"
                                          if qp.get("fraction") is not None else str(qp["count"]))
        spec.rows.append([run.label, s.get("exit_reason") or DASH, fmt(s["duration"], ".2f"), str(s["rows"]),
                          qp_txt, _ms(tm and tm.get("p50")), _ms(tm and tm.get("p99")),
                          _ms(tm and tm.get("max")),
                          fmt(tm.get("overruns")) if tm else DASH])
        if s.get("nonfinite_rows"):
            notes.append(f"{run.label}: {s['nonfinite_rows']} periods with non-finite errors, left out of "
                         "the "
                         "means and maxima")
    spec.caption = ("Time: the run's duration. QP fallbacks: periods where the force distribution "
                    "(Eq. 5.28) fell back to bounded least squares. Step p50/p99/max: latency of the "
                    "high-level control step (median, 99th percentile, largest); overruns: steps longer "
                    "than the period. A dash: the log does not record it." + ("".join(" " + n + "." for n in notes)))
    return spec


#: Extra per-muscle figures of a fitted model's metrics: header and how the cell is written.
_MODEL_EXTRA: dict[str, tuple[str, str]] = {"train_rmse": ("train\nRMSE [mm]", "mm")}
#: Per-muscle figures the model table leaves out: MSE is RMSE², the degree is in the model column.
_MODEL_SKIP = ("mse", "degree")


def _model_cell(x: Any, how: str) -> str:
    from msk.fit.artifact import mm, mm2

    v = _num(x)
    if how == "mm":
        return mm(v)
    if how == "mm2":
        return mm2(v)
    if how == "int":
        return DASH if v is None or not math.isfinite(v) else str(int(round(v)))
    return fmt(v, ".4g")


def model_table(model: ModelArtifact) -> TableSpec:
    """A fitted model's per-muscle validation metrics (Table 4.2) in millimetres, with their average."""
    extra: list[str] = []
    for m in model.metrics:
        extra += [k for k, v in m.items() if k not in ("name", *MODEL_FIGURES, *_MODEL_SKIP) and k not in extra
                  and isinstance(v, int | float) and not isinstance(v, bool)]
    extra.sort(key=lambda k: (k not in _MODEL_EXTRA, list(_MODEL_EXTRA).index(k) if k in _MODEL_EXTRA else 0))
    how = {k: _MODEL_EXTRA.get(k, (k.replace("_", " "), "num")) for k in extra}
    heads = ["muscle", "model", "train/val", "RMSE\n[mm]", "MAE\n[mm]", "R²"] + [how[k][0] for k in extra]
    robot = f" ({model.robot})" if model.robot else ""
    spec = TableSpec(f"Validation errors (Table 4.2) of the muscle model {model.path}{robot}", heads)
    spec.numeric = [False, False, True, True, True, True] + [True] * len(extra)
    for m in model.metrics:
        kind = str(m.get("model", DASH))
        detail = m.get("detail")
        kind = ("poly" if kind == "polynomial" else kind) + (f" {detail}".replace(" + ", "+") if detail else "")
        spec.rows.append([str(m.get("name", "?")), kind, f"{fmt(m.get('n_train'))}/{fmt(m.get('n_val'))}",
                          _model_cell(m.get("rmse"), "mm"), _model_cell(m.get("mae"), "mm"),
                          fmt(_num(m.get("r2")), ".5f")] + [_model_cell(m.get(k), how[k][1]) for k in extra])
    if model.metrics:
        spec.sections.add(len(spec.rows))
        spec.rows.append(["average", "", "", _model_cell(_avg(model.metrics, "rmse"), "mm"),
                          _model_cell(_avg(model.metrics, "mae"), "mm"),
                          fmt(_avg(model.metrics, "r2"), ".5f")]
                         + [_model_cell(_avg(model.metrics, k), how[k][1]) if how[k][1] != "int" else ""
                            for k in extra])
    spec.caption = ("Validation errors of each muscle-length model as Table 4.2: samples used for training "
                    "and validation, RMSE and mean absolute error of the length [mm], R²."
                    + (" Train RMSE: the error on the training samples (much below the validation RMSE "
                       "means over-fitting)." if "train_rmse" in extra else "")
                    + "".join(f" Note: {n}." for n in model.notes))
    return spec


def _num(x: Any) -> float | None:
    return float(x) if isinstance(x, int | float) and not isinstance(x, bool) else None


def _avg(rows: list[dict[str, Any]], key: str) -> float | None:
    vals = [v for v in (_num(r.get(key)) for r in rows) if v is not None and math.isfinite(v)]
    return sum(vals) / len(vals) if vals else None


_STEP_HEADS = {"rise_time": "rise\n[s]", "overshoot": "over-\nshoot [%]", "settling_time": "settling\n[s]",
               "steady_state_error": "error\n[N]", "peak_voltage": "peak\n[V]"}
#: Fixed decimals of the step figures (rise and settling time [s], overshoot [%], error [N], voltage [V]).
_STEP_FORMAT = {"rise_time": ".3f", "overshoot": ".1f", "settling_time": ".3f", "steady_state_error": ".3f",
                "peak_voltage": ".2f"}


def tuning_table(tuning: ForceTuning) -> TableSpec:
    """Step-response figures of a tune-force document: the state-space design and the PD baseline."""
    period = f", ECU period {tuning.period * 1e3:g} ms" if tuning.period else ""
    spec = TableSpec(f"Force controllers {tuning.path.name}{period}",
                     ["muscle", "design", "step"] + [_STEP_HEADS[k] for k in STEP_FIGURES])
    spec.numeric = [False, False, False] + [True] * len(STEP_FIGURES)
    values, groups = [], []
    for m in tuning.muscles:
        spec.sections.add(len(spec.rows))
        first = True
        sets = {design: dict(step_figures(m.get(key)))
                for design, key in (("state space", "step"), ("PD", "pd"))}
        labels = list(dict.fromkeys(label for figs in sets.values() for label in figs))
        for label in labels:  # one step after the other, the state-space design above its PD baseline
            for design, figs_by_label in sets.items():
                figs = figs_by_label.get(label)
                if figs is None:
                    continue
                spec.rows.append([str(m.get("name", "?")) if first else "", design, label or DASH]
                                 + [fmt(_num(figs.get(k)), _STEP_FORMAT[k]) for k in STEP_FIGURES])
                values.append([None] * 3 + [_abs(figs.get(k)) for k in STEP_FIGURES])
                groups.append((m.get("name"), label))
                first = False
    _mark_best(spec, values, groups, [3, 5])  # rise and settling time: faster is better
    spec.caption = ("Step responses of each muscle's force loop on the non-linear muscle (msk tune-force): "
                    "rise "
                    "time 10-90 %, overshoot, settling time into a 2 % band, steady-state error f_ref - f at "
                    "the end of the window, peak applied voltage; the state-space design against the PD "
                    "baseline, * marks the faster.")
    return spec


def _abs(x: Any) -> float | None:
    v = _num(x)
    return None if v is None else abs(v)


def run_tables(runs: list[AnalysedRun]) -> list[TableSpec]:
    """The tables of runs (pass them ranked): tracking, per joint (if a run has several joints), muscles,
    health."""
    if not runs:
        return []
    tables = [tracking_table(runs)]
    if any(len({j["joint"] for j in r.summary["joints"]}) > 1 for r in runs):
        tables.append(joints_table(runs))
    if any(r.summary["muscles"] for r in runs):
        tables.append(muscles_table(runs))
    tables.append(health_table(runs))
    return tables


def report_tables(report: Report) -> list[TableSpec]:
    """Every table of a report, in display order."""
    tables = run_tables(report.ranked_runs())
    tables += [model_table(m) for m in report.models]
    tables += [tuning_table(t) for t in report.tunings]
    tables += [sweep_table(s) for s in report.sweeps]
    return tables


def sweep_table(table: SweepTable) -> TableSpec:
    """The robustness table of a sweep (msk sweep): per controller, and per gain point when the sweep has
    ``--set`` values, the runs, failures and median / p90 / worst of the runs' mean ||dq|| [rad]."""
    from msk.report.sweep import MERIT, robustness

    by_gain = len(set(table.frame["gain"])) > 1
    sets = table.set_columns if by_gain else []
    spec = TableSpec(f"Robustness over {table.frame['draw'].nunique()} draws ({table.metadata.get('msk.robot')}): "
                     "mean ||dq|| per run [rad]",
                     ["controller"] + [s.removeprefix("set.") for s in sets]
                     + ["runs", "failed", "failure\nrate", "median", "p90", "worst"])
    spec.numeric = [False] + [True] * (len(sets) + 6)
    for e in robustness(table, by_gain=by_gain):
        s = e[MERIT]
        spec.rows.append([e["controller"]] + [fmt(e["set"][k], ".4g") if isinstance(e["set"][k], float)
                                              else str(e["set"][k]) for k in sets]
                         + [str(e["runs"]), str(e["failed"]), fmt(e["failure_rate"], ".2f"),
                            fmt(s["median"], ".5f"), fmt(s["p90"], ".5f"), fmt(s["max"], ".5f")])
    return spec


def to_rich(spec: TableSpec) -> Table:
    """A rich Table: best cells bold green with a trailing ``*`` (so pipes keep the mark), groups
    separated."""
    from rich import box
    from rich.markup import escape
    from rich.table import Table

    table = Table(title=escape(spec.title), caption=escape(spec.caption) if spec.caption else None,
                  caption_justify="left", title_justify="left", box=box.SIMPLE_HEAD, collapse_padding=True,
                  title_style="bold", show_edge=False, pad_edge=False)
    marked_cols = {c for _, c in spec.best}
    for c, head in enumerate(spec.columns):
        table.add_column(escape(head), justify="right" if spec.numeric[c] else "left",
                         no_wrap=spec.numeric[c], overflow="ellipsis" if spec.numeric[c] else "fold")
    for r, row in enumerate(spec.rows):
        cells = []
        for c, text in enumerate(row):
            t = escape(text)
            if (r, c) in spec.best:
                t = f"[bold green]{t}{BEST_MARK}[/bold green]"
            elif c in marked_cols:
                t = f"{t} "
            cells.append(t)
        table.add_row(*cells, end_section=(r + 1) in spec.sections)
    return table
