"""``msk tune-force``: design each muscle's low-level force controller (thesis Section 5.1, Fig. 5.3)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import typer

from msk.cli.common import err, out, print_json, progress_bar, show_progress, warn


def _fmt(x: float, spec: str = ".3g") -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, spec)


def _tables(designs: list[Any], period: float) -> list[Any]:
    from rich.markup import escape
    from rich.table import Table

    gains = Table(title=escape(f"Force controllers, discrete at {period * 1e3:g} ms: "
                               "v_A = -k . (i_A, theta_dot, f) + V f_ref"), title_justify="left")
    for col in ("muscle", "K [N/m]", "zeta, omega, pole3", "k [V/A, V s/rad, V/N]", "V [V/N]",
                "PD kp, kd", "position kp, kd"):
        gains.add_column(escape(col), justify="left" if col == "muscle" else "right")
    for d in designs:
        sf, p = d.state_feedback, d.poles_spec
        gains.add_row(d.name, _fmt(d.model.stiffness, ".0f"), f"{p.zeta:g}, {p.omega:g}, {p.pole3:g}",
                      ", ".join(_fmt(x, ".4g") for x in sf.k), _fmt(sf.V, ".4g"),
                      f"{_fmt(d.pd.kp, '.4g')}, {_fmt(d.pd.kd, '.3g')}",
                      f"{_fmt(d.position.kp, '.4g')}, {_fmt(d.position.kd, '.3g')}")
    tables = [gains]
    if any(d.steps for d in designs):
        limit = designs[0].steps["large"].voltage_limit
        steps = Table(title=escape(f"Steps on the non-linear muscle (length fixed, {limit:g} V limit): "
                                   "state feedback (SS) and a PD + FFW with the same peak voltage"),
                      title_justify="left")
        for col in ("muscle", "step [N]", "design", "rise [s]", "OS [%]", "t_2% [s]", "e_ss [N]", "peak [V]",
                    "sat [%]"):
            left = col in ("muscle", "step [N]", "design")
            steps.add_column(escape(col), justify="left" if left else "right")
        steps.caption = escape("rise 10-90 %, OS overshoot, t_2% settling into +-2 %, e_ss = f_ref - f at "
                               "the end, sat: share of the rise at the voltage limit")
        for d in designs:
            for key in ("small", "large"):
                for name, resp in (("SS", d.steps[key]), ("PD", d.pd_steps[key])):
                    f = resp.figures
                    first = name == "SS"
                    steps.add_row(d.name if first and key == "small" else "",
                                  f"{resp.f0:g}->{resp.f1:g}" if first else "", name,
                                  _fmt(f.rise_time, ".3f"), _fmt(f.overshoot, ".2f"),
                                  _fmt(f.settling_time, ".3f"), _fmt(f.steady_state_error, ".2f"),
                                  _fmt(f.peak_voltage, ".2f"), _fmt(100 * f.saturated_fraction, ".0f"))
            steps.add_section()
        tables.append(steps)
    return tables


def command(
    robot: str = typer.Option("anthrob", "--robot", "-r",
                              help="A shipped robot (anthrob, sphere5) or a path to a robot.toml."),
    muscle: list[str] | None = typer.Option(  # noqa: B008 (typer's idiom)
        None, "--muscle", "-m", help="Design only this muscle (repeatable). Default: all."),
    period: float | None = typer.Option(
        None, "--period", help="ECU period [s]. Default: control.toml [periods] ecu, else 0.001."),
    zeta: float | None = typer.Option(None, "--zeta", help="Damping ratio of the pole pair (Eq. 5.9). Default: "
                                                           "control.toml [force_control] zeta, else 1.0."),
    omega: float | None = typer.Option(None, "--omega", help="Natural frequency of the pole pair [rad/s]. "
                                                             "Default: control.toml [force_control] omega "
                                                             "(per actuator or muscle), else 12."),
    pole3: float | None = typer.Option(
        None, "--pole3", help="The real third pole [rad/s], negative, left of the pair. Default: control.toml "
                              "[force_control] pole3, else -3000."),
    operating_force: float | None = typer.Option(
        None, "--operating-force",
        help="Force [N] where a progressive spring is linearised (Eq. 4.34). Default: control.toml, "
             "else the middle of the muscle's force range."),
    control: Path | None = typer.Option(  # noqa: B008
        None, "--control", help="Read the defaults from this control file instead of the robot's "
                                "control.toml (e.g. robots/anthrob/control_shoulder.toml)."),
    output: Path | None = typer.Option(  # noqa: B008
        None, "--output", "-o", help="Write the gains (TOML, schema gains/1) for the ECUs and simulator."),
    plot: Path | None = typer.Option(  # noqa: B008
        None, "--plot", help="Write a PNG of the step responses (as Fig. 5.3)."),
    emit_c: Path | None = typer.Option(  # noqa: B008
        None, "--emit-c", help="Write a C header with the gains for the ECU firmware."),
    json_out: bool = typer.Option(False, "--json", help="Print the design as JSON (only that) on stdout."),
) -> None:
    """Design each muscle's low-level force controller (thesis Section 5.1).

    Per muscle: the linear model of Eq. 4.33 and its zero-order-hold
    discretisation, the state-feedback gain k (Ackermann) for the poles of
    Eq. 5.9 (--zeta, --omega) and --pole3, the pre-filter V, the PD force
    and actuator-position baselines, and the 5 -> 10 N and 5 -> 80 N steps
    (clipped to 90 % of each muscle's force_max) on the non-linear muscle:
    state feedback against a PD with the same peak voltage. Defaults: the
    robot's control.toml [force_control].

    \b
    Examples:

      msk tune-force --robot anthrob -o gains.toml --emit-c gains.h

      msk tune-force --robot sphere5 -m m1 --omega 20 --plot steps.png
    """
    from msk.control.gains import design_robot, designs_document, ecu_period, gain_set, step_figures
    from msk.core import checks
    from msk.ecu.c_header import write_c_header
    from msk.io.gains_toml import write_gains
    from msk.io.outputs import check_outputs, robot_inputs
    from msk.model.robot import load_robot

    if plot is not None:  # before the design: a bad --plot must not cost the whole run
        checks.output_path(plot, "--plot", (".png", ".svg", ".pdf", ".jpg", ".jpeg", ".eps", ".ps", ".tif",
                                            ".tiff", ".webp"))
    r = load_robot(robot)
    check_outputs([("-o", output), ("--emit-c", emit_c), ("--plot", plot)],
                  robot_inputs(r, everything=False) + [("--control", control)])
    if muscle:
        bad = [m for m in muscle if m not in r.muscle_names]
        if bad:
            from msk.core.errors import InputError

            raise InputError(f"unknown muscle {bad[0]!r} for robot {r.name}; valid: "
                             f"{', '.join(r.muscle_names)}")
    names = [n for n in r.muscle_names if not muscle or n in muscle]
    T = ecu_period(r, control) if period is None else period
    designs = []
    with progress_bar(show_progress(json_out), "designing", total=len(names)) as bar:
        for i, name in enumerate(names):
            designs += design_robot(r, [name], period=T, zeta=zeta, omega=omega, pole3=pole3,
                                    operating_force=operating_force, control=control)
            bar.update(completed=i + 1)
    for d in designs:
        for w in d.warnings:
            warn(w)
    gs = gain_set(r, designs, source="msk tune-force")
    if output is not None:
        write_gains(output, gs, r, step_figures(designs))
        err.print(f"wrote {output} ({len(designs)} muscle{'s' if len(designs) != 1 else ''})")
        if len(designs) < len(r.muscles):
            warn(f"{output} holds only {', '.join(names)}: the simulator needs every muscle "
                 f"(run without --muscle for a complete file)")
    if emit_c is not None:
        write_c_header(emit_c, gs, r)
        err.print(f"wrote {emit_c}")
    if plot is not None:
        from msk.control.step_response import plot_steps

        plot_steps(designs, plot)
        err.print(f"wrote {plot}")
    if json_out:
        print_json(designs_document(designs))
        return
    for table in _tables(designs, T):
        out.print(table)
