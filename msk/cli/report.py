"""``msk report RUN... [--json] [-o DIR]``: tracking tables, plots and an HTML page of runs."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from msk.cli.common import out, print_json, progress_bar, show_progress

_INPUTS = typer.Argument(
    ..., metavar="RUN", show_default=False,
    help="Run logs (run/1 Parquet from msk run), and optionally fitted-model directories (msk fit-jacobian "
         "-o DIR), gains files (msk tune-force -o gains.toml; their steps are simulated and plotted) and "
         "tune-force JSON documents (msk tune-force --json); each is recognised by its content.")

_JSON = typer.Option(False, "--json", help="Print the figures as one JSON document on stdout (nothing else).")
_OUT = typer.Option(None, "-o", "--output", metavar="DIR",
                    help="Write PNG plots, a self-contained report.html and report.json into DIR.")
_VIEWS = typer.Option(True, "--views/--no-views",
                      help="With -o: also write each run's 3-D page (msk view) into DIR, linked from "
                           "report.html.")


def command(
    inputs: list[Path] = _INPUTS,
    json_out: bool = _JSON,
    out_dir: Path | None = _OUT,
    views: bool = _VIEWS,
) -> None:
    """Compare runs: tracking-error tables (Tables B.5-B.9), plots and an HTML page.

    Per run and repetition: mean and max of ||dv|| (rad/s), ||dq|| (Eq. 5.23, rad), geodesic angle (rad).

    Runs ranked, the best figure of each column marked; per joint, per muscle; QP fallbacks, latency.

    Fitted-model directories, gains files and tune-force JSON documents are documented in the same tables
    and page.

    \b
    Examples:

      msk report dsc.parquet cfc.parquet

      msk report dsc.parquet --json

      msk report runs/*.parquet model/ gains.toml -o report/
    """
    from msk.report.artifacts import build_report
    from msk.report.tables import report_tables, to_rich

    if out_dir is not None:  # the plots and pages must not land on (or in) an input run log or model
        from msk.io.outputs import check_outputs

        check_outputs([("-o", out_dir)], [("input", p) for p in inputs])
    report = build_report(list(inputs))
    if json_out:
        print_json(report.to_json())
    else:
        console = out if out.is_terminal else _wide_console()
        for spec in report_tables(report):
            console.print(to_rich(spec))
            console.print()
    if out_dir is not None:
        _write_outputs(report, out_dir, json_out, views)


def _wide_console():  # type: ignore[no-untyped-def]
    """In a pipe rich assumes 80 columns and would squeeze the tables; allow their natural width."""
    from rich.console import Console

    return Console(highlight=False, width=max(out.width, 160))


def _write_outputs(report, out_dir: Path, json_mode: bool, views: bool) -> None:  # type: ignore[no-untyped-def]
    from msk.core.errors import DataFileError
    from msk.core.jsonsafe import json_safe
    from msk.report.html import write_html
    from msk.report.plots import write_plots

    with progress_bar(show_progress(json_mode), "plotting", total=1.0) as bar:
        def step(done: int, n: int, what: str) -> None:
            bar.update(completed=0.95 * done / max(n, 1), description=f"plotting {what}")

        plots = write_plots(report, out_dir, step)
        pages: dict[str, str] = {}
        if views and report.runs:
            from msk.app.view import write_run_views

            bar.update(completed=0.9, description="writing the 3-D views")
            pages = write_run_views(report.ranked_runs(), out_dir)
        bar.update(completed=0.95, description="writing report.html")
        page = write_html(out_dir / "report.html", report, plots, pages)
        try:
            (out_dir / "report.json").write_text(json.dumps(json_safe(report.to_json()), indent=2) + "\n")
        except OSError as e:
            raise DataFileError(out_dir / "report.json", f"cannot write: {e.strerror or e}") from e
        bar.update(completed=1.0, description="report written")
    if not json_mode:
        n_views = sum(1 for v in pages.values() if v)
        also = f", {n_views} 3-D view(s)" if n_views else ""
        out.print(f"wrote {len(plots)} plots{also}, {page} and {out_dir / 'report.json'}")
