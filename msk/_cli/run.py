"""``msk run``: not built yet (see the open issues)."""

from __future__ import annotations

import typer


def command(ctx: typer.Context) -> None:
    """Not built yet in this version of msk."""
    from msk.errors import NotBuiltError

    raise NotBuiltError("msk run is not built yet")
