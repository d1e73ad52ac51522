"""The bottom layer: the exception family, read-only array helpers, the deferred Ctrl-C/SIGTERM handling."""

from msk.core.errors import MskError

__all__ = ["MskError"]
