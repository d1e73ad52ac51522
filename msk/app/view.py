"""``msk view TARGET``: recognise the target (a robot, a session/1 file, a run/1 file), load it with its robot
and build the page (:mod:`msk.report.view`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from msk.core.errors import DataFileError, InputError, MskError
from msk.io.outputs import robot_inputs
from msk.model.robot import Robot, load_robot
from msk.report.view import Page, robot_page, run_page, session_page

ROBOT, SESSION, RUN = "robot", "session", "run"


@dataclass
class ViewTarget:
    """What ``msk view`` was given: its kind, the file (None for a robot given by name), the robot."""

    kind: str
    path: Path | None
    robot: Robot

    def inputs(self) -> list[tuple[str, Path]]:
        """The files the view reads (no output may be one of them)."""
        items = robot_inputs(self.robot, everything=False)
        if self.path is not None:
            items.append(("TARGET", self.path))
        return items


def classify(target: str) -> str:
    """``run`` or ``session`` for a Parquet file of that schema, ``robot`` for anything else (a shipped name,
    a robot.toml, a directory holding one).  DataFileError for a Parquet file of another kind."""
    from msk.io.parquet import read_metadata

    p = Path(target)
    if not p.is_file() or p.suffix.lower() == ".toml":
        return ROBOT
    with p.open("rb") as f:
        head = f.read(4)
    if head != b"PAR1":
        return ROBOT  # load_robot says what is wrong with it
    schema = read_metadata(p).get("msk.schema", "")
    if schema.startswith("session/"):
        return SESSION
    if schema.startswith("run/"):
        return RUN
    raise DataFileError(p, f"schema {schema or 'none'!r}: msk view shows a robot, a session/1 file or a run/1 "
                           "file")


def _robot_of(path: Path, name: str, robot: str | None) -> Robot:
    if robot is not None:
        return load_robot(robot)
    if not name:
        raise DataFileError(path, "names no robot (metadata msk.robot): give its robot.toml with --robot")
    try:
        return load_robot(name)
    except MskError:
        raise InputError(f"{path} was recorded with robot {name!r}, which msk does not ship: give its "
                         "robot.toml with --robot") from None


def open_target(target: str, robot: str | None = None) -> ViewTarget:
    """Load what ``msk view TARGET [--robot R]`` shows (every check before any page is built)."""
    kind = classify(target)
    if kind == ROBOT:
        if robot is not None:
            raise InputError("--robot is for a session or run file; a robot is given as the TARGET itself")
        return ViewTarget(ROBOT, None, load_robot(target))
    from msk.io.parquet import read_metadata

    p = Path(target)
    r = _robot_of(p, read_metadata(p).get("msk.robot", ""), robot)
    return ViewTarget(kind, p, r)


def build_view(vt: ViewTarget, fps: float | None = None, decimate: int | None = None) -> Page:
    """The page of a loaded target."""
    if vt.kind == ROBOT:
        if fps is not None or decimate is not None:
            raise InputError("--fps and --decimate set a replay; a robot view has none (it has joint sliders)")
        return robot_page(vt.robot)
    assert vt.path is not None
    if vt.kind == SESSION:
        from msk.io.session import read_session

        return session_page(read_session(vt.path, vt.robot), vt.robot, fps, decimate)
    from msk.io.runlog import read_run_log

    log = read_run_log(vt.path)
    if log.robot and log.robot != vt.robot.name:
        raise DataFileError(vt.path, f"a run of robot {log.robot!r}, not of {vt.robot.name!r} (--robot)")
    return run_page(log, vt.robot, fps, decimate)


def write_run_views(runs: list[object], out_dir: Path) -> dict[str, str]:
    """``msk report -o DIR``: the view of each run (a :class:`msk.report.artifacts.AnalysedRun`) written as
    ``DIR/view-LABEL.html``.  Returns per run label the page's file name, or, where the run's robot is not
    one msk can load by the name its log records (or the log does not fit the robot of that name), ``""``
    (the report says there is no view)."""
    import re

    from msk.report.view import write_page

    pages: dict[str, str] = {}
    for run in runs:
        log = run.log  # type: ignore[attr-defined]
        label = run.label  # type: ignore[attr-defined]
        try:
            page = run_page(log, load_robot(log.robot))
        except (MskError, OSError):  # not a robot msk ships, or a copy of one with other joints or muscles
            pages[label] = ""
            continue
        name = "view-" + (re.sub(r"[^A-Za-z0-9_-]+", "-", label).strip("-").lower() or "run") + ".html"
        write_page(out_dir / name, page)
        pages[label] = name
    return pages
