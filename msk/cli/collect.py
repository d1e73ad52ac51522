"""``msk collect``: record a force-controlled sampling session (Section 4.3.2) to a session/1 Parquet file."""

from __future__ import annotations

from pathlib import Path

import typer

from msk.cli.common import (
    BITRATE,
    CAN_LOG,
    CHANNEL,
    EMULATE,
    INTERFACE,
    REALTIME,
    can_options,
    err,
    escape,
    out,
    print_json,
    progress_bar,
    show_progress,
)


def command(
    robot: str = typer.Option("anthrob", "--robot", "-r", help="Shipped robot name or path to a robot.toml."),
    target: str = typer.Option("sim", "--target", help="sim (built-in simulator) or can."),
    interface: str = INTERFACE,
    channel: str | None = CHANNEL,
    bitrate: int = BITRATE,
    emulate_ecus: bool = EMULATE,
    realtime: bool = REALTIME,
    can_log: Path | None = CAN_LOG,
    duration: float = typer.Option(300.0, "--duration", help="Session length [s of robot time]. The default is "
                                                             "enough for a usable Anthrob model (about 22 % "
                                                             "workspace coverage); 1200 s gives the shipped one."),
    rate: float = typer.Option(50.0, "--rate", help="Sample rate [Hz]; must divide the 200 Hz host rate."),
    force: float = typer.Option(2.0, "--force", help="Force setpoint every muscle is held at [N]."),
    force_band: float = typer.Option(1.0, "--force-band", help="Band around the setpoint counted as 'in band' [N]."),
    seed: int = typer.Option(0, "--seed", help="Seed of the simulator's noise and the hand's path."),
    output: Path = typer.Option(..., "-o", "--output", help="Session file to write (Parquet, session/1)."),
    gains: Path | None = typer.Option(None, "--gains", help="gains.toml from msk tune-force (default: the robot's)."),
    friction: str | None = typer.Option(None, "--friction", help="Friction preset (sim): a [friction.NAME] table "
                                                                 "of robot.toml (the shipped robots: low, high) "
                                                                 "or none. Default: robot.toml [friction] default."),
    speed: float | None = typer.Option(None, "--speed",
                                       help="Peak joint speed of the simulated hand [rad/s] (sim; default: "
                                            "control.toml [collect] hand_speed, else 0.8)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing -o (and --can-log) file "
                                                              "(it is replaced only once the session ends)."),
    plant: str | None = typer.Option(None, "--plant",
                                     help="Plant-deviation file, or a NAME under the robot's plants/: the simulated "
                                          "plant differs from robot.toml as the file says (docs/reality-gap.md)."),
    json_out: bool = typer.Option(False, "--json", help="Print a JSON summary on stdout and nothing else."),
    yes: bool = typer.Option(False, "--yes", help="Record even when the session would be absurdly large (the "
                                                  "estimate is refused otherwise)."),
) -> None:
    """Record a sampling session: every muscle held at --force by its ECU while the limb moves through the
    workspace (on the simulator an external hand moves it; on a robot, you do).

    \b
    Example: msk collect --robot anthrob --target sim --duration 120 --rate 50 --force 2.0 --seed 1 -o s.parquet
    Example: msk collect --robot anthrob --target can --interface virtual --emulate-ecus --duration 60 -o s.parquet
    Example: msk collect --robot anthrob --target can --interface socketcan --channel can0 --duration 600 -o s.parquet
    """
    import dataclasses

    from msk.app.collect import CollectConfig, execute_collect, in_band_problem, prepare_collect
    from msk.cli.common import warn
    from msk.io.outputs import check_outputs, fresh_name, robot_inputs
    from msk.model.robot import load_robot

    r = load_robot(robot)
    copts = can_options(target, interface, channel, bitrate, emulate_ecus, realtime, can_log)
    default_log = None
    if copts is not None and copts.can_log is None:  # chosen here, so it never replaces a file
        from msk.deploy.target import default_can_log

        default_log = str(fresh_name(default_can_log(output)))
        copts = dataclasses.replace(copts, can_log=default_log)
    if output.is_dir():
        from msk.core.errors import InputError

        raise InputError(f"-o {output}: is a directory")
    check_outputs([("-o", output), ("--can-log", can_log), ("the CAN log", default_log)],
                  robot_inputs(r) + [("--gains", gains)], overwrite=overwrite, recordings=("-o", "--can-log"))
    cfg = CollectConfig(output=str(output), robot=robot, target=target, can=copts,
                        duration=duration, rate=rate, force=force, force_band=force_band, seed=seed,
                        gains=str(gains) if gains is not None else None, friction=friction, speed=speed,
                        yes=yes, plant=plant)
    prep = prepare_collect(cfg)
    for note in prep.notes:
        if not json_out:
            warn(note)
    enabled = show_progress(json_out)
    fields = "{task.fields[rows]} samples  cov {task.fields[cov]}  in band {task.fields[band]}"
    with progress_bar(enabled, "collect", duration, fields) as bar:
        bar.update(completed=0, rows=0, cov="0%", band="-")

        def on_progress(s) -> None:  # type: ignore[no-untyped-def]
            if s.rows % 25 == 0:
                bar.update(completed=s.duration, rows=s.rows, cov=f"{100 * s.coverage:.1f}%",
                           band=f"{100 * s.in_band:.1f}%")

        summary = execute_collect(prep, on_progress)
    d = summary.to_dict()
    if json_out:
        print_json(d)
    else:
        out.print(f"wrote {summary.rows} samples to {output} ({summary.duration:.1f} s robot time in "
                  f"{summary.wall_time:.1f} s wall, {summary.duration / max(summary.wall_time, 1e-9):.0f}x real time)")
        if d["can_log"]:
            out.print(f"CAN log: {d['can_log']}")
        out.print(f"workspace coverage {100 * summary.coverage:.1f}% of {summary.cells_total} cells; "
                  f"{100 * summary.in_band:.1f}% of samples with every force within +-{force_band:g} N of "
                  f"{force:g} N")
    if summary.exit_reason == "fault":
        err.print(f"[bold red]fault:[/bold red] {escape(summary.fault['message'] if summary.fault else '')}")
        raise typer.Exit(1)
    if summary.exit_reason == "interrupted":
        from msk.core.interrupt import exit_code

        err.print(f"interrupted: kept {summary.rows} samples in {output}")
        raise typer.Exit(exit_code())
    problem = in_band_problem(summary)
    if problem is not None:
        err.print(f"[bold red]session too poor to fit:[/bold red] {escape(problem)} (kept in {escape(str(output))})")
        raise typer.Exit(1)
