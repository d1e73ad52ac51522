"""The benchmarks' entry point: msk's own errors as one line, as msk's CLI prints them, instead of a traceback
(``python benchmarks/bench_host.py --robot R`` with a robot that does not load or has no control.toml or
trajectory for the run): an input error exits 2, a fault (a run that ends in one) 1."""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any


def run(main: Callable[[], Any]) -> None:
    """Call a benchmark's ``main()``; exit with its integer result (0 otherwise)."""
    from msk.core.errors import FaultError, MskError

    try:
        code = main()
    except MskError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(1 if isinstance(e, FaultError) else 2)
    sys.exit(code if isinstance(code, int) else 0)
