"""``msk sweep``: robustness sweeps of controllers over random plants and gain points, on Dask (sweep/1)."""

from __future__ import annotations

from pathlib import Path

import typer

from msk.cli.common import err, escape, out, print_json, progress_bar, show_progress


def command(
    robot: str = typer.Option("anthrob", "--robot", "-r", help="Shipped robot name or path to a robot.toml."),
    controllers: list[str] = typer.Option(["dsc"], "--controller", "-c",
                                          help="Controller to sweep (repeatable: -c dsc -c cfc)."),
    plant: str | None = typer.Option(None, "--plant", help="Plant-deviation file or NAME (msk run --plant); its "
                                                          "random entries are drawn anew for every draw."),
    draws: int = typer.Option(8, "--draws", "-n", help="Draws: plants (and noise seeds) per controller and gain "
                                                      "point."),
    sets: list[str] = typer.Option([], "--set", help="Gain values to sweep, SECTION.KEY=V1,V2,... (repeatable: "
                                                     "the gain points are the product of all --set)."),
    workers: int = typer.Option(2, "--workers", "-w", help="Worker processes of the local Dask cluster."),
    address: str | None = typer.Option(None, "--address", help="tcp://HOST:PORT of a running Dask scheduler to "
                                                               "use instead of a local cluster."),
    seed: int = typer.Option(0, "--seed", help="Seed of the sweep: draw d runs with the seed of (seed, d)."),
    output: Path = typer.Option(..., "-o", "--output", help="Sweep table to write (Parquet, sweep/1)."),
    resume: bool = typer.Option(False, "--resume", help="Keep the rows already in the output and run the rest."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing output (without --resume an "
                                                              "existing -o is refused)."),
    logs: Path | None = typer.Option(None, "--logs", help="Directory to keep every run's log in (run/1); "
                                                          "default: not kept."),
    jacobian: str | None = typer.Option(None, "--jacobian", help="As msk run --jacobian (a model DIR or "
                                                                 "'geometric')."),
    trajectory: str | None = typer.Option(None, "--trajectory", help="As msk run --trajectory."),
    repeat: int | None = typer.Option(None, "--repeat", help="As msk run --repeat."),
    friction: str | None = typer.Option(None, "--friction", help="As msk run --friction."),
    control: Path | None = typer.Option(None, "--control", help="As msk run --control (a control.toml)."),
    gains: Path | None = typer.Option(None, "--gains", help="As msk run --gains (a gains.toml)."),
    max_error: float = typer.Option(1.0, "--max-error", help="As msk run --max-error [rad]: the bound that ends "
                                                             "a run as a fault."),
    json_out: bool = typer.Option(False, "--json", help="Print the sweep summary as JSON on stdout, nothing "
                                                        "else."),
) -> None:
    """Sweep controllers over random plants (and gain values): one msk run per draw, controller and gain point,
    on a Dask cluster; a robustness table per controller.

    \b
    Example: msk sweep -r sphere5 -c dsc -c cfc --draws 16 -o sweep.parquet
    Example: msk sweep -r sphere5 -c dsc --plant plant.toml --draws 32 --workers 2 -o sweep.parquet
    Example: msk sweep -r sphere5 -c dsc --set dsc.mu1=0.01,0.02,0.05 --draws 8 -o gains.parquet
    Example: msk report sweep.parquet -o report/      (the table, the CDF of mean ||dq||, the gain plot)
    """
    from msk.app.run import RunConfig
    from msk.app.sweep import SweepConfig, run_sweep

    run = RunConfig(robot=robot, jacobian=jacobian, trajectory=trajectory, repeat=repeat, friction=friction,
                    control=str(control) if control else None, gains=str(gains) if gains else None,
                    max_error=max_error)
    cfg = SweepConfig(run=run, controllers=list(controllers), draws=draws, output=str(output), sets=list(sets),
                      plant=plant, seed=seed, workers=workers, address=address, resume=resume,
                      logs=str(logs) if logs else None, overwrite=overwrite)
    enabled = show_progress(json_out)
    with progress_bar(enabled, "sweep", 1.0, "{task.fields[runs]} {task.fields[failed]}") as bar:
        state = {"failed": 0}

        def on_start(total: int, done: int) -> None:
            bar.update(completed=done / max(total, 1), runs=f"{done}/{total} runs", failed="")

        def on_row(row: dict, done: int, total: int) -> None:
            if row.get("exit_reason") != "completed":
                state["failed"] += 1
            bar.update(completed=done / max(total, 1), runs=f"{done}/{total} runs",
                       failed=f"{state['failed']} failed" if state["failed"] else "")

        result = run_sweep(cfg, on_row, on_start)
    if json_out:
        print_json(result.to_dict())
    else:
        from msk.io.sweep import read_sweep
        from msk.report.tables import sweep_table, to_rich

        out.print(to_rich(sweep_table(read_sweep(result.output))))
        resumed = f", {result.skipped} kept from before" if result.skipped else ""
        out.print(f"sweep: {result.output}  {result.rows} runs ({result.failed} failed{resumed}) on "
                  f"{result.workers} Dask workers in {result.wall_time:.1f} s")
    if result.interrupted:
        err.print(f"interrupted: {escape(result.output)} keeps the {result.rows} finished runs; "
                  "--resume runs the rest")
        raise typer.Exit(130)
