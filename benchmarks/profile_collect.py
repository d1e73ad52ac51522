"""Where the time of ``msk collect`` goes (issue 18): one session under cProfile, grouped by part.

    python benchmarks/profile_collect.py [--robot benchmarks/robots/leg9] [--seconds 30] [--per-period]

The session runs its host periods in compiled blocks (msk.sim.blocks, the default of msk collect);
``--per-period`` profiles the per-period host loop (``blocks=False``, the reference path) instead.

Prints, per part, its wall time per simulated second [ms/s] and its share of the recording loop (startup
excluded: a 1 s warm-up session loads numba's kernels first).  cProfile's own overhead inflates the Python
parts (every profiled call costs about a microsecond), so the shares overstate them somewhat; the
real-time factor without the profiler comes first, measured in the same run.  Asserts nothing about time.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import tempfile
import time
from pathlib import Path

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

LEG9 = str(Path(__file__).resolve().parent / "robots" / "leg9")


def _session(robot: str, seconds: float, tmp: str, profile: cProfile.Profile | None = None,
             blocks: bool = True) -> float:
    from msk.app.collect import CollectConfig, execute_collect, prepare_collect

    out = os.path.join(tmp, f"s{time.perf_counter_ns()}.parquet")
    prep = prepare_collect(CollectConfig(output=out, robot=robot, duration=seconds, blocks=blocks))
    if profile is not None:
        profile.enable()
    t0 = time.perf_counter()
    execute_collect(prep)
    wall = time.perf_counter() - t0
    if profile is not None:
        profile.disable()
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default=LEG9)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--per-period", action="store_true", help="profile the per-period host loop (blocks=False)")
    a = ap.parse_args()
    blocks = not a.per_period
    with tempfile.TemporaryDirectory() as tmp:
        _session(a.robot, 1.0, tmp, blocks=blocks)
        plain = _session(a.robot, a.seconds, tmp, blocks=blocks)
        pr = cProfile.Profile()
        total = _session(a.robot, a.seconds, tmp, pr, blocks=blocks)
    st = pstats.Stats(pr).stats  # type: ignore[attr-defined]

    def cum(file_end: str, func: str) -> float:
        return sum(v[3] for (f, _, fn), v in st.items() if f.endswith(file_end) and fn == func)

    def own(file_end: str, func: str) -> float:
        return sum(v[2] for (f, _, fn), v in st.items() if f.endswith(file_end) and fn == func)

    kernel = own("sim/kernels.py", "run_period")
    run_ticks = cum("sim/plant.py", "run_ticks")
    advance = cum("sim/rig.py", "advance")
    read = cum("sim/sensors.py", "read")
    meas = cum("sim/backend.py", "_measurement")
    bstep = cum("sim/backend.py", "_step")
    drive = cum("app/collect.py", "__call__")   # HandDriver
    sample = cum("app/collect.py", "sample")
    write = cum("io/session.py", "write") + cum("io/session.py", "write_rows")
    close = (cum("io/session.py", "close") + cum("io/parquet.py", "close") + cum("io/session.py", "update_metadata")
             + cum("io/parquet.py", "update_metadata"))
    step_all = cum("backend/backend.py", "step")
    if blocks:
        kernel = own("sim/blocks.py", "run_host_periods")
        brun = cum("sim/blocks.py", "run")
        loop = cum("app/collect.py", "_blocks_loop")
        targets = cum("sim/hand.py", "targets") + cum("sim/hand.py", "target")
        visit = cum("sim/hand.py", "note_visit") + cum("sim/hand.py", "note_visits")
        row = cum("app/collect.py", "row") + cum("app/collect.py", "rows")
        row_cells = sum(ct for (f, _, fn), v in st.items()
                        if f.endswith("model/workspace.py") and fn in ("cell", "cells")
                        for (cf, _, cfn), (_, _, _, ct) in v[4].items()
                        if cf.endswith("app/collect.py") and cfn in ("row", "rows"))
        rows = [
            ("compiled blocks (blocks.run_host_periods: ECU laws, muscles, paths, skeleton, tau_G, joint sensors)",
             kernel),
            ("the Python around them (HostBlocks.run: noise draws, state machines once per block)", brun - kernel),
            ("the hand's targets, computed ahead (WorkspaceHand.target/targets)", targets),
            ("the hand's coverage steering (note_visit)", visit),
            ("coverage cells of the session rows (Workspace.cells)", row_cells),
            ("session rows: in band, summary, progress (row)", row - write - row_cells),
            ("recorder: session rows (SessionWriter.write)", write),
            ("recorder: closing the file (metadata, footer)", close),
        ]
        rows.append(("host loop in blocks (_blocks_loop), the rest", loop - sum(r[1] for r in rows) + close))
        rows.append(("session start and end (backend start, writer)", total - loop - close))
        _print(a, plain, total, rows)
        return
    rows = [
        ("physics: the compiled host period (kernels.run_period: ECU laws, muscles, paths, skeleton)", kernel),
        ("plant: the Python around it (Plant.run_ticks: arguments, tick record)", run_ticks - kernel),
        ("rig: force-sensor noise, joint-sensor ring buffer (SimRig.advance)", advance - run_ticks),
        ("joint sensors: the host's reading (JointSensors.read)", read),
        ("measurement: the rest of it (muscle readings, Measurement)", meas - read),
        ("backend bookkeeping: ECU state machines, heartbeat, voltage mean, faults", bstep - advance - meas),
        ("backend interface (Backend.step: injections, checks)", step_all - bstep),
        ("the hand (target, gravity, coverage steering)", drive),
        ("coverage and progress of the session rows", sample - write),
        ("recorder: session rows (SessionWriter.write)", write),
        ("recorder: closing the file (metadata, footer)", close),
    ]
    rows.append(("host loop, the rest", total - sum(r[1] for r in rows)))
    _print(a, plain, total, rows)


def _print(a, plain: float, total: float, rows: list[tuple[str, float]]) -> None:  # type: ignore[no-untyped-def]
    path = "per-period host loop" if a.per_period else "host periods in compiled blocks"
    print(f"{a.robot}: msk collect --duration {a.seconds:g} ({path}): real-time factor {a.seconds / plain:.1f}x "
          f"without the profiler, {a.seconds / total:.1f}x under it")
    print("| part | ms per simulated s | share |")
    print("|---|---:|---:|")
    for name, t in rows:
        print(f"| {name} | {1e3 * t / a.seconds:.2f} | {100 * t / total:.0f}% |")
    print(f"| total (under the profiler) | {1e3 * total / a.seconds:.2f} | 100% |")


if __name__ == "__main__":
    from _main import run  # (benchmarks/: the script's directory is on sys.path)

    run(main)
