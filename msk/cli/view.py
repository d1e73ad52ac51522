"""``msk view TARGET -o view.html``: a self-contained 3-D page of a robot, a session or a run."""

from __future__ import annotations

from pathlib import Path

import typer

from msk.cli.common import escape, out, print_json

_TARGET = typer.Argument(..., metavar="TARGET", show_default=False,
                         help="A robot (shipped name or robot.toml), a session/1 file (msk collect) or a run/1 "
                              "file (msk run); recognised by its content.")


def command(
    target: str = _TARGET,
    output: Path | None = typer.Option(None, "-o", "--output",
                                       help="HTML page to write (default: msk-view-NAME.html, never replacing "
                                            "a file)."),
    robot: str | None = typer.Option(None, "--robot", "-r",
                                     help="The robot of a session or run file (default: the one its metadata "
                                          "names; needed for a robot msk does not ship)."),
    fps: float | None = typer.Option(None, "--fps", help="Replay frames per second of robot time (default 25; "
                                                         "a long file gets fewer, at most 3000 frames)."),
    decimate: int | None = typer.Option(None, "--decimate", help="Replay every K-th row of the file instead "
                                                                 "of --fps."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing -o file."),
    json_out: bool = typer.Option(False, "--json", help="Print a JSON summary on stdout and nothing else."),
) -> None:
    """Write one HTML page that shows a robot, a session or a run in 3-D; it opens offline, from file://.

    A robot: the skeleton at its neutral pose with its frames, every muscle path (as the simulator computes
    it), the wrap obstacles and the joint ranges, and a slider per joint degree of freedom.  A session: a
    replay and the cloud of covered poses.  A run: a replay at the measured pose, a ghost at the reference,
    muscles coloured by force, events on the time bar.  view.html#t=SECONDS opens paused at that time.

    \b
    Examples:

      msk view anthrob -o anthrob.html

      msk view dsc.parquet -o dsc.html

      msk view session.parquet --robot path/to/robot.toml --fps 10 -o session.html
    """
    from msk.app.view import build_view, open_target
    from msk.io.outputs import check_outputs, fresh_name
    from msk.report.view import write_page

    vt = open_target(target, robot)
    if output is None:
        stem = vt.path.stem if vt.path is not None else vt.robot.name
        output = fresh_name(Path(f"msk-view-{stem}.html"))
    check_outputs([("-o", output)], vt.inputs(), overwrite, recordings=["-o"])
    page = build_view(vt, fps, decimate)
    path = write_page(output, page)
    size = path.stat().st_size
    if json_out:
        print_json({"output": str(path), "kind": page.kind, "frames": page.frames, "decimate": page.decimate,
                    "bytes": size, "robot": vt.robot.name})
        return
    what = (f"{page.frames} slider poses" if page.kind == "robot"
            else f"{page.frames} frames, every {page.decimate}th row")
    out.print(f"wrote {escape(str(path))} ({page.kind} view of {escape(vt.robot.name)}, {what}, "
              f"{size / 1e6:.1f} MB)")
