"""One self-contained ``report.html``: the tables, the plots as base64 PNG data URIs, inline CSS.

The page has no external asset (no script, stylesheet, font or image link), so it opens offline and can be
mailed or archived as one file.
"""

from __future__ import annotations

import base64
import html
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from msk.core.errors import DataFileError

if TYPE_CHECKING:
    from msk.report.artifacts import ModelArtifact, Report
    from msk.report.plots import Plot
    from msk.report.tables import TableSpec

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 2em auto;
       max-width: 72em; padding: 0 1.5em; color: #1d2329; line-height: 1.45; }
h1 { font-size: 1.7em; margin-bottom: 0.2em; } h2 { border-bottom: 1px solid #d0d7de; padding-bottom: 0.2em;
margin-top: 2em; } h3 { margin-bottom: 0.3em; }
.meta { color: #57606a; font-size: 0.92em; }
table { border-collapse: collapse; margin: 0.6em 0 0.3em; font-size: 0.9em; }
th, td { padding: 0.25em 0.7em; border-bottom: 1px solid #e4e8ec; }
th { background: #f3f5f7; text-align: center; vertical-align: bottom; white-space: pre-line; }
td.num { text-align: right; font-variant-numeric: tabular-nums; font-family: ui-monospace, Menlo, monospace; }
tr.section td { border-top: 2px solid #b8c0c8; }
td.best { font-weight: 700; background: #dff5e3; color: #116329; }
caption { caption-side: bottom; text-align: left; color: #57606a; font-size: 0.88em; padding-top: 0.4em;
          max-width: 60em; }
.tabletitle { font-weight: 600; margin-top: 1.4em; }
figure { margin: 1.4em 0; } figure img { max-width: 100%; border: 1px solid #e4e8ec; }
figcaption { color: #3d444d; font-size: 0.9em; max-width: 60em; }
pre { background: #f6f8fa; padding: 0.8em; overflow-x: auto; font-size: 0.85em; }
ul.inputs { font-size: 0.92em; } .note { color: #9a6700; }
.verdict { font-size: 1.08em; background: #eef6ff; border-left: 4px solid #0969da; padding: 0.5em 0.8em; }
nav.toc { background: #f6f8fa; padding: 0.5em 1em; font-size: 0.9em; display: inline-block; }
nav.toc ul { margin: 0.2em 0; padding-left: 1.3em; } ul.warnings { color: #9a6700; }
"""


def _e(text: object) -> str:
    return html.escape(str(text), quote=True)


def table_html(spec: TableSpec) -> str:
    """One table as HTML; best cells get the class ``best`` (bold, green) and a ``*``."""
    parts = [f'<div class="tabletitle">{_e(spec.title)}</div>', "<table>"]
    if spec.caption:
        parts.append(f"<caption>{_e(spec.caption)}</caption>")
    parts.append("<thead><tr>" + "".join(f"<th>{_e(h)}</th>" for h in spec.columns) + "</tr></thead><tbody>")
    for r, row in enumerate(spec.rows):
        cls = ' class="section"' if r in spec.sections and r > 0 else ""
        cells = []
        for c, text in enumerate(row):
            classes = (["num"] if spec.numeric[c] else []) + (["best"] if (r, c) in spec.best else [])
            attr = f' class="{" ".join(classes)}"' if classes else ""
            mark = " *" if (r, c) in spec.best else ""
            cells.append(f"<td{attr}>{_e(text)}{mark}</td>")
        parts.append(f"<tr{cls}>" + "".join(cells) + "</tr>")
    parts.append("</tbody></table>")
    return "\n".join(parts)


def image_data_uri(path: Path) -> str:
    """A PNG file as a ``data:image/png;base64,...`` URI."""
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise DataFileError(path, f"cannot read the image: {e.strerror or e}") from e
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def figure_html(path: Path, caption: str, title: str = "") -> str:
    alt = title or Path(path).stem
    head = f"<strong>{_e(title)}.</strong> " if title else ""
    return (f'<figure><img alt="{_e(alt)}" src="{image_data_uri(path)}">'
            f"<figcaption>{head}{_e(caption)}</figcaption></figure>")


def _mean_dq(summary: dict[str, Any]) -> float | None:
    vals = [m["dq_mean"] for m in summary.get("metrics", []) if m.get("dq_mean") is not None]
    return sum(vals) / len(vals) if vals else None


def _faults(report: Report) -> list[str]:
    """One phrase per run that did not complete or recorded a fault, per poor fitted model."""
    out = []
    for r in report.ranked_runs():
        reason = r.summary.get("exit_reason")
        fault = r.log.meta_json("msk.fault", None)
        if isinstance(fault, dict):
            fault = fault.get("message") or ", ".join(f"{k} {v}" for k, v in fault.items())
        if fault or (reason and reason != "completed"):
            out.append(f"run {r.label} ended {reason or 'without an exit reason'}"
                       + (f" ({fault})" if fault else ""))
    for m in report.models:
        poor = m.meta.get("poor") or []
        if poor:
            out.append(f"model {m.path.name}/ fits poorly for {', '.join(map(str, poor))}")
    return out


def verdict(report: Report) -> str:
    """The one-line verdict at the top of the page: the best run and its mean error, how far the others
    are behind, and any fault (an unfinished run, a recorded fault, a poor fit)."""
    from msk.fit.artifact import mm

    parts = []
    ranked = [r for r in report.ranked_runs() if _mean_dq(r.summary) is not None]
    if ranked:
        best = ranked[0]
        e0 = _mean_dq(best.summary) or 0.0
        text = f"Best controller: {best.label}, mean ‖dq‖ {e0:.4f} rad"
        others = []
        for r in ranked[1:]:
            e = _mean_dq(r.summary) or 0.0
            others.append(f"{r.label} {e:.4f} rad" + (f", {e / e0:.1f}× larger" if e0 > 0 else ""))
        parts.append(text + "".join(f"; {o}" for o in others))
    for m in report.models:
        rmse = [float(x["rmse"]) for x in m.metrics if isinstance(x.get("rmse"), int | float)]
        if rmse:
            parts.append(f"Fitted model {m.path}: mean validation RMSE {mm(sum(rmse) / len(rmse))} mm over "
                         f"{len(rmse)} muscles")
    faults = _faults(report)
    parts.append("Faults: " + "; ".join(faults) if faults else "No fault")
    return ". ".join(parts) + "."


def _model_html(m: ModelArtifact) -> list[str]:
    """A fitted model as its summary: the Table 4.2 metrics in mm, what it was fitted from, tendon
    controllability, warnings and its plots."""
    from msk.report.tables import model_table

    body = [f'<h3 id="{_anchor("model-" + str(m.path))}">{_e(m.path)}</h3>']
    body += [f'<p class="note">Note: {_e(n)}.</p>' for n in m.notes]
    body.append(table_html(model_table(m)))
    meta = m.meta
    sessions = [s for s in meta.get("sessions") or [] if isinstance(s, dict)]
    st = meta.get("settings") if isinstance(meta.get("settings"), dict) else {}
    if sessions or st:
        what = (f"Fitted from {len(sessions)} session(s) (" + ", ".join(
            f"{_e(Path(str(s.get('path', '?'))).name)}: {s.get('rows', '?')} samples at {s.get('setpoint', '?')} N"
            for s in sessions) + ")") if sessions else "Fitted"
        if st:
            what += (f"; force band ±{_e(st.get('force_band', '?'))} N, validation share "
                     f"{_e(st.get('val_fraction', '?'))} in blocks of {_e(st.get('block', '?'))} s, spring "
                     f"{_e(st.get('spring', '?'))}, MLPs per {_e(st.get('grouping', '?'))}, seed "
                     f"{_e(st.get('seed', '?'))}")
        body.append(f"<p>{what}.</p>")
    c = meta.get("controllability")
    if isinstance(c, dict) and c.get("n_poses"):
        share = float(c.get("share_uncontrollable", 0.0))
        body.append(f"<p>Tendon controllability (Section 4.4): {100 * (1 - share):.1f} % of {c['n_poses']} "
                    f"covered poses controllable (rank deficient "
                    f"{100 * float(c.get('share_rank_deficient', 0.0)):.1f} %, no positive null-space force "
                    f"{100 * float(c.get('share_no_positive_nullspace', 0.0)):.1f} %).</p>")
    warnings = [w for w in meta.get("warnings") or [] if isinstance(w, str)]
    if warnings:
        body.append('<ul class="warnings">' + "".join(f"<li>{_e(w)}</li>" for w in warnings) + "</ul>")
    for png in m.plots:
        caption = (f"{png.name} from the fitted-model directory {m.path.name}, as msk fit-jacobian "
                   "wrote it (lengths: fitted against measured muscle lengths along the recording; "
                   "jacobian_JOINT: the Jacobian over sweeps about each joint axis, as Fig. 4.7 and 4.8).")
        body.append(figure_html(png, caption, png.stem))
    return body


def _anchor(text: str) -> str:
    import re

    return re.sub(r"[^A-Za-z0-9_-]+", "-", text).strip("-").lower() or "x"


def render_html(report: Report, plots: list[Plot], views: dict[str, str] | None = None) -> str:
    """The whole page as a string: a one-line verdict, a table of contents, the inputs, run tables, plots
    (all runs on the same axes first), fitted models (their summaries and plots), force-controller designs
    (tables and simulated steps).  ``views``: per run label the file name of its 3-D page (msk view), next to
    report.html, or "" where there is none."""
    from msk import __version__
    from msk.report.tables import run_tables, tuning_table

    created = datetime.now(UTC).isoformat(timespec="seconds")
    run_plots = [p for p in plots if p.section not in ("force", "sweep")]
    sweep_plots = [p for p in plots if p.section == "sweep"]
    force_plots = [p for p in plots if p.section == "force"]
    toc: list[tuple[int, str, str]] = [(0, "inputs", "Inputs")]
    body: list[str] = []

    body.append('<h2 id="inputs">Inputs</h2>')
    body.append('<ul class="inputs">')
    for r in report.ranked_runs():
        s = r.summary
        body.append(f"<li>run {r.rank}: <strong>{_e(r.label)}</strong> — {_e(s['log'])} "
                    f"(controller {_e(s['controller'] or '?')}, robot {_e(s['robot'] or '?')}, "
                    f"target {_e(s['target'] or '?')}, {s['duration']:.2f} s, {s['rows']} periods, "
                    f"exit {_e(s.get('exit_reason') or 'not recorded')})"
                    + _view_link(views, r.label) + "</li>")
    for m in report.models:
        body.append(f"<li>fitted model: {_e(m.path)} (robot {_e(m.robot or '?')}, "
                    f"{len(m.metrics)} muscles)</li>")
    for t in report.tunings:
        body.append(f"<li>force-controller design: {_e(t.path)} ({len(t.muscles)} muscles)</li>")
    for sw in report.sweeps:
        body.append(f"<li>sweep: {_e(sw.path)} ({len(sw.frame)} runs)</li>")
    body.append("</ul>")

    if report.runs:
        toc.append((0, "tracking", "Trajectory tracking"))
        body.append('<h2 id="tracking">Trajectory tracking</h2>')
        for spec in run_tables(report.ranked_runs()):
            a = _anchor("table-" + spec.title)
            toc.append((1, a, spec.title))
            body.append(f'<div id="{a}"></div>' + table_html(spec))
        if run_plots:
            toc.append((0, "plots", "Plots"))
            body.append('<h2 id="plots">Plots</h2>')
            for i, p in enumerate(run_plots):
                a = f"plot-{i + 1}-{_anchor(p.title)}"
                toc.append((1, a, p.title))
                body.append(f'<div id="{a}"></div>' + figure_html(p.path, p.caption, p.title))
    if report.sweeps:  # msk sweep: robustness tables and plots
        from msk.report.tables import sweep_table

        toc.append((0, "sweeps", "Robustness sweeps"))
        body.append('<h2 id="sweeps">Robustness sweeps</h2>')
        body += [table_html(sweep_table(sw)) for sw in report.sweeps]
        body += [figure_html(p.path, p.caption, p.title) for p in sweep_plots]
    if report.models:
        toc.append((0, "models", "Fitted muscle models"))
        body.append('<h2 id="models">Fitted muscle models</h2>')
        for m in report.models:
            toc.append((1, _anchor("model-" + str(m.path)), str(m.path)))
            body += _model_html(m)
    if report.tunings:
        toc.append((0, "force", "Force controllers"))
        body.append('<h2 id="force">Force controllers</h2>')
        body += [table_html(tuning_table(t)) for t in report.tunings]
        for i, p in enumerate(force_plots):
            a = f"force-plot-{i + 1}"
            toc.append((1, a, p.title))
            body.append(f'<div id="{a}"></div>' + figure_html(p.path, p.caption, p.title))

    head = ["<h1>msk report</h1>",
            f'<p class="verdict" id="verdict">{_e(verdict(report))}</p>',
            f'<p class="meta">Generated {_e(created)} by msk {_e(__version__)}: '
            f"{len(report.runs)} run(s), {len(report.models)} fitted model(s), "
            f"{len(report.tunings)} force-controller design(s).</p>",
            '<nav class="toc" id="toc"><strong>Contents</strong><ul>'
            + _toc_html(toc) + "</ul></nav>"]
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>msk report</title><style>{_CSS}</style></head><body>\n"
            + "\n".join(head + body) + "\n</body></html>\n")


def _view_link(views: dict[str, str] | None, label: str) -> str:
    if views is None or label not in views:
        return ""
    if not views[label]:
        return " — no 3-D view (msk does not ship this run's robot: msk view RUN --robot ROBOT.toml)"
    return f' — <a href="{_e(views[label])}">3-D view</a>'


def _toc_html(toc: list[tuple[int, str, str]]) -> str:
    parts: list[str] = []
    open_sub = False
    for level, anchor, title in toc:
        if level == 0:
            if open_sub:
                parts.append("</ul></li>")
                open_sub = False
            elif parts:
                parts.append("</li>")
            parts.append(f'<li><a href="#{_e(anchor)}">{_e(title)}</a>')
        else:
            if not open_sub:
                parts.append("<ul>")
                open_sub = True
            parts.append(f'<li><a href="#{_e(anchor)}">{_e(title)}</a></li>')
    if open_sub:
        parts.append("</ul>")
    if parts:
        parts.append("</li>")
    return "".join(parts)


def write_html(path: Path, report: Report, plots: list[Plot], views: dict[str, str] | None = None) -> Path:
    """Write the page to ``path``; returns it."""
    text = render_html(report, plots, views)
    try:
        Path(path).write_text(text, encoding="utf-8")
    except OSError as e:
        raise DataFileError(path, f"cannot write: {e.strerror or e}") from e
    return Path(path)
