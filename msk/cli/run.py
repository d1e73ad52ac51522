"""``msk run``: run a controller on the built-in simulator (or a CAN bus) and log it (run/1)."""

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
from msk.control.options import REGISTRY, options_help

_CONTROLLERS = ", ".join(REGISTRY)


def command(
    controller: str = typer.Option("dsc", "--controller", "-c", help=f"Controller: {_CONTROLLERS}."),
    robot: str = typer.Option("anthrob", "--robot", "-r", help="Shipped robot name or path to a robot.toml."),
    target: str = typer.Option("sim", "--target", help="sim (built-in simulator) or can."),
    interface: str = INTERFACE,
    channel: str | None = CHANNEL,
    bitrate: int = BITRATE,
    emulate_ecus: bool = EMULATE,
    realtime: bool = REALTIME,
    can_log: Path | None = CAN_LOG,
    jacobian: str | None = typer.Option(None, "--jacobian",
                                        help="Fitted muscle model DIR (msk fit-jacobian) or 'geometric' (the exact "
                                             "path model of robot.toml). Default: the robot's shipped model/, "
                                             "else geometric."),
    gains: Path | None = typer.Option(None, "--gains", help="gains.toml of msk tune-force (default: the robot's)."),
    control: Path | None = typer.Option(None, "--control", help="A control.toml to use instead of the robot's "
                                                                "(e.g. robots/anthrob/control_shoulder.toml)."),
    trajectory: str | None = typer.Option(None, "--trajectory", "-t",
                                          help="Trajectory TOML file or a name under the robot's trajectories/."),
    friction: str | None = typer.Option(None, "--friction", help="Friction preset: a [friction.NAME] table of "
                                                                 "robot.toml (the shipped robots: low, high) or "
                                                                 "none. Default: robot.toml [friction] default."),
    force_sensor: str | None = typer.Option(None, "--force-sensor", help="driving-end or load-end (Fig. 7.1)."),
    muscle_model: str = typer.Option("full", "--muscle-model", help="full (Eq. 4.33) or reduced (Eq. 4.35)."),
    repeat: int | None = typer.Option(None, "--repeat", help="Repetitions of the trajectory. Default: the "
                                                             "trajectory's own repetitions."),
    seed: int = typer.Option(0, "--seed", help="Seed of the simulator's noise."),
    output: Path | None = typer.Option(None, "-o", "--output", help="Run log to write (Parquet, run/1). Default: "
                                                                    "msk-run-ROBOT-CONTROLLER.parquet, or "
                                                                    "msk-run-ROBOT-CONTROLLER-2.parquet ... if "
                                                                    "that exists."),
    overrides: list[str] = typer.Option([], "--set", help="Override a control parameter, e.g. --set Kd=10 "
                                                           "--set dsc.mu1=0.02, or set an option of the "
                                                           "controller, e.g. --set extrapolate=false "
                                                           f"(repeatable). Options: {options_help()}."),
    inject: list[str] = typer.Option([], "--inject", help="Inject a fault KIND[:ARG]@T: heartbeat-loss, "
                                                          "ecu-silent:NODE, sensor-nan:MUSCLE, bus-garbage, "
                                                          "rupture:MUSCLE, slip:MUSCLE:MM (millimetres)."),
    observer: bool | None = typer.Option(None, "--observer/--no-observer",
                                         help="High-gain observer of Eq. 8.1-8.2 (default: on where control.toml "
                                              "has [observer])."),
    plant: str | None = typer.Option(None, "--plant",
                                     help="Plant-deviation file, or a NAME under the robot's plants/ (e.g. real): "
                                          "the simulated plant differs from robot.toml as the file says; the "
                                          "controller, model and gains keep the description (docs/reality-gap.md)."),
    adapt_model: bool = typer.Option(False, "--adapt-model",
                                     help="Re-fit the muscle model online from the measured lengths (Eq. 4.30) "
                                          "and the joint sensors; the controller uses the adapted model "
                                          "(docs/adaptation.md)."),
    save_model: Path | None = typer.Option(None, "--save-model",
                                           help="With --adapt-model: write the adapted model to DIR when the run "
                                                "ends (a model directory for --jacobian DIR and msk report)."),
    max_error: float = typer.Option(1.0, "--max-error", help="Tracking error bound [rad] that ends the run as a "
                                                             "fault."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing -o (and --can-log) file (it is "
                                                              "replaced only once the run ends)."),
    json_out: bool = typer.Option(False, "--json", help="Print the run summary as JSON on stdout, nothing else."),
    yes: bool = typer.Option(False, "--yes", help="Run even when the run log would be absurdly large (the "
                                                  "estimate is refused otherwise)."),
) -> None:
    """Run a controller along a trajectory and print its tracking figures (Tables B.5, B.7, B.9).

    \b
    Example: msk run --controller dsc                  (the Anthrob on the simulator, shipped model and gains)
    Example: msk run -c dsc-adaptive -r sphere5 --jacobian geometric --friction high -o run.parquet
    Example: msk run -c dsc --plant real               (the Anthrob's unmodelled effects in the simulated plant)
    Example: msk run -c dsc --target can --interface virtual --emulate-ecus -o can.parquet   (CAN log can.blf)
    Example: msk run -c dsc --target can --interface socketcan --channel can0 -o robot.parquet
    """
    import dataclasses

    from msk.app.run import RunConfig, execute_run
    from msk.control.controller import controller_class
    from msk.io.outputs import check_outputs, fresh_name, robot_inputs
    from msk.model.robot import load_robot

    controller_class(controller)  # an unknown controller first, as before
    r = load_robot(robot)
    copts = can_options(target, interface, channel, bitrate, emulate_ecus, realtime, can_log)
    if output is None:  # a name chosen here never replaces a file: a second run keeps the first run's log
        output = fresh_name(f"msk-run-{r.name}-{controller}.parquet")
    if output.is_dir():
        from msk.core.errors import InputError

        raise InputError(f"-o {output}: is a directory")
    default_log = None
    if copts is not None and copts.can_log is None:
        from msk.deploy.target import default_can_log

        default_log = str(fresh_name(default_can_log(output)))
        copts = dataclasses.replace(copts, can_log=default_log)
    traj_file = Path(trajectory) if trajectory and Path(trajectory).is_file() else None
    model_dir = Path(jacobian) if jacobian and jacobian != "geometric" else None
    check_outputs([("-o", output), ("--can-log", can_log), ("the CAN log", default_log), ("--save-model", save_model)],
                  robot_inputs(r) + [("--gains", gains), ("--control", control), ("--trajectory", traj_file),
                                     ("--jacobian", model_dir)],
                  overwrite=overwrite, recordings=("-o", "--can-log"))
    cfg = RunConfig(controller=controller, robot=robot, target=target, jacobian=jacobian,
                    gains=str(gains) if gains else None, control=str(control) if control else None,
                    trajectory=trajectory, friction=friction, force_sensor=force_sensor,
                    muscle_model=muscle_model, repeat=repeat, seed=seed, output=str(output),
                    overrides=list(overrides), injections=list(inject), observer=observer, max_error=max_error,
                    yes=yes, plant=plant, can=copts, adapt_model=adapt_model,
                    save_model=str(save_model) if save_model else None, overwrite=overwrite)
    enabled = show_progress(json_out)
    with progress_bar(enabled, f"run {controller}", 1.0) as bar:
        def on_progress(t: float, total: float) -> None:
            bar.update(completed=t / total if total > 0 else 1.0)

        result = execute_run(cfg, on_progress)
    summary = result.to_dict()
    if json_out:
        print_json(summary)
    else:
        from msk.report.artifacts import build_report
        from msk.report.tables import to_rich, tracking_table

        out.print(to_rich(tracking_table(build_report([result.log]).ranked_runs())))
        lat = result.step_latency
        out.print(f"log: {result.log}   duration {result.duration:.2f} s in {result.wall_time:.1f} s wall "
                  f"({result.real_time_factor:.1f}x real time); high-level step p50 {lat['p50'] * 1e3:.2f} ms, "
                  f"p99 {lat['p99'] * 1e3:.2f} ms")
        if result.can_log:
            bus = result.extra.get("can", {})
            out.print(f"CAN log: {result.can_log} ({bus.get('frames')} frames; {bus.get('garbage', 0)} garbage frames "
                      f"ignored by the host, {bus.get('ecu_garbage', 0)} by the ECUs)")
    if result.exit_reason == "fault":
        f = result.fault or {}
        err.print(f"[bold red]fault:[/bold red] {escape(str(f.get('message', f.get('kind'))))}")
        raise typer.Exit(1)
    if result.exit_reason == "interrupted":
        from msk.core.interrupt import exit_code

        err.print(f"interrupted: the log keeps every row written before ({result.log})")
        raise typer.Exit(exit_code())
