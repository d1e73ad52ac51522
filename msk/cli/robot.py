"""``msk robot show|check ROBOT``: print and validate a robot description."""

from __future__ import annotations

import typer

from msk.cli.common import escape, out, print_json

app = typer.Typer(help="Inspect robot descriptions (robot.toml).", no_args_is_help=True, rich_markup_mode=None)

ROBOT_ARG = typer.Argument(..., help="A shipped robot (anthrob, sphere5) or a path to a robot.toml.")


@app.command("show")
def show(robot: str = ROBOT_ARG, json_out: bool = typer.Option(False, "--json", help="Print JSON.")) -> None:
    """Print a robot's joints, muscles and bodies as tables.

    \b
    Example: msk robot show anthrob
    """
    from msk.model.describe import describe_robot, robot_tables
    from msk.model.robot import load_robot

    r = load_robot(robot)
    if json_out:
        print_json(describe_robot(r))
        return
    # In a pipe or a file there is no terminal width to respect: print the tables at their natural width
    # instead of rich's 80-column default, which cuts muscle, joint and actuator names short.
    console = out
    if not out.is_terminal:
        from rich.console import Console

        console = Console(highlight=False, width=max(out.width, 160))
    for table in robot_tables(r):
        console.print(table)
    for note in r.notes:
        out.print(f"[yellow]note:[/yellow] {escape(note)}")


@app.command("check")
def check(robot: str = ROBOT_ARG) -> None:
    """Validate a robot description: the TOML fields, the skeleton, every body, joint and actuator named.

    Exits 0 if it is valid, 2 with one message naming the file, the field and the problem otherwise.

    \b
    Example: msk robot check robots/anthrob/robot.toml
    """
    from msk.cli.common import warn
    from msk.model.path import check_paths
    from msk.model.robot import load_robot

    r = load_robot(robot)
    for problem in check_paths(r):
        warn(problem)
    out.print(f"[green]ok[/green] {r.name}: {r.path} ({len(r.skeleton.joints)} joints, nq={r.skeleton.nq}, "
              f"nv={r.skeleton.nv}, {len(r.muscles)} muscles)")
    for note in r.notes:
        out.print(f"[yellow]note:[/yellow] {escape(note)}")
