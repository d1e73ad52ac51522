"""Small array helpers shared across msk: arrays that cross an API boundary are read-only."""

from __future__ import annotations

from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

_A = TypeVar("_A", bound=np.ndarray)


def frozen(a: _A) -> _A:
    """Mark ``a`` read-only and return it (no copy)."""
    a.setflags(write=False)
    return a


def readonly(a: Any, dtype: type = float) -> NDArray[Any]:
    """A read-only copy of ``a`` as an array of ``dtype``."""
    return frozen(np.array(a, dtype=dtype))
