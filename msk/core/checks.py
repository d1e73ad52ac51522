"""Shared checks of numbers, names and files that enter msk (from a file or a command-line option).

Every check raises an :class:`~msk.core.errors.InputError` (exit 2) whose message names the field, so that
readers do not need their own copies::

    from msk.core import checks
    dt = checks.positive(cfg.duration, "--duration")
    text = checks.read_text_file(path)          # binary / non-UTF-8 / unreadable -> DataFileError
    hint = checks.close_match("spindle_radiuss", known)   # " (did you mean 'spindle_radius'?)"
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from msk.core.errors import DataFileError, InputError

__all__ = ["finite", "positive", "nonneg", "in_range", "integer", "read_text_file", "close_match",
           "unknown_keys", "human_bytes", "size_guard", "SIZE_LIMIT_BYTES", "SIZE_LIMIT_ROWS"]

#: A job whose output would exceed this many bytes needs --yes (about 2 GB: far beyond any real session).
SIZE_LIMIT_BYTES = 2e9
#: ... or this many rows (a 20 000 s run at 200 Hz is 4e6 rows).
SIZE_LIMIT_ROWS = 5e7


def _number(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        try:
            import numpy as np

            if isinstance(value, np.integer | np.floating):
                return float(value)
        except ImportError:  # pragma: no cover
            pass
        raise InputError(f"{name} must be a number, got {value!r}")
    try:
        return float(value)
    except OverflowError:  # an int too large for a float
        raise InputError(f"{name} must be a finite number, got {value}") from None


def finite(value: Any, name: str) -> float:
    """``value`` as a float; refuses NaN, +-inf and non-numbers, naming ``name``."""
    v = _number(value, name)
    if not math.isfinite(v):
        raise InputError(f"{name} must be a finite number, got {v}")
    return v


def positive(value: Any, name: str) -> float:
    """A finite number > 0."""
    v = finite(value, name)
    if v <= 0:
        raise InputError(f"{name} must be positive, got {v:g}")
    return v


def nonneg(value: Any, name: str) -> float:
    """A finite number >= 0."""
    v = finite(value, name)
    if v < 0:
        raise InputError(f"{name} must not be negative, got {v:g}")
    return v


def in_range(value: Any, name: str, lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False,
             unit: str = "") -> float:
    """A finite number in [lo, hi] (an open end with ``lo_open``/``hi_open``)."""
    v = finite(value, name)
    bad = (v <= lo if lo_open else v < lo) or (v >= hi if hi_open else v > hi)
    if bad:
        u = f" {unit}" if unit else ""
        interval = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
        raise InputError(f"{name} must be in {interval}{u}, got {v:g}{u}")
    return v


def integer(value: Any, name: str, lo: int | None = None, hi: int | None = None) -> int:
    """An integer (not a bool) in [lo, hi]."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(f"{name} must be an integer, got {value!r}")
    if lo is not None and value < lo:
        raise InputError(f"{name} must be at least {lo}, got {value}")
    if hi is not None and value > hi:
        raise InputError(f"{name} must be at most {hi}, got {value}")
    return int(value)


def read_text_file(path: str | Path, error: Callable[[Path, str], Exception] | None = None) -> str:
    """The UTF-8 text of ``path``; a binary or non-UTF-8 file, a directory or an unreadable file raises
    ``error(path, problem)`` (default :class:`DataFileError`), never UnicodeDecodeError/OSError."""
    p = Path(path)
    make = error or (lambda pp, problem: DataFileError(pp, problem))
    try:
        data = p.read_bytes()
    except IsADirectoryError:
        raise make(p, "is a directory, not a file") from None
    except FileNotFoundError:
        raise make(p, "file not found") from None
    except OSError as e:
        raise make(p, f"cannot read: {e.strerror or e}") from None
    if b"\x00" in data[:8192]:
        raise make(p, "a binary file, not a text file (it holds NUL bytes)")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise make(p, f"not a UTF-8 text file (byte 0x{data[e.start]:02x} at offset {e.start}); "
                      "is it a binary file?") from None


def close_match(name: str, choices: Iterable[str]) -> str:
    """``" (did you mean 'X'?)"`` for the closest of ``choices``, or ``""``."""
    hits = difflib.get_close_matches(str(name), [str(c) for c in choices], n=1, cutoff=0.6)
    return f" (did you mean {hits[0]!r}?)" if hits else ""


def unknown_keys(table: dict[str, Any], known: Iterable[str], where: str) -> str | None:
    """A message naming the keys of ``table`` outside ``known`` (with a close match), or None."""
    known = list(known)
    bad = [k for k in table if k not in known]
    if not bad:
        return None
    k = bad[0]
    fld = f"{where}.{k}" if where else k
    more = f" (and {', '.join(map(str, bad[1:]))})" if len(bad) > 1 else ""
    return (f"unknown key {fld!r}{close_match(k, known)}{more}; valid here: {', '.join(known)}")


def human_bytes(n: float) -> str:
    """``"~4 TB"`` style size."""
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= size:
            return f"~{n / size:.3g} {unit}"
    return f"~{n:.0f} B"


def size_guard(what: str, rows: float, bytes_per_row: float, yes: bool = False) -> None:
    """Refuse a job that would produce ``rows`` rows of ``bytes_per_row`` bytes when that is absurd
    (over :data:`SIZE_LIMIT_ROWS` rows or :data:`SIZE_LIMIT_BYTES` bytes), unless ``yes``."""
    if yes:
        return
    total = rows * bytes_per_row
    if rows > SIZE_LIMIT_ROWS or total > SIZE_LIMIT_BYTES:
        raise InputError(f"{what} would record {rows:.3g} rows ({human_bytes(total)}); refused; "
                         "pass --yes to run anyway")


def output_path(path: str | Path, option: str, suffixes: Iterable[str] | None = None) -> Path:
    """An output file ``path`` of ``option``: its directory exists, it is not a directory and (with
    ``suffixes``, e.g. ``(".png", ".svg")``) its extension is one of them.  Checked before any work."""
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{option} {p}: is a directory")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"{option} {p}: the directory {parent} does not exist")
    if suffixes is not None:
        allowed = sorted({s.lower() for s in suffixes})
        if p.suffix.lower() not in allowed:
            raise InputError(f"{option} {p}: unknown file type {p.suffix or '(none)'!r}; "
                             f"use one of {', '.join(allowed)}")
    return p
