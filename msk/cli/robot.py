"""``msk robot show|check ROBOT``: print and validate a robot description."""

from __future__ import annotations

from pathlib import Path

import typer

from msk.cli.common import escape, out, print_json, warn

app = typer.Typer(help="Inspect robot descriptions (robot.toml).", no_args_is_help=True, rich_markup_mode=None)

ROBOT_ARG = typer.Argument(..., help="A shipped robot (anthrob, sphere5) or a path to a robot.toml.")


@app.command("show")
def show(
    robot: str = ROBOT_ARG,
    json_out: bool = typer.Option(False, "--json", help="Print JSON."),
    view: bool = typer.Option(False, "--view", help="Also write the robot's 3-D page (as msk view ROBOT)."),
    output: Path | None = typer.Option(None, "-o", "--output",
                                       help="The page --view writes (default: msk-view-NAME.html, never "
                                            "replacing a file)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing -o file."),
) -> None:
    """Print a robot's joints, muscles and bodies as tables; with --view also write its 3-D page.

    \b
    Example: msk robot show anthrob
    Example: msk robot show path/to/robot.toml --view -o robot.html
    """
    from msk.model.describe import describe_robot, rest_dynamics_lines, robot_tables
    from msk.model.robot import load_robot

    r = load_robot(robot)
    if output is not None and not view:
        from msk.core.errors import InputError

        raise InputError("-o names the page of --view; give --view too")
    if view:
        from msk.app.view import ROBOT, ViewTarget, build_view
        from msk.io.outputs import check_outputs, fresh_name
        from msk.report.view import write_page

        vt = ViewTarget(ROBOT, None, r)
        target = output if output is not None else fresh_name(Path(f"msk-view-{r.name}.html"))
        check_outputs([("-o", target)], vt.inputs(), overwrite, recordings=["-o"])
        written = write_page(target, build_view(vt))
    if json_out:
        doc = describe_robot(r)
        if view:
            doc = dict(doc, view=str(written))
        print_json(doc)
        return
    # In a pipe or a file there is no terminal width to respect: print the tables at their natural width
    # instead of rich's 80-column default, which cuts muscle, joint and actuator names short.
    console = out
    if not out.is_terminal:
        from rich.console import Console

        console = Console(highlight=False, width=max(out.width, 160))
    for table in robot_tables(r):
        console.print(table)
    for line in rest_dynamics_lines(r):
        console.print(escape(line))
    for note in r.notes:
        out.print(f"[yellow]note:[/yellow] {escape(note)}")
    if view:
        out.print(f"wrote {escape(str(written))} (the 3-D view of {escape(r.name)})")


@app.command("check")
def check(robot: str = ROBOT_ARG) -> None:
    """Validate a robot description: the TOML fields, the skeleton, every body, joint and actuator named.

    Exits 0 if it is valid, 2 with one message naming the file, the field and the problem otherwise.

    \b
    Example: msk robot check robots/anthrob/robot.toml
    """
    from msk.model.path import check_paths
    from msk.model.robot import load_robot

    r = load_robot(robot)
    for problem in check_paths(r):
        warn(problem)
    out.print(f"[green]ok[/green] {r.name}: {r.path} ({len(r.skeleton.joints)} joints, nq={r.skeleton.nq}, "
              f"nv={r.skeleton.nv}, {len(r.muscles)} muscles)")
    for note in r.notes:
        out.print(f"[yellow]note:[/yellow] {escape(note)}")


@app.command("init-control")
def init_control(
    robot: str = ROBOT_ARG,
    output: Path = typer.Option(None, "-o", "--output", help="control.toml to write (default: print only)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing output file."),
    friction: str = typer.Option(None, "--friction", help="Friction preset the robot will run with "
                                                         "(default: robot.toml's default)."),
    error_target: float = typer.Option(0.01, "--error-target", help="Joint error [rad] the friction floor "
                                                                    "of Kd is sized for."),
    poses: int = typer.Option(200, "--poses", help="Workspace poses sampled for H, tau_G and L."),
    json_out: bool = typer.Option(False, "--json", help="Print the gains and their rules as JSON."),
) -> None:
    """Derive starting gains of every controller from the robot itself and print each with its rule.

    Reads H(q), tau_G(q) and the muscle Jacobian over the workspace, the actuators, the bus load, the
    friction presets and the sensors of robot.toml (msk/control/initial_gains.py has the rules).

    \b
    Example: msk robot init-control anthrob
    Example: msk robot init-control path/to/robot.toml -o path/to/control.toml
    """
    import tomli_w

    from msk.control.initial_gains import initial_gains
    from msk.core.errors import InputError
    from msk.model.robot import load_robot

    r = load_robot(robot)
    if output is not None:
        target = output.resolve()
        if target == r.path.resolve() or target.name == "robot.toml":
            raise InputError(f"--output {output}: refusing to write control parameters onto a robot.toml; "
                             "name the file control.toml")
        if target.exists() and not overwrite:
            raise InputError(f"--output {output}: the file exists; pass --overwrite to replace it")
        if target.exists() and target.is_dir():
            raise InputError(f"--output {output}: is a directory; give a file name")
    ig = initial_gains(r, poses=poses, friction=friction, error_target=error_target)
    if json_out:
        print_json({"robot": ig.robot, "gains": [g.__dict__ for g in ig.gains],
                    "checks": [c.__dict__ for c in ig.checks]})
    else:
        out.print(f"Starting gains for {escape(r.name)} ({ig.figures.poses} poses of the workspace)")
        section = None
        for g in ig.gains:
            sec = g.key.rsplit(".", 1)[0]
            if sec != section:
                out.print(f"\n[bold]\\[{escape(sec)}][/bold]")
                section = sec
            val = g.value if not isinstance(g.value, float) else f"{g.value:g}"
            name = g.key.rsplit(".", 1)[1]
            out.print(f"  {escape(name)} = {escape(str(val))} {escape(g.unit)}: {escape(g.rule)}", soft_wrap=True)
        out.print("\n[bold]conditions[/bold]")
        for c in ig.checks:
            mark = "[green]ok[/green]" if c.ok else "[red]violated[/red]"
            out.print(f"  {mark} {escape(c.name)}: {escape(c.text)}", soft_wrap=True)
    for c in ig.checks:
        if not c.ok:
            warn(f"condition {c.name} does not hold: {c.text}")
    if output is not None:
        header = (f"# {r.name} control parameters: starting values from `msk robot init-control` "
                  "(msk/control/initial_gains.py).\n# Every value and its rule is printed by that command; "
                  "tune from here (docs/controllers.md, Tuning).\n\n")
        output.parent.mkdir(parents=True, exist_ok=True)
        output.write_text(header + tomli_w.dumps(ig.toml()))
        if not json_out:
            out.print(f"\nwrote {escape(str(output))}")
