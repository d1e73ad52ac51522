"""msk.core.jsonsafe: the one JSON sanitiser (CLI --json, report.json, metadata.json, run summaries)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from msk.core.jsonsafe import json_safe


def test_numpy_paths_and_non_finite_become_strict_json():
    doc = {"a": np.float64(1.5), "b": np.arange(3), "c": [float("nan"), np.float32(np.inf), -float("inf")],
           "d": (1, np.int64(2)), 3: Path("x/y"), "e": {"f": np.bool_(True), "g": None, "h": "s"}}
    out = json_safe(doc)
    assert out == {"a": 1.5, "b": [0, 1, 2], "c": [None, None, None], "d": [1, 2], "3": "x/y",
                   "e": {"f": True, "g": None, "h": "s"}}
    text = json.dumps(out, allow_nan=False)        # strict JSON: raises on any NaN left
    assert json.loads(text) == out
    assert type(out["a"]) is float and type(out["d"][1]) is int


def test_every_writer_uses_it():
    """No module keeps its own copy (there were three)."""
    root = Path(__file__).resolve().parents[2] / "msk"
    for path in root.rglob("*.py"):
        text = path.read_text()
        for old in ("def _clean(", "def _json_safe(", "def _jsonable("):
            assert old not in text, f"{path}: {old}"
