"""Field checks shared by the TOML readers of msk.io (control.toml, gains.toml): one rule for a number and
one message for an unknown name, so every file reports a bad field the same way.

    x = check_number(val, "periods.ecu", fail, positive=True)   # fail(field, problem) -> the error to raise
    unknown_name("section", "[backsteping]", "backsteping", ["backstepping", ...], brackets=True)
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable, Iterable
from typing import Any

#: ``fail(field, problem)`` returns the exception to raise (it names the file; the checks name the field).
Fail = Callable[[str, str], Exception]


def check_number(val: Any, fld: str, fail: Fail, *, positive: bool = False, nonneg: bool = False,
                 nonzero: bool = False, negative: bool = False) -> float:
    """``val`` as a finite float, else ``fail(fld, problem)`` is raised (booleans are not numbers)."""
    if isinstance(val, bool) or not isinstance(val, int | float):
        raise fail(fld, f"expected a number, got {type(val).__name__} {val!r}")
    x = float(val)
    if not math.isfinite(x):
        raise fail(fld, f"must be finite, got {x}")
    if positive and x <= 0:
        raise fail(fld, f"must be positive, got {x}")
    if nonneg and x < 0:
        raise fail(fld, f"must not be negative, got {x}")
    if negative and x >= 0:
        raise fail(fld, f"must be negative, got {x}")
    if nonzero and x == 0:
        raise fail(fld, "must not be zero")
    return x


def close_match(name: str, valid: Iterable[str]) -> str | None:
    """The valid name closest to ``name`` (difflib), or None when nothing is close."""
    got = difflib.get_close_matches(name, list(valid), n=1, cutoff=0.6)
    return got[0] if got else None


def unknown_name(kind: str, shown: str, name: str, valid: Iterable[str], *, prefix: str = "",
                 brackets: bool = False) -> str:
    """``"unknown section [backsteping]; did you mean [backstepping]? valid: ..."``.

    ``shown`` is how the offending entry is printed (its dotted key); ``name`` its last part, matched against
    ``valid``; ``prefix`` is put before a suggestion and every valid name (``adaptive.``), ``brackets`` writes
    them as ``[section]``.
    """
    names = list(valid)

    def fmt(n: str) -> str:
        return f"[{prefix}{n}]" if brackets else f"{prefix}{n}"

    match = close_match(name, names)
    hint = f"; did you mean {fmt(match)}?" if match else ";"
    return f"unknown {kind} {shown}{hint} valid: {', '.join(fmt(n) for n in names) or '(none)'}"
