"""``msk fit-jacobian``: learn muscle lengths l(q) and the muscle Jacobian L(q) from sampling sessions."""

from __future__ import annotations

from pathlib import Path

import typer

from msk.cli.common import err, escape, out, print_json, progress_bar, show_progress, warn


def command(
    sessions: list[Path] = typer.Argument(..., help="session/1 Parquet files from msk collect.",
                                          show_default=False),
    robot: str = typer.Option(..., "--robot", "-r", help="Shipped robot name or path to a robot.toml."),
    output: Path = typer.Option(..., "-o", "--output", help="Model directory to write."),
    force_band: float = typer.Option(1.0, "--force-band",
                                     help="Keep samples whose force is within this band around the setpoint [N]."),
    val_fraction: float = typer.Option(0.2, "--val-fraction", help="Share of validation blocks."),
    seed: int = typer.Option(0, "--seed", help="Seed of the split and of the network initialisation."),
    epochs: int = typer.Option(150, "--epochs", help="Maximum MLP training epochs (early stopping ends sooner)."),
    hidden: int = typer.Option(32, "--hidden", help="Neurons per MLP hidden layer."),
    layers: int = typer.Option(2, "--layers", help="MLP hidden layers."),
    activation: str = typer.Option("tanh", "--activation", help="MLP activation: tanh, silu or softplus."),
    grouping: str = typer.Option("muscle", "--grouping",
                                 help="One network per muscle (muscle) or per set of spanned joints (group)."),
    ensemble: int = typer.Option(2, "--ensemble", help="Networks averaged per muscle (variance reduction)."),
    base_degree: int = typer.Option(3, "--base-degree", help="Degree of the polynomial base under the MLPs."),
    max_degree: int = typer.Option(12, "--max-degree", help="Highest degree tried for 1-joint polynomials."),
    spring: str = typer.Option("model", "--spring",
                               help="model: l = l0 - R_S theta + g^-1(f) (Eq. 4.48); none: l0 - R_S theta (4.60)."),
    block: float = typer.Option(10.0, "--block", help="Length of the train/validation blocks [s]."),
    pose_delay: str = typer.Option("auto", "--pose-delay",
                                   help="Compensate the age of the joint readings: auto (robot.toml's sensor "
                                        "latency + half sample period, where the samples confirm it), sensors "
                                        "(always), none."),
    max_rmse: float = typer.Option(0.5, "--max-rmse", help="Validation RMSE above this is a poor fit [mm]."),
    threads: int = typer.Option(0, "--threads", help="torch threads for training (0: the cores idle when the "
                                                     "training starts, at least 1)."),
    plots: bool = typer.Option(True, "--plots/--no-plots", help="Write PNG plots into the model directory."),
    strict: bool = typer.Option(False, "--strict", help="Exit 1 when a muscle's fit is poor."),
    json_out: bool = typer.Option(False, "--json", help="Print the metrics as JSON on stdout and nothing else."),
) -> None:
    """Fit muscle lengths and the muscle Jacobian (Section 4.3) from sampling sessions.

    \b
    Example: msk fit-jacobian s1.parquet s2.parquet --robot anthrob -o model/ --force-band 1.0

    Writes DIR/metadata.json, DIR/model.npz, DIR/summary.md and plots; load it with
    msk.fit.load_muscle_model(DIR).
    """
    from msk.core.errors import FaultError, InputError
    from msk.fit.dataset import load_sessions
    from msk.fit.fitting import FitSettings, fit_muscle_model
    from msk.fit.mlp import MLPSettings
    from msk.io.outputs import check_outputs, robot_inputs
    from msk.model.robot import load_robot

    r = load_robot(robot)
    if output.exists() and not output.is_dir():
        raise InputError(f"-o {output}: exists and is not a directory")
    check_outputs([("-o", output)], robot_inputs(r, everything=False) + [("session", s) for s in sessions])
    settings = FitSettings(force_band=force_band, val_fraction=val_fraction, seed=seed, block=block,
                           spring=spring, max_degree=max_degree, base_degree=base_degree, grouping=grouping,
                           ensemble=ensemble, pose_delay=pose_delay,
                           poor_rmse=max_rmse * 1e-3,
                           mlp=MLPSettings(hidden=hidden, layers=layers, activation=activation, epochs=epochs,
                                           seed=seed, threads=threads))
    settings.validate()
    data = load_sessions(list(sessions), r)
    enabled = show_progress(json_out)
    with progress_bar(enabled, "fit-jacobian", 1.0, "{task.fields[stage]}") as bar:
        bar.update(completed=0.0, stage="reading")
        result = fit_muscle_model(data, r, settings, progress=lambda f, s: bar.update(completed=f, stage=s))
        bar.update(completed=1.0, stage="writing")
        from msk.fit.artifact import write_artifact

        write_artifact(result, output, plots=plots)

    doc = {
        "robot": r.name,
        "output": str(output),
        "sessions": [str(p) for p in sessions],
        "muscles": [f.to_dict() for f in result.muscles],
        "controllability": result.controllability.to_dict(),
        "poor": result.poor,
        "warnings": result.warnings,
        "timings": result.timings,
    }
    if json_out:
        print_json(doc)
    else:
        _print_table(result)
        c = result.controllability
        out.print(f"tendon controllability: {100 * (1 - c.share_uncontrollable):.1f}% of {c.n_poses} covered "
                  f"poses controllable (rank deficient {100 * c.share_rank_deficient:.1f}%, no positive "
                  f"null-space force {100 * c.share_no_positive_nullspace:.1f}%)")
        out.print(f"wrote {output}/ (metadata.json, model.npz, summary.md"
                  f"{', plots' if plots else ''}) in {result.timings.get('total', 0):.0f} s")
    for w in result.warnings:
        if "POOR FIT" in w:
            err.print(f"[bold red]{escape(w)}[/bold red]")
        else:
            warn(w)
    if result.poor and strict:
        raise FaultError("poor-fit", f"poor fit of {', '.join(result.poor)} (--strict); the model was written "
                                     f"to {output} for inspection")


def _print_table(result) -> None:  # type: ignore[no-untyped-def]
    """Table 4.2: per muscle the model, samples, and the validation MAE, MSE, RMSE [mm] and R^2.

    Fits 80 columns: the numbers are fixed-point millimetres that never wrap, the names and model details
    wrap instead of being cut."""
    import numpy as np
    from rich import box
    from rich.markup import escape
    from rich.table import Table

    from msk.fit.artifact import mm, mm2

    grouping = result.settings.grouping
    t = Table(title=f"muscle model of {result.model.robot_name}: validation errors (Table 4.2; MLPs "
                    f"{'per muscle' if grouping == 'muscle' else 'per group of joints'})",
              box=box.SIMPLE_HEAD, pad_edge=False, collapse_padding=True, show_edge=False,
              title_justify="left")
    t.add_column("muscle", overflow="fold", min_width=min(24, max((len(f.name) for f in result.muscles),
                                                                  default=6)))
    t.add_column("model", overflow="fold")
    for col in ("train/val", "MAE\n[mm]", "MSE\n[mm²]", "RMSE\n[mm]", "R²"):
        t.add_column(escape(col), justify="right", no_wrap=True)
    for f in result.muscles:
        style = "bold red" if f.poor else None
        what = f"{'poly' if f.model == 'polynomial' else f.model} {f.detail.replace(' + ', '+')}"
        t.add_row(escape(f.name), escape(what), f"{f.n_train}/{f.n_val}", mm(f.mae),
                  mm2(f.mse), mm(f.rmse), f"{f.r2:.5f}", style=style)
    ms = result.muscles
    t.add_row("average", "", "", mm(np.mean([f.mae for f in ms])), mm2(np.mean([f.mse for f in ms])),
              mm(np.mean([f.rmse for f in ms])), "", end_section=True)
    out.print(t)
