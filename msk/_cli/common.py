"""Shared CLI plumbing: consoles, JSON output, progress bars that show only on a terminal."""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from rich.console import Console

#: Human-readable output (tables) goes to stdout; with --json stdout holds only the JSON document.
out = Console(highlight=False)
#: Messages, warnings and progress go to stderr.
err = Console(stderr=True, highlight=False)


def _clean(obj: Any) -> Any:
    """Make an object JSON-safe: numpy scalars/arrays to Python, NaN/inf to null."""
    try:
        import numpy as np
    except ImportError:  # pragma: no cover
        np = None  # type: ignore[assignment]
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if np is not None and isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if np is not None and isinstance(obj, np.generic):
        return _clean(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def print_json(obj: Any) -> None:
    """Write one JSON document to stdout (the only thing on stdout with --json)."""
    sys.stdout.write(json.dumps(_clean(obj), indent=2) + "\n")
    sys.stdout.flush()


def warn(message: str) -> None:
    err.print(f"[yellow]warning:[/yellow] {message}")


def show_progress(json_mode: bool) -> bool:
    """Progress bars only on a terminal and never with --json."""
    return (not json_mode) and err.is_terminal


@contextmanager
def progress_bar(enabled: bool, description: str, total: float, unit_fields: str = "") -> Iterator[Any]:
    """A rich progress bar on stderr, or a no-op object when ``enabled`` is False.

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
        task = prog.add_task(description, total=total)

        class _Bar:
            def update(self, completed: float | None = None, **fields: Any) -> None:
                prog.update(task, completed=completed, **fields)

        yield _Bar()
