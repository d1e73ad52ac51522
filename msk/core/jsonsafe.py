"""One JSON sanitiser for every document msk writes (``--json`` output, report.json, a model's
metadata.json, a run log's controller summary).

    json.dumps(json_safe({"k": np.float64(1.0), "x": np.arange(3), "bad": float("nan"), "p": Path("a")}))
    # {"k": 1.0, "x": [0, 1, 2], "bad": null, "p": "a"}
"""

from __future__ import annotations

import math
from pathlib import PurePath
from typing import Any

import numpy as np

__all__ = ["json_safe"]


def json_safe(obj: Any) -> Any:
    """``obj`` with numpy scalars and arrays as Python numbers and lists, tuples as lists, dict keys as
    strings, paths as strings and NaN/inf as ``None`` (strict JSON has no NaN), recursively."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, np.generic):
        return json_safe(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, PurePath):
        return str(obj)
    return obj
