"""``msk recover FILE``: turn the journal a crashed ``msk collect``/``msk run``/``msk sweep`` left next to FILE into
the file."""

from __future__ import annotations

import math
from pathlib import Path

import typer

from msk.cli.common import out, print_json


def command(
    file: Path = typer.Argument(..., help="The session, run log or sweep table the crashed command was writing "
                                          "(-o), or its journal FILE.partial."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing FILE with the recovered rows."),
    json_out: bool = typer.Option(False, "--json", help="Print what was recovered as JSON on stdout, nothing else."),
) -> None:
    """Recover a session or run log after a crash (kill -9, a power cut): every row the journal FILE.partial
    holds goes into FILE, marked interrupted (msk.exit_reason); the journal is deleted.  A sweep table's
    journal becomes its sweep/1 file, marked incomplete (msk.complete false; msk sweep --resume also reads
    the journal directly).  Exit 2 when there is nothing to recover.

    \b
    Example: msk recover s.parquet
    """
    from msk.io.recover import recover

    r = recover(file, overwrite=overwrite)
    if json_out:
        print_json({"file": str(r.path), "journal": str(r.journal), "schema": r.schema, "rows": r.rows,
                    "t_first": r.t_first, "t_last": r.t_last, "duration": r.duration, "batches": r.batches,
                    "dropped": r.dropped})
        return
    span = (f", {r.duration:.2f} s of robot time (t = {r.t_first:.3f} .. {r.t_last:.3f} s)"
            if math.isfinite(r.t_first) else "")
    mark = "incomplete" if r.schema.startswith("sweep/") else "interrupted"
    out.print(f"recovered {r.rows} rows{span} into {r.path} (marked {mark})")
    if r.dropped:
        out.print(f"dropped {r.dropped}")
