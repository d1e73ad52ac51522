"""``msk deploy``: CAN deployment helpers (``bus-load``, ``dbc``)."""

from __future__ import annotations

from pathlib import Path

import typer

from msk.cli.common import out, print_json, warn

app = typer.Typer(help="CAN deployment: bus load, the protocol database.", no_args_is_help=True,
                  rich_markup_mode=None)


@app.command("bus-load")
def bus_load(
    robot: str = typer.Option("anthrob", "--robot", "-r", help="Shipped robot name or path to a robot.toml."),
    rate: float = typer.Option(200.0, "--rate", help="High-level control rate [Hz]."),
    controller: str = typer.Option("dsc", "--controller", "-c", help="Controller whose traffic is counted (every "
                                                                     "controller sends one MuscleCommand per muscle "
                                                                     "and period)."),
    bitrate: float = typer.Option(1e6, "--bitrate", help="Bus bit rate [bit/s]."),
    muscles: int | None = typer.Option(None, "--muscles", help="Count this many muscles instead of the robot's "
                                                               "(e.g. 50, the thesis' design limit)."),
    json_out: bool = typer.Option(False, "--json", help="Print JSON on stdout, nothing else."),
) -> None:
    """Print the bus load of a controller's traffic with real frame overhead (worst-case bit stuffing), next to
    the thesis' payload-only estimate of Eq. 3.1; warns above 70 %.

    \b
    Example: msk deploy bus-load --robot anthrob --rate 200
    Example: msk deploy bus-load --robot anthrob --muscles 50      (the thesis' 50 muscles, Eq. 3.1)
    """
    from msk.control.controller import controller_class
    from msk.deploy.busload import WARN_LOAD
    from msk.deploy.busload import bus_load as compute
    from msk.model.robot import load_robot

    controller_class(controller)  # an unknown controller is bad input
    r = load_robot(robot)
    d = compute(r, rate, bitrate, muscles)
    d["controller"] = controller
    if json_out:
        print_json(d)
        return
    from rich.table import Table

    t = Table(title=f"CAN traffic of {controller} on {r.name}: {d['muscles']} muscles at {rate:g} Hz, "
                    f"{bitrate / 1e6:g} Mbit/s")
    for col in ("message", "direction", "DLC", "frames/s", "bits/frame (worst)", "kbit/s (worst)"):
        t.add_column(col, justify="left" if col in ("message", "direction") else "right")
    for row in d["rows"]:
        t.add_row(row["message"], row["direction"], str(row["dlc"]), f"{row['frames_per_s']:.0f}",
                  str(row["bits_worst"]), f"{row['bit_per_s_worst'] / 1e3:.1f}")
    out.print(t)
    out.print(f"total: {d['frames_per_s']:.0f} frames/s, {d['bit_per_s_worst'] / 1e3:.0f} kbit/s worst case "
              f"({100 * d['load_worst']:.1f} % of the bus), {d['bit_per_s_nominal'] / 1e3:.0f} kbit/s without "
              f"stuff bits ({100 * d['load_nominal']:.1f} %)")
    out.print(f"Eq. 3.1 (payload only, {d['muscles']} muscles): {d['eq31_bit_per_s'] / 1e3:.0f} kbit/s "
              f"({100 * d['eq31_load']:.1f} %)")
    if d["warn"]:
        warn(f"the bus load ({100 * d['load_worst']:.0f} %) exceeds {100 * WARN_LOAD:.0f} %: lower --rate, split "
             "the muscles over several buses, or raise the bit rate")


@app.command("dbc")
def dbc(
    robot: str | None = typer.Option(None, "--robot", "-r", help="Write one message per muscle and joint of this "
                                                                 "robot (default: the generic database, address 0)."),
    output: Path = typer.Option(..., "-o", "--output", help="DBC file to write."),
) -> None:
    """Write msk's CAN database (DBC), generic or with every frame of one robot (for bus analysers).

    \b
    Example: msk deploy dbc --robot anthrob -o anthrob.dbc
    """
    from msk.core.errors import InputError
    from msk.deploy.dbc import robot_dbc
    from msk.io.outputs import check_outputs, robot_inputs
    from msk.model.robot import load_robot

    r = load_robot(robot) if robot else None
    check_outputs([("-o", output)], robot_inputs(r) if r is not None else [])
    text = robot_dbc(r)
    try:
        output.write_text(text)
    except OSError as e:
        raise InputError(f"-o {output}: cannot write: {e}") from e
    out.print(f"wrote {output}")
