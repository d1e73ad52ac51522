"""Targeted mutation testing of msk's laws: does a changed sign, gain or term fail a fast test?

    python benchmarks/mutation.py [--module M ...] [--tests T ...] [--max-per-module N] [--seed S] [--list]

Each mutant is ONE textual change to one file, found on the AST of the functions that implement a law:

* ``sign``   a ``+`` made ``-`` or a ``-`` made ``+`` (binary), or a unary minus dropped;
* ``drop``   the right-hand term of a ``+``/``-`` dropped (``a + b`` -> ``a``);
* ``const``  a non-zero numeric constant doubled (``0.5`` -> ``1.0``);
* ``scale``  a product halved (``Kd * r`` -> ``0.5 * (Kd * r)``; not a product compared with 0, where
  that cannot change anything);
* ``swap``   the operands of a ``-`` or ``/`` swapped (``a / b`` -> ``b / a``).

Not mutated: docstrings, index and slice expressions, shapes (tuples), ``range()`` arguments, string
formatting and the bodies of input-validation guards (an ``if`` whose body only raises) -- a mutant there
changes no law.  The change is applied to a temporary COPY of the repository (the real files are never
touched, also on Ctrl-C); the mapped fast test files then run by ``pytest.main`` with ``-x`` in a child
forked from this process (which imported the tests' third-party modules once), msk imported from the copy
(its bytecode cached apart, the mutated file's always recompiled).  A mutant of a numba file runs with a
fresh numba cache directory (numba's cache does not see that a compiled caller inlined a changed callee);
the others share a cache warmed by the baseline run.  Killed = the tests fail (or time out).  Prints the
score per module, the survivors (file:line, operator, original -> mutant) and the total time.

``--module`` takes a path (``msk/model/friction.py``) or a short name (``friction``); ``--tests`` replaces
the mapped test files, ``--function`` the mapped functions.  ``--max-per-module`` caps the mutants per
module (a seeded random sample, ``--seed``); 0 = all.  ``--list`` prints the mutants without running
them.  ``--json`` writes the results; ``--rerun JSON`` runs only that file's survivors again (after new
tests: killed mutants stay killed, as the tests that killed them are still there).
"""

from __future__ import annotations

import argparse
import ast
import importlib.util
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: module -> (test files, functions to mutate or None for every function in the module)
TARGETS: dict[str, tuple[list[str], list[str] | None]] = {
    "msk/model/friction.py": (["tests/model/test_friction.py"], None),
    "msk/model/spring.py": (["tests/model/test_spring.py"], None),
    "msk/model/actuator.py": (["tests/model/test_actuator.py"], None),
    "msk/model/actuator_dynamics.py": (["tests/model/test_actuator_dynamics.py", "tests/model/test_actuator.py"],
                                       None),
    "msk/model/quaternion.py": (["tests/model/test_quaternion.py"], None),
    # the skeleton's math, not its bookkeeping (joint tables, frame names)
    "msk/model/skeleton.py": (["tests/model/test_skeleton.py"],
                              ["normalize", "total_mass", "mass_matrix", "coriolis", "coriolis_matrix", "gravity",
                               "inverse_dynamics", "forward_dynamics", "integrate", "difference", "A", "error",
                               "error_fixed", "_error", "angle_errors", "frame_placement", "point_in_base"]),
    "msk/ecu/low_level.py": (["tests/ecu/test_low_level.py"], None),
    "msk/ecu/dsc_ecu.py": (["tests/ecu/test_dsc_ecu.py"], None),
    "msk/control/cmv.py": (["tests/control/test_cmv.py"], None),
    "msk/control/cfc.py": (["tests/control/test_cfc.py"], None),
    "msk/control/cmp.py": (["tests/control/test_cmp.py"], None),
    "msk/control/backstepping.py": (["tests/control/test_backstepping.py"], None),
    "msk/control/dsc.py": (["tests/control/test_dsc.py", "tests/control/test_backstepping.py",
                             "tests/control/test_adaptive.py"], None),
    "msk/control/adaptive.py": (["tests/control/test_adaptive.py"], None),
    "msk/control/rbf.py": (["tests/control/test_rbf.py"], None),
    "msk/control/observer.py": (["tests/control/test_observer.py"], None),
    "msk/control/force_design.py": (["tests/control/test_force_design.py"], None),
    "msk/sim/kernels.py": (["tests/sim/test_kernels.py"], ["_stribeck", "plant_forces"]),
    "msk/sim/sensors.py": (["tests/sim/test_sensors.py"], None),
}


@dataclass
class Mutant:
    module: str
    line: int
    op: str
    original: str
    mutated: str
    start: int      # byte offsets of the replaced segment in the source
    end: int
    status: str = ""  # killed / survived / timeout / error


def _offsets(src: bytes) -> list[int]:
    """Byte offset of the start of each line (1-based line numbers index it directly)."""
    offs = [0, 0]
    for line in src.splitlines(keepends=True):
        offs.append(offs[-1] + len(line))
    return offs


def _is_number(node: ast.AST) -> bool:
    return isinstance(node, ast.Constant) and type(node.value) in (int, float) and node.value != 0


class _Finder(ast.NodeVisitor):
    """Collects the mutation sites of the selected functions (see the module docstring)."""

    def __init__(self, module: str, src: bytes, functions: list[str] | None) -> None:
        self.module, self.src, self.functions = module, src, functions
        self.offs = _offsets(src)
        self.found: list[Mutant] = []
        self._depth = 0          # inside a selected function
        self._sign_only: set[int] = set()   # products compared with 0: halving them cannot change anything

    def _seg(self, node: ast.AST) -> tuple[int, int, str]:
        s = self.offs[node.lineno] + node.col_offset  # type: ignore[attr-defined]
        e = self.offs[node.end_lineno] + node.end_col_offset  # type: ignore[attr-defined]
        return s, e, self.src[s:e].decode()

    def _add(self, node: ast.AST, op: str, new: ast.AST | str) -> None:
        s, e, text = self._seg(node)
        mutated = new if isinstance(new, str) else "(" + ast.unparse(new) + ")"
        self.found.append(Mutant(self.module, node.lineno, op, text, mutated, s, e))  # type: ignore[attr-defined]

    # ---- scoping --------------------------------------------------------------------------------------
    def visit_FunctionDef(self, node: ast.FunctionDef) -> None:
        selected = self.functions is None or node.name in self.functions
        if selected:
            self._depth += 1
        body = node.body
        if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
            body = body[1:]  # the docstring
        for stmt in body:
            self.visit(stmt)
        if selected:
            self._depth -= 1

    visit_AsyncFunctionDef = visit_FunctionDef  # type: ignore[assignment]

    def visit_ClassDef(self, node: ast.ClassDef) -> None:
        for stmt in node.body:
            if isinstance(stmt, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                self.visit(stmt)

    # ---- not mutated ----------------------------------------------------------------------------------
    def visit_Raise(self, node: ast.Raise) -> None:
        return

    def visit_Assert(self, node: ast.Assert) -> None:
        return

    def visit_JoinedStr(self, node: ast.JoinedStr) -> None:
        return

    def visit_Subscript(self, node: ast.Subscript) -> None:
        self.visit(node.value)   # the indexed expression, not the index

    def visit_Tuple(self, node: ast.Tuple) -> None:
        for elt in node.elts:
            if not _is_number(elt):
                self.visit(elt)

    def visit_If(self, node: ast.If) -> None:
        if all(isinstance(s, ast.Raise) for s in node.body) and not node.orelse:
            return  # an input-validation guard
        self.generic_visit(node)

    def visit_Call(self, node: ast.Call) -> None:
        if isinstance(node.func, ast.Name) and node.func.id == "range":
            return
        self.generic_visit(node)

    def visit_Compare(self, node: ast.Compare) -> None:
        sides = [node.left, *node.comparators]
        if any(isinstance(x, ast.Constant) and x.value == 0 for x in sides):
            self._sign_only.update(id(x) for x in sides)
        self.generic_visit(node)

    # ---- mutated --------------------------------------------------------------------------------------
    def visit_BinOp(self, node: ast.BinOp) -> None:
        if self._depth:
            if isinstance(node.op, (ast.Add, ast.Sub)):
                flip = ast.Sub() if isinstance(node.op, ast.Add) else ast.Add()
                self._add(node, "sign", ast.BinOp(node.left, flip, node.right))
                self._add(node, "drop", node.left)
            if isinstance(node.op, (ast.Sub, ast.Div)):
                self._add(node, "swap", ast.BinOp(node.right, node.op, node.left))
            if isinstance(node.op, ast.Mult) and id(node) not in self._sign_only:
                self._add(node, "scale", ast.BinOp(ast.Constant(0.5), ast.Mult(), node))
        self.generic_visit(node)

    def visit_UnaryOp(self, node: ast.UnaryOp) -> None:
        if self._depth and isinstance(node.op, ast.USub) and not _is_number(node.operand):
            self._add(node, "sign", node.operand)
        self.generic_visit(node)

    def visit_Constant(self, node: ast.Constant) -> None:
        if self._depth and _is_number(node):
            v = node.value
            self._add(node, "const", repr(v * 2))


def find_mutants(module: str, functions: list[str] | None) -> list[Mutant]:
    src = (ROOT / module).read_bytes()
    f = _Finder(module, src, functions)
    f.visit(ast.parse(src))
    # a constant under a unary minus is one site: keep one mutant per (segment, replacement)
    seen: set[tuple[int, int, str]] = set()
    out = []
    for m in f.found:
        key = (m.start, m.end, m.mutated)
        if key not in seen and m.mutated.strip("()") != m.original:
            seen.add(key)
            out.append(m)
    out.sort(key=lambda m: (m.start, m.op))
    return out


def sample(mutants: list[Mutant], cap: int, seed: int) -> list[Mutant]:
    if cap <= 0 or len(mutants) <= cap:
        return mutants
    chosen = random.Random(seed).sample(range(len(mutants)), cap)
    return [mutants[i] for i in sorted(chosen)]


def _copy_tree(dst: Path) -> None:
    shutil.copytree(ROOT, dst, ignore=shutil.ignore_patterns(".git", "__pycache__", "*.pyc", "*.nbi", "*.nbc",
                                                             ".mypy_cache", ".ruff_cache", ".pytest_cache"))


_LOCAL_MODULES = ("msk", "test_", "conftest", "law_fixtures", "fit_synth", "run_synth", "tests", "__main__")


def _preload(copy: Path, tests: list[str]) -> None:
    """Import in this process the third-party modules the tests use (found by running them once in a
    subprocess), so that each forked mutant run pays only for msk and the tests themselves."""
    code = ("import json, sys, pytest; pytest.main(['-q', '-p', 'no:cacheprovider', '--co', *sys.argv[1:]]); "
            "print('MODULES=' + json.dumps(sorted(sys.modules)))")
    env = dict(os.environ, PYTHONPATH=str(copy), PYTHONDONTWRITEBYTECODE="1")
    p = subprocess.run([sys.executable, "-c", code, *tests], cwd=copy, env=env, capture_output=True, text=True)
    line = [x for x in p.stdout.splitlines() if x.startswith("MODULES=")]
    for name in json.loads(line[-1][8:]) if line else []:
        if name.split(".")[0].startswith(_LOCAL_MODULES) or name in sys.modules:
            continue
        try:
            __import__(name)
        except Exception:  # noqa: BLE001 - a module that only imports in its own context: left to the child
            pass


def _child(copy: Path, tests: list[str], cache: Path, log: Path, jit: bool) -> None:
    """The forked run of one mutant: msk imported from the copy, the tests run by pytest.main."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.chdir(copy)
    sys.path[:0] = [str(copy), str(copy / "tests")]
    os.environ["PYTHONPATH"] = str(copy)
    import numba  # noqa: PLC0415 - preloaded; the cache directory is per mutant
    import pytest  # noqa: PLC0415

    numba.config.CACHE_DIR = str(cache)
    numba.config.DISABLE_JIT = not jit
    import msk  # noqa: PLC0415

    if not str(msk.__file__).startswith(str(copy)):
        print(f"msk imported from {msk.__file__}, not from the copy", flush=True)
        os._exit(3)
    rc = pytest.main(["-x", "-q", "-p", "no:cacheprovider", *tests])
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(int(rc))


def _run_tests(copy: Path, tests: list[str], cache: Path, timeout: float, jit: bool = True) -> tuple[str, str]:
    """Run ``tests`` against the copy in a forked child; (status, output)."""
    log = copy.parent / "mutant.log"
    pid = os.fork()
    if pid == 0:
        try:
            _child(copy, tests, cache, log, jit)
        finally:
            os._exit(4)
    t0 = time.monotonic()
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.monotonic() - t0 > timeout:
            os.kill(pid, 9)
            os.waitpid(pid, 0)
            return "timeout", ""
        time.sleep(0.05)
    out = log.read_text(errors="replace")
    code = os.waitstatus_to_exitcode(status)
    if code == 0:
        return "survived", out
    if code == 1:
        return "killed", out
    return "error", out


def _resolve(name: str) -> str:
    if name in TARGETS:
        return name
    hits = [m for m in TARGETS if Path(m).stem == name or m.endswith("/" + name)]
    if len(hits) != 1:
        sys.exit(f"--module {name!r}: expected one of {', '.join(Path(m).stem for m in TARGETS)}")
    return hits[0]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--module", action="append", help="module path or short name (repeatable; default: all)")
    ap.add_argument("--tests", nargs="+", help="test files to run instead of the mapped ones")
    ap.add_argument("--function", action="append", help="mutate only these functions (repeatable)")
    ap.add_argument("--max-per-module", type=int, default=40, help="cap of mutants per module (0: all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timeout", type=float, default=180.0, help="seconds per mutant before it counts as killed")
    ap.add_argument("--list", action="store_true", help="list the mutants, run nothing")
    ap.add_argument("--no-jit", action="store_true",
                    help="run the mutants of numba files (and their baseline) with numba's JIT disabled: the same "
                         "source interpreted, no compilation per mutant")
    ap.add_argument("--json", help="write the results to this file")
    ap.add_argument("--rerun", metavar="JSON",
                    help="run again only the survivors of an earlier --json (killed ones keep their status)")
    args = ap.parse_args()

    modules = [_resolve(m) for m in args.module] if args.module else list(TARGETS)
    done: dict[str, list[Mutant]] = {}
    if args.rerun:
        old = {k: [Mutant(**x) for x in v] for k, v in json.loads(Path(args.rerun).read_text()).items()}
        modules = [m for m in modules if m in old]
        for m in modules:
            src = (ROOT / m).read_bytes()
            for x in old[m]:
                if src[x.start:x.end].decode() != x.original:
                    sys.exit(f"--rerun: {m} changed since {args.rerun} (line {x.line}); run it afresh")
            done[m] = [x for x in old[m] if x.status in ("killed", "timeout")]
        plan = {m: [x for x in old[m] if x.status not in ("killed", "timeout")] for m in modules}
    else:
        plan = {m: sample(find_mutants(m, args.function or TARGETS[m][1]), args.max_per_module, args.seed)
                for m in modules}
    if args.list:
        for m, ms in plan.items():
            print(f"{m}: {len(ms)} mutants")
            for x in ms:
                print(f"  {x.line:4d} {x.op:5s} {x.original!r} -> {x.mutated!r}")
        return 0

    t_start = time.monotonic()
    results: dict[str, list[Mutant]] = {}
    # a plain kill (SIGTERM) unwinds like Ctrl-C: the temporary copy is removed
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(130))
    with tempfile.TemporaryDirectory(prefix="msk-mutation-") as tmp:
        copy = Path(tmp) / "repo"
        _copy_tree(copy)
        # bytecode of the copy in a cache of its own; the mutated file's entry is deleted before every run
        # (a pyc is validated by the source's mtime in whole seconds and its size: a same-size mutant
        # written within the same second would otherwise run the previous mutant's bytecode)
        sys.pycache_prefix = str(Path(tmp) / "pyc")
        warm = Path(tmp) / "numba-warm"
        for module, mutants in plan.items():
            tests = args.tests or TARGETS[module][0]
            missing = [t for t in tests if not (copy / t).exists()]
            if missing:
                print(f"{module}: test files missing: {', '.join(missing)}; skipped", flush=True)
                continue
            if not mutants:
                results[module] = done.get(module, [])
                continue
            _preload(copy, tests)
            path = copy / module
            original = path.read_bytes()
            numba_file = b"njit" in original
            jit = not (numba_file and args.no_jit)
            status, out = _run_tests(copy, tests, warm, args.timeout, jit)
            if status != "survived":
                print(f"{module}: the unmutated tests do not pass ({status}); skipped\n{out[-2000:]}", flush=True)
                continue
            t_mod = time.monotonic()
            try:
                for k, mu in enumerate(mutants):
                    path.write_bytes(original[:mu.start] + mu.mutated.encode() + original[mu.end:])
                    Path(importlib.util.cache_from_source(str(path))).unlink(missing_ok=True)
                    cache = Path(tempfile.mkdtemp(prefix="numba-", dir=tmp)) if numba_file and jit else warm
                    mu.status, out = _run_tests(copy, tests, cache, args.timeout, jit)
                    if cache != warm:
                        shutil.rmtree(cache, ignore_errors=True)
                    if mu.status == "error":
                        print(f"  error running {module}:{mu.line} {mu.op}: {out[-500:]}", flush=True)
                    print(f"  [{k + 1}/{len(mutants)}] {module}:{mu.line} {mu.op} {mu.status}", flush=True)
            finally:
                path.write_bytes(original)
                Path(importlib.util.cache_from_source(str(path))).unlink(missing_ok=True)
            mutants = sorted(done.get(module, []) + mutants, key=lambda x: (x.start, x.op))
            results[module] = mutants
            n = len(mutants)
            killed = sum(m.status in ("killed", "timeout") for m in mutants)
            score = 100.0 * killed / n if n else float("nan")
            print(f"{module}: {killed}/{n} killed ({score:.0f} %) in {time.monotonic() - t_mod:.0f} s"
                  + ("" if jit or not numba_file else " (JIT disabled)"), flush=True)
            if args.json:
                Path(args.json).write_text(json.dumps({k: [asdict(m) for m in v] for k, v in results.items()},
                                                      indent=1))

    print("\nmodule                                 mutants  killed  score")
    tot_n = tot_k = 0
    for module, mutants in results.items():
        n = len(mutants)
        k = sum(m.status in ("killed", "timeout") for m in mutants)
        tot_n, tot_k = tot_n + n, tot_k + k
        print(f"{module:38s} {n:7d} {k:7d}  {100.0 * k / n if n else float('nan'):4.0f} %")
    if tot_n:
        print(f"{'total':38s} {tot_n:7d} {tot_k:7d}  {100.0 * tot_k / tot_n:4.0f} %")
    surv = [m for ms in results.values() for m in ms if m.status not in ("killed", "timeout")]
    if surv:
        print("\nsurvivors:")
        for m in surv:
            print(f"  {m.module}:{m.line} {m.op} [{m.status}] {m.original!r} -> {m.mutated!r}")
    print(f"\ntotal time {time.monotonic() - t_start:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps({k: [asdict(m) for m in v] for k, v in results.items()}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
