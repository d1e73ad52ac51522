"""``python -m msk.cli``: the msk command line."""

from msk.cli.main import app

app()
