"""One self-contained ``report.html``: the tables, the plots as base64 PNG data URIs, inline CSS.

The page has no external asset (no script, stylesheet, font or image link), so it opens offline and can be
mailed or archived as one file.
"""

from __future__ import annotations

import base64
import html
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING

from msk.core.errors import DataFileError

if TYPE_CHECKING:
    from msk.report.artifacts import Report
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


def render_html(report: Report, plots: list[Plot]) -> str:
    """The whole page as a string: inputs, run tables, plots, fitted models (tables, settings, their own
    plots), force-controller designs."""
    from msk import __version__
    from msk.report.tables import model_table, run_tables, tuning_table

    created = datetime.now(UTC).isoformat(timespec="seconds")
    body = ["<h1>msk report</h1>",
            f'<p class="meta">Generated {_e(created)} by msk {_e(__version__)}: '
            f"{len(report.runs)} run(s), {len(report.models)} fitted model(s), "
            f"{len(report.tunings)} force-controller design(s).</p>"]
    body.append('<ul class="inputs">')
    for r in report.ranked_runs():
        s = r.summary
        body.append(f"<li>run {r.rank}: <strong>{_e(r.label)}</strong> — {_e(s['log'])} "
                    f"(controller {_e(s['controller'] or '?')}, robot {_e(s['robot'] or '?')}, "
                    f"target {_e(s['target'] or '?')}, {s['duration']:.2f} s, {s['rows']} periods, "
                    f"exit {_e(s.get('exit_reason') or 'not recorded')})</li>")
    for m in report.models:
        body.append(f"<li>fitted model: {_e(m.path)} (robot {_e(m.robot or '?')}, "
                    f"{len(m.metrics)} muscles)</li>")
    for t in report.tunings:
        body.append(f"<li>force-controller design: {_e(t.path)} ({len(t.muscles)} muscles)</li>")
    body.append("</ul>")

    if report.runs:
        body.append("<h2>Trajectory tracking</h2>")
        body += [table_html(spec) for spec in run_tables(report.ranked_runs())]
        if plots:
            body.append("<h2>Plots</h2>")
            body += [figure_html(p.path, p.caption, p.title) for p in plots]
    if report.models:
        body.append("<h2>Fitted muscle models</h2>")
        for m in report.models:
            body.append(f"<h3>{_e(m.path)}</h3>")
            body += [f'<p class="note">Note: {_e(n)}.</p>' for n in m.notes]
            body.append(table_html(model_table(m)))
            if m.settings:
                body.append("<table><thead><tr><th>setting</th><th>value</th></tr></thead><tbody>"
                            + "".join(f"<tr><td>{_e(k)}</td><td>{_e(v)}</td></tr>"
                                      for k, v in m.settings.items())
                            + "</tbody></table>")
            if m.summary:
                body.append(f"<pre>{_e(m.summary)}</pre>")
            for png in m.plots:
                caption = (f"{png.name} from the fitted-model directory {m.path.name}, as msk fit-jacobian "
                           "wrote it (its plots show fitted against measured muscle lengths along the "
                           "recording and Jacobian sweeps about each joint axis, as Fig. 4.7 and 4.8).")
                body.append(figure_html(png, caption, png.stem))
    if report.tunings:
        body.append("<h2>Force controllers</h2>")
        body += [table_html(tuning_table(t)) for t in report.tunings]
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>msk report</title><style>{_CSS}</style></head><body>\n"
            + "\n".join(body) + "\n</body></html>\n")


def write_html(path: Path, report: Report, plots: list[Plot]) -> Path:
    """Write the page to ``path``; returns it."""
    text = render_html(report, plots)
    try:
        Path(path).write_text(text, encoding="utf-8")
    except OSError as e:
        raise DataFileError(path, f"cannot write: {e.strerror or e}") from e
    return Path(path)
