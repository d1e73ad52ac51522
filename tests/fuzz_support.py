"""Shared pieces of the property-based fuzz suite (tests/fuzz/): hypothesis strategies that know msk's file
formats and mutate valid documents, and the CLI contract every mutated input must keep.

The contract (docs/contracts.md, "Exit codes"): ``msk`` exits 0, 1 or 2; never prints a traceback; never
writes NaN/inf into an output file; never changes an input file.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import json
import math
import re
import shutil
import tempfile
import tomllib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import hypothesis.strategies as st
import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, settings

ROOT = Path(__file__).resolve().parents[1]
SPHERE5 = ROOT / "robots" / "sphere5"
HOPPER2 = ROOT / "tests" / "data" / "hopper2"
ANTHROB = ROOT / "robots" / "anthrob"

#: Examples per property in the fast suite, and the factor under ``-m slow``.
FAST_EXAMPLES = 15
SLOW_FACTOR = 10
_COMMON = dict(deadline=None, derandomize=False, print_blob=True,
               suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                      HealthCheck.data_too_large, HealthCheck.filter_too_much])
settings.register_profile("msk-fuzz-fast", max_examples=FAST_EXAMPLES, **_COMMON)
settings.register_profile("msk-fuzz-slow", max_examples=FAST_EXAMPLES * SLOW_FACTOR, **_COMMON)


def fuzz_pair(n: int, **strategies: Any) -> Callable[[Callable[..., None]], tuple[Any, Any]]:
    """Turn a property into two tests: a fast one (``n`` examples) and a ``slow`` one (``SLOW_FACTOR * n``)."""
    from hypothesis import given

    def deco(fn: Callable[..., None]) -> tuple[Any, Any]:
        fast = settings(settings.get_profile("msk-fuzz-fast"), max_examples=n)(given(**strategies)(fn))
        slow = settings(settings.get_profile("msk-fuzz-slow"), max_examples=n * SLOW_FACTOR)(
            given(**strategies)(fn))
        return fast, pytest.mark.slow(slow)

    return deco


# ------------------------------------------------------------------------------------------ the contract
def tree_hashes(paths: list[Path]) -> dict[str, str]:
    out: dict[str, str] = {}
    for p in paths:
        files = [p] if p.is_file() else sorted(q for q in p.rglob("*") if q.is_file()) if p.is_dir() else []
        for f in files:
            out[str(f)] = hashlib.sha256(f.read_bytes()).hexdigest()
    return out


def _nonfinite_in(obj: Any) -> bool:
    if isinstance(obj, float):
        return not math.isfinite(obj)
    if isinstance(obj, dict):
        return any(_nonfinite_in(v) for v in obj.values())
    if isinstance(obj, list | tuple):
        return any(_nonfinite_in(v) for v in obj)
    return False


def assert_no_nan_in_output(path: Path) -> None:
    """An output file msk wrote holds no NaN or inf (Parquet columns, TOML, JSON, C header, DBC)."""
    suffix = path.suffix.lower()
    if suffix == ".parquet":
        import pyarrow.parquet as pq

        table = pq.read_table(str(path))
        for name in table.column_names:
            col = table.column(name).to_numpy(zero_copy_only=False)
            if col.dtype.kind == "f":
                assert np.isfinite(col).all(), f"{path}: non-finite values in column {name}"
    elif suffix == ".toml":
        assert not _nonfinite_in(tomllib.loads(path.read_text())), f"{path}: NaN/inf in the TOML"
    elif suffix == ".json":
        json.loads(path.read_text(), parse_constant=lambda c: pytest.fail(f"{path}: {c} in the JSON"))
    elif suffix in (".h", ".dbc", ".md", ".html"):
        text = path.read_text()
        assert not re.search(r"(?<![A-Za-z_])(nan|inf)f?(?![A-Za-z_])", text.replace("info", "")), \
            f"{path}: nan/inf in the text"


def check_cli(run_msk: Callable[..., tuple[int, str, str]], args: list[str], inputs: list[Path],
              workdir: Path) -> tuple[int, str, str]:
    """Run ``msk ARGS`` in-process and assert the CLI contract (see module docstring)."""
    before = tree_hashes(inputs)
    existing = {p for p in workdir.rglob("*") if p.is_file()}
    code, out, err = run_msk(*[str(a) for a in args])
    assert code in (0, 1, 2), f"msk {' '.join(map(str, args))}: exit {code}\n{err[-2000:]}"
    assert "Traceback" not in out + err, f"msk {' '.join(map(str, args))}: traceback\n{err[-3000:]}"
    assert tree_hashes(inputs) == before, f"msk {' '.join(map(str, args))}: an input file changed"
    if code == 2:
        assert err.strip(), "exit 2 without a message"
    if "--json" in args and code == 0 and out.strip():
        json.loads(out, parse_constant=lambda c: pytest.fail(f"--json output holds {c}"))
    for p in workdir.rglob("*"):
        if p.is_file() and p not in existing and p not in {Path(k) for k in before}:
            assert_no_nan_in_output(p)
    return code, out, err


@contextlib.contextmanager
def scratch() -> Iterator[Path]:
    """A temporary working directory for one example: entered, then left before it is removed (hypothesis
    resolves paths between examples and needs a cwd that exists)."""
    with tempfile.TemporaryDirectory() as t, contextlib.chdir(t):
        yield Path(t)


def copy_dir(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("*.png"))
    return dst


# ------------------------------------------------------------------------------------------ strategies
#: Values that replace a field: wrong types, non-finite and absurd numbers.
BAD_VALUES = [float("nan"), float("inf"), float("-inf"), 1e300, -1e300, -1, 0, 0.0, -0.0, 1e-300, 10**30,
              "x", "", "nan", True, [], {}, [float("nan")] * 3, [1, 2], "\u00fc\u0000"]


def _paths(doc: Any, prefix: tuple = ()) -> list[tuple]:
    out: list[tuple] = []
    if isinstance(doc, dict):
        for k, v in doc.items():
            out.append(prefix + (k,))
            out += _paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out.append(prefix + (i,))
            out += _paths(v, prefix + (i,))
    return out


def _parent(doc: Any, path: tuple) -> Any:
    for k in path[:-1]:
        doc = doc[k]
    return doc


@st.composite
def mutated_toml(draw: st.DrawFn, text: str) -> bytes:
    """A TOML document (``text``) with one mutation: a field dropped, replaced by a bad value, an unknown
    key added next to it, a key misspelt; or the file as binary garbage, truncated, or with invalid UTF-8."""
    whole = draw(st.sampled_from(["field"] * 8 + ["garbage", "truncate", "bad_utf8", "nul"]))
    if whole == "garbage":
        return draw(st.binary(min_size=1, max_size=300))
    if whole == "truncate":
        cut = draw(st.integers(0, max(0, len(text) - 1)))
        return text[:cut].encode()
    if whole == "bad_utf8":
        cut = draw(st.integers(0, len(text)))
        return text[:cut].encode() + b"\xff\xfe\x9c" + text[cut:].encode()
    if whole == "nul":
        return text.encode() + b"\x00\x00"
    doc = tomllib.loads(text)
    paths = _paths(doc)
    path = draw(st.sampled_from(paths))
    op = draw(st.sampled_from(["drop", "value", "value", "value", "unknown", "typo"]))
    doc = copy.deepcopy(doc)
    parent = _parent(doc, path)
    key = path[-1]
    if op == "drop":
        del parent[key]
    elif op == "value":
        parent[key] = copy.deepcopy(draw(st.sampled_from(BAD_VALUES)))
    elif op == "unknown":
        target = parent if isinstance(parent, dict) else doc
        target[draw(st.sampled_from(["bogus", "zzz", "Periods", "name2"]))] = 1
    elif op == "typo" and isinstance(parent, dict):
        parent[str(key) + draw(st.sampled_from(["s", "_", "x"]))] = parent.pop(key)
    try:
        return tomli_w.dumps(_tomlable(doc)).encode()
    except (TypeError, ValueError):  # an un-TOML-able combination (e.g. a nested mixed array): write garbage
        return draw(st.binary(min_size=1, max_size=50))


def _tomlable(doc: Any) -> Any:
    if isinstance(doc, dict):
        return {str(k): _tomlable(v) for k, v in doc.items()}
    if isinstance(doc, list):
        return [_tomlable(v) for v in doc]
    if isinstance(doc, str):
        return doc.replace("\x00", "")
    return doc


#: Numeric XML attributes of the skeleton formats and the values that replace them.
XML_ATTRS = ("mass", "diaginertia", "pos", "axis", "range", "gravity", "value", "ixx", "iyy", "izz", "xyz")
XML_VALUES = ["nan", "-1", "0", "abc", "1e300", "0 0 0", "inf inf inf", "1 1 100", "-3 -3 -3", "0.05 -2.0", ""]


@st.composite
def mutated_xml(draw: st.DrawFn, text: str) -> bytes:
    """A skeleton file with one numeric attribute replaced, or truncated, or garbage."""
    kind = draw(st.sampled_from(["attr"] * 6 + ["truncate", "garbage"]))
    if kind == "garbage":
        return draw(st.binary(min_size=1, max_size=200))
    if kind == "truncate":
        return text[:draw(st.integers(0, len(text) - 1))].encode()
    spots = [m for a in XML_ATTRS for m in re.finditer(rf'\b{a}="([^"]*)"', text)]
    m = draw(st.sampled_from(spots))
    val = draw(st.sampled_from(XML_VALUES))
    return (text[:m.start(1)] + val + text[m.end(1):]).encode()


@st.composite
def mutated_parquet(draw: st.DrawFn, source: Path, quaternion_prefix: str = "q.ball") -> bytes:
    """A Parquet log (session or run log) with one mutation of its rows, columns or metadata, or its bytes."""
    import io

    import pyarrow as pa
    import pyarrow.parquet as pq

    raw = source.read_bytes()
    kind = draw(st.sampled_from(["rows", "rows", "column", "metadata", "metadata", "bytes"]))
    if kind == "bytes":
        how = draw(st.sampled_from(["truncate", "garbage", "flip"]))
        if how == "truncate":
            return raw[:draw(st.integers(0, len(raw) - 1))]
        if how == "garbage":
            return draw(st.binary(min_size=1, max_size=300))
        i = draw(st.integers(4, len(raw) - 5))
        return raw[:i] + bytes([raw[i] ^ 0xFF]) + raw[i + 1:]
    table = pq.read_table(io.BytesIO(raw))
    meta = dict(table.schema.metadata or {})
    df = table.to_pandas()
    if kind == "rows":
        how = draw(st.sampled_from(["nan", "inf", "zero_quat", "dup", "reverse", "const_t", "empty", "scale_q",
                                    "one"]))
        if how in ("nan", "inf"):
            col = draw(st.sampled_from(list(df.columns)))
            row = draw(st.integers(0, len(df) - 1))
            df.loc[row, col] = np.nan if how == "nan" else np.inf
        elif how == "zero_quat":
            for c in "wxyz":
                if f"{quaternion_prefix}.{c}" in df:
                    df[f"{quaternion_prefix}.{c}"] = 0.0
        elif how == "scale_q":
            if f"{quaternion_prefix}.w" in df:
                df[f"{quaternion_prefix}.w"] *= 100.0
        elif how == "dup":
            df = df.loc[df.index.repeat(2)].reset_index(drop=True)
        elif how == "reverse":
            df["t"] = df["t"].to_numpy()[::-1]
        elif how == "const_t":
            df["t"] = 0.0
        elif how == "empty":
            df = df.iloc[:0]
        elif how == "one":
            df = df.iloc[:1]
    elif kind == "column":
        df = df.drop(columns=[draw(st.sampled_from(list(df.columns)))])
    out = pa.Table.from_pandas(df, preserve_index=False)
    if kind == "metadata":
        keys = [k for k in meta if not k.startswith(b"ARROW:") and k != b"pandas"]
        key = draw(st.sampled_from(keys))
        how = draw(st.sampled_from(["drop", "garbage", "nan", "abc", "json", "empty"]))
        if how == "drop":
            del meta[key]
        else:
            meta[key] = {"garbage": b"\xff\xfe\x00", "nan": b"nan", "abc": b"abc", "json": b"{not json",
                         "empty": b""}[how]
    out = out.replace_schema_metadata({k: v for k, v in meta.items() if k != b"pandas"})
    buf = io.BytesIO()
    pq.write_table(out, buf)
    return buf.getvalue()


#: Option values of the CLI fuzz (strings as typed on a command line).
OPTION_VALUES = ["nan", "inf", "-inf", "-1", "0", "1e-300", "0.001", "0.05", "1e9", "1e300", "abc", "",
                 "99999999999999999999"]
