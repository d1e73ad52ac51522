"""The ``msk`` command line: one thin file per command (parse, call the library, print)."""

from msk.cli.main import app, main

__all__ = ["app", "main"]
