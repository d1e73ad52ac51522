"""The ``msk`` command line (typer).  Thin: each command parses, calls the library, prints.

Library code raises :class:`msk.errors.MskError`; :func:`main` turns it into one line on stderr and its
exit code (2 bad input, 1 job failed).  ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import sys

import typer

from msk._cli import collect as _collect
from msk._cli import fit_jacobian as _fit
from msk._cli import report as _report
from msk._cli import robot as _robot
from msk._cli import run as _run
from msk._cli import tune_force as _tune

_HELP = """msk: a toolchain for musculoskeletal robots, from identification to deployment.

Pipeline: tune-force -> collect -> fit-jacobian -> run -> report.
Quick start:  msk run --controller dsc   (the Anthrob on the built-in simulator)
"""


class _App(typer.Typer):
    def __call__(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        return main(lambda: super(_App, self).__call__(*args, **kwargs))


app = _App(help=_HELP, no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False,
           context_settings={"help_option_names": ["-h", "--help"]})


@app.callback()
def _root(debug: bool = typer.Option(False, "--debug", help="Show the full traceback of an error.")) -> None:
    """msk: identification, control and deployment of musculoskeletal robots."""


app.add_typer(_robot.app, name="robot")
app.command("tune-force")(_tune.command)
app.command("collect")(_collect.command)
app.command("fit-jacobian")(_fit.command)
app.command("run")(_run.command)
app.command("report")(_report.command)


def main(invoke) -> int:  # type: ignore[no-untyped-def]
    """Run the CLI, mapping msk errors to one message and an exit code."""
    from msk.errors import MskError

    debug = "--debug" in sys.argv[1:]
    if debug:  # accept --debug anywhere on the line: move it in front of the subcommand
        sys.argv[1:] = ["--debug"] + [a for a in sys.argv[1:] if a != "--debug"]
    try:
        invoke()
    except MskError as e:
        if debug:
            raise
        from msk._cli.common import err

        err.print(f"[bold red]error:[/bold red] {e.message}", markup=True, highlight=False, soft_wrap=True)
        sys.exit(e.exit_code)
    except KeyboardInterrupt:
        sys.exit(130)
    return 0


if __name__ == "__main__":  # pragma: no cover
    app()
