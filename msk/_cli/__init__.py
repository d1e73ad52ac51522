"""Command modules of the ``msk`` CLI: one file per command, each thin (parse, call the library, print)."""
