"""Shared CLI plumbing: consoles, JSON output, progress bars that show only on a terminal, the --target can
options.  Text that is not msk's own (messages, paths, notes) goes through :func:`escape`, so that a
``[section]`` in it is printed, not taken for rich markup."""

from __future__ import annotations

import json
import re
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import typer
from rich.console import Console
from rich.markup import escape

from msk.core.jsonsafe import json_safe

__all__ = ["escape", "err", "out", "print_json", "warn", "show_progress", "progress_bar", "can_options"]

#: Human-readable output (tables) goes to stdout; with --json stdout holds only the JSON document.
out = Console(highlight=False)
#: Messages, warnings and progress go to stderr.
err = Console(stderr=True, highlight=False)


def print_json(obj: Any) -> None:
    """Write one JSON document to stdout (the only thing on stdout with --json)."""
    sys.stdout.write(json.dumps(json_safe(obj), indent=2) + "\n")
    sys.stdout.flush()


def warn(message: str) -> None:
    err.print(f"[yellow]warning:[/yellow] {escape(message)}")


def show_progress(json_mode: bool) -> bool:
    """Progress bars only on a terminal and never with --json."""
    return (not json_mode) and err.is_terminal


#: The task fields a column template names, e.g. ``{task.fields[rows]}``.
_FIELD = re.compile(r"\{task\.fields\[(\w+)\]")


@contextmanager
def progress_bar(enabled: bool, description: str, total: float, unit_fields: str = "") -> Iterator[Any]:
    """A rich progress bar on stderr, or a no-op object when ``enabled`` is False.

    ``unit_fields`` is a rich column template such as ``"{task.fields[rows]} rows"``; every field it names
    starts as an empty string, so the bar can be drawn before the first ``update`` sets it.
    Yields an object with ``update(completed=..., **fields)``.
    """
    if not enabled:
        class _Null:
            def update(self, **_: Any) -> None:
                pass

        yield _Null()
        return
    from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeRemainingColumn

    columns = [TextColumn("[bold]{task.description}"), BarColumn(), TaskProgressColumn(), TimeRemainingColumn()]
    if unit_fields:
        columns.append(TextColumn(unit_fields))
    with Progress(*columns, console=err, transient=False) as prog:
        initial = {name: "" for name in _FIELD.findall(unit_fields)}
        task = prog.add_task(description, total=total, **initial)

        class _Bar:
            def update(self, completed: float | None = None, **fields: Any) -> None:
                prog.update(task, completed=completed, **fields)

        yield _Bar()


# ---- --target can options, shared by msk run and msk collect ---------------------------------------------

INTERFACE = typer.Option("virtual", "--interface", help="python-can interface for --target can (socketcan, pcan, "
                                                        "kvaser, virtual, ...).")
CHANNEL = typer.Option(None, "--channel", help="python-can channel for --target can (e.g. can0; virtual: any "
                                               "name, default msk).")
BITRATE = typer.Option(1_000_000, "--bitrate", help="CAN bit rate [bit/s] (--target can).")
EMULATE = typer.Option(False, "--emulate-ecus", help="--target can: emulated ECUs with the simulator's plant on "
                                                     "the same bus (lockstep with simulated time).")
REALTIME = typer.Option(False, "--realtime", help="--emulate-ecus: run against the wall clock instead of lockstep.")
CAN_LOG = typer.Option(None, "--can-log", help="--target can: python-can log of all bus traffic (.blf or .asc; "
                                               "default: next to the output, OUTPUT.blf).")


def can_options(target: str, interface: str, channel: str | None, bitrate: int, emulate: bool, realtime: bool,
                can_log: Any) -> Any:
    """The CanOptions of the command line (None for --target sim, where CAN options are refused)."""
    from msk.core.errors import InputError

    if target not in ("sim", "can"):
        raise InputError(f"--target must be sim or can, got {target!r}")
    if target == "sim":
        if emulate or realtime or channel is not None or can_log is not None:
            raise InputError("--emulate-ecus, --realtime, --channel and --can-log apply to --target can")
        return None
    from msk.core.checks import integer

    integer(bitrate, "--bitrate", lo=10_000, hi=1_000_000)  # classic CAN: 10 kbit/s .. 1 Mbit/s
    from msk.deploy.target import CanOptions

    return CanOptions(interface=interface, channel=channel, bitrate=int(bitrate), emulate_ecus=emulate,
                      realtime=realtime, can_log=str(can_log) if can_log is not None else None)
