"""The ``msk`` command line (typer).  Thin: each command parses, calls the library, prints.

Library code raises :class:`msk.core.errors.MskError`; :func:`main` turns it into one line on stderr and its
exit code (2 bad input, 1 job failed).  ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import sys

import click
import typer

from msk.cli import collect as _collect
from msk.cli import deploy as _deploy
from msk.cli import fit_jacobian as _fit
from msk.cli import recover as _recover
from msk.cli import report as _report
from msk.cli import robot as _robot
from msk.cli import run as _run
from msk.cli import sweep as _sweep
from msk.cli import tune_force as _tune
from msk.cli import view as _view

_HELP = """msk: a toolchain for musculoskeletal robots, from identification to deployment.

Pipeline: tune-force -> collect -> fit-jacobian -> run -> report.
Quick start:  msk run --controller dsc   (the Anthrob on the built-in simulator)
"""

#: What a bare ``msk`` prints: the pipeline in order, one line per command, and the quick start.
OVERVIEW = """msk {version}: a toolchain for musculoskeletal robots, from identification to deployment.

The pipeline, in order (each output feeds the next):

  1. msk tune-force    design each muscle's force controller (pole placement)   -> gains.toml
  2. msk collect       record a force-controlled sampling session               -> session.parquet
  3. msk fit-jacobian  learn muscle lengths l(q) and the muscle Jacobian L(q)   -> model directory
  4. msk run           run a controller (cfc, dsc, dsc-adaptive, ...)           -> run.parquet
  5. msk report        compare runs: tracking tables, plots, report.html

  msk sweep           robustness sweep of controllers over random plants (Dask) -> sweep.parquet
  msk robot show|check ROBOT   print and validate a robot description (robot.toml)
  msk view TARGET -o F.html    a robot, a session or a run in 3-D: one offline HTML page
  msk recover FILE             a session or run log after a crash (kill -9, power cut)
  msk deploy bus-load          CAN bus load of a controller's traffic (--target can runs on a CAN bus)

Quick start (the Anthrob on the built-in simulator, shipped model and gains):

  msk run --controller dsc

The whole pipeline:

  msk tune-force --robot anthrob -o gains.toml
  msk collect --robot anthrob --duration 1200 --seed 1 -o session.parquet
  msk fit-jacobian session.parquet --robot anthrob -o model/
  msk run --controller dsc --jacobian model/ --gains gains.toml -o dsc.parquet
  msk report dsc.parquet -o report/

Every command has --help with an example; msk --version prints the version.
Docs: README.md, docs/pipeline.md, docs/robot-description.md, docs/controllers.md, docs/can.md.
"""


def version() -> str:
    """``msk.__version__``: the one place the version is written (the package metadata is built from it)."""
    from msk import __version__

    return __version__


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"msk {version()}")
        raise typer.Exit(0)


#: What --help shows for an option's value, by the type typer displays (``<float>`` -> ``FLOAT``).
_METAVARS = {"str": "TEXT", "float": "FLOAT", "int": "INTEGER", "path": "PATH", "file": "PATH",
             "directory": "DIR"}


def _metavars(command: click.Command) -> None:
    """Plain metavars on every option of ``command`` and its subcommands: ``TEXT``, ``FLOAT``, ``PATH``, and
    ``TEXT...`` for a repeatable option, instead of typer's raw type names (``<list[str]>``)."""
    ctx = click.Context(command)
    for param in command.params:
        # typer's options are not click.Option instances (typer carries its own click): duck-typed
        if getattr(param, "param_type_name", "") == "argument":  # the name says it: SESSIONS, ROBOT
            param.metavar = param.metavar or param.name.upper()
            param.display_type_rich = lambda ctx: None
            continue
        if param.metavar is not None:
            continue
        if getattr(param, "param_type_name", "") != "option" or param.is_flag:
            continue
        shown = param.display_type(ctx) if hasattr(param, "display_type") else param.type.name
        kind = shown.strip("<>").removeprefix("list[").removesuffix("]")
        if "|" in kind:  # a choice: typer shows the choices themselves
            continue
        name = _METAVARS.get(kind.lower(), kind.upper())
        param.metavar = f"{name}..." if param.multiple else name
    for sub in getattr(command, "commands", {}).values():
        _metavars(sub)


class _App(typer.Typer):
    def __call__(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        def invoke():  # type: ignore[no-untyped-def]
            command = typer.main.get_command(self)
            _metavars(command)
            return command(*args, **kwargs)

        return main(invoke)


app = _App(help=_HELP, add_completion=False, pretty_exceptions_enable=False, rich_markup_mode=None,
           context_settings={"help_option_names": ["-h", "--help"]})


@app.callback(invoke_without_command=True)
def _root(ctx: typer.Context,
          debug: bool = typer.Option(False, "--debug", help="Show the full traceback of an error."),
          show_version: bool = typer.Option(False, "--version", callback=_print_version, is_eager=True,
                                            help="Print the version of msk and exit.")) -> None:
    """msk: identification, control and deployment of musculoskeletal robots."""
    if ctx.invoked_subcommand is None:  # a bare `msk`: the pipeline overview, exit 0
        typer.echo(OVERVIEW.format(version=version()), nl=False)
        raise typer.Exit(0)


app.add_typer(_robot.app, name="robot")
app.command("tune-force")(_tune.command)
app.command("collect")(_collect.command)
app.command("fit-jacobian")(_fit.command)
app.command("run")(_run.command)
app.command("sweep")(_sweep.command)
app.command("report")(_report.command)
app.command("recover")(_recover.command)
app.command("view")(_view.command)
app.add_typer(_deploy.app, name="deploy")


def main(invoke) -> int:  # type: ignore[no-untyped-def]
    """Run the CLI, mapping msk errors to one message and an exit code."""
    from msk.core.errors import MskError
    from msk.core.interrupt import TerminateAsInterrupt

    debug = "--debug" in sys.argv[1:]
    if debug:  # accept --debug anywhere on the line: move it in front of the subcommand
        sys.argv[1:] = ["--debug"] + [a for a in sys.argv[1:] if a != "--debug"]
    try:
        with TerminateAsInterrupt():  # SIGTERM as Ctrl-C: the loops stop cleanly, exit 143
            invoke()
    except MskError as e:
        if debug:  # the traceback, then the same exit code as without --debug (2 stays 2)
            import traceback

            traceback.print_exc()
            sys.exit(e.exit_code)
        from msk.cli.common import err, escape

        err.print(f"[bold red]error:[/bold red] {escape(e.message)}", markup=True, highlight=False, soft_wrap=True)
        sys.exit(e.exit_code)
    except KeyboardInterrupt:
        from msk.core.interrupt import exit_code

        sys.exit(exit_code())
    return 0


if __name__ == "__main__":  # pragma: no cover
    app()
