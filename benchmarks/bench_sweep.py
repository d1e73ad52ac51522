"""Throughput of ``msk sweep`` (msk/app/sweep.py) on a local Dask cluster of 1 and of 2 worker processes:
sphere5, DSC, geometric Jacobian, the 2 s trajectory of tests/data/sphere5_short.toml, N draws.  Prints per
worker count the wall time of the whole sweep (cluster start and worker warm-up included), runs per minute
over it, and the steady rate (runs per minute between the first and the last finished run), then the
speed-ups and the load average (the machine may be shared).  Asserts nothing about time.

On a shared machine the share of the CPUs a process gets changes from minute to minute, so the worker counts
are measured in turns (1, 2, 1, 2, ...; ``--rounds``) and the speed-up is the median of the rounds' ratios.

    python benchmarks/bench_sweep.py [--draws 12] [--rounds 3] [--workers 1 2] [--trajectory FILE]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from msk.app.run import RunConfig
from msk.app.sweep import SweepConfig, run_sweep

SHORT = Path(__file__).resolve().parents[1] / "tests" / "data" / "sphere5_short.toml"


def bench(workers: int, draws: int, trajectory: str, controller: str) -> dict[str, float]:
    stamps: list[float] = []
    with tempfile.TemporaryDirectory() as d:
        cfg = SweepConfig(run=RunConfig(robot="sphere5", jacobian="geometric", trajectory=trajectory),
                          controllers=[controller], draws=draws, output=str(Path(d) / "sweep.parquet"),
                          workers=workers)
        t0 = time.perf_counter()
        result = run_sweep(cfg, on_row=lambda r, done, total: stamps.append(time.perf_counter()))
        wall = time.perf_counter() - t0
    n = len(stamps)
    steady = (n - 1) / (stamps[-1] - stamps[0]) * 60.0 if n > 1 and stamps[-1] > stamps[0] else float("nan")
    return {"runs": n, "failed": result.failed, "wall": wall, "per_min": n / wall * 60.0, "steady": steady}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--draws", type=int, default=12)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--trajectory", default=str(SHORT))
    ap.add_argument("--controller", default="dsc")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    load0 = os.getloadavg()
    res: dict[int, list[dict[str, float]]] = {w: [] for w in args.workers}
    for k in range(args.rounds):
        for w in args.workers:
            r = bench(w, args.draws, args.trajectory, args.controller)
            res[w].append(r)
            la = os.getloadavg()[0]
            print(f"round {k + 1}, workers {w}: {r['runs']} runs ({r['failed']} failed) in {r['wall']:.1f} s wall: "
                  f"{r['per_min']:.1f} runs/min overall, {r['steady']:.1f} runs/min steady (load {la:.2f})",
                  flush=True)
    base = args.workers[0]
    for w in args.workers:
        print(f"workers {w}: median {np.median([r['per_min'] for r in res[w]]):.1f} runs/min overall, "
              f"{np.median([r['steady'] for r in res[w]]):.1f} runs/min steady")
    for w in args.workers[1:]:
        overall = [b["wall"] / r["wall"] for b, r in zip(res[base], res[w], strict=True)]
        steady = [r["steady"] / b["steady"] for b, r in zip(res[base], res[w], strict=True)]
        print(f"speed-up {w} vs {base} workers, median of {args.rounds} rounds: {np.median(overall):.2f}x overall "
              f"({', '.join(f'{x:.2f}' for x in overall)}), {np.median(steady):.2f}x steady "
              f"({', '.join(f'{x:.2f}' for x in steady)})")
    load1 = os.getloadavg()
    print(f"load average (1, 5, 15 min) before: {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, after: "
          f"{load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}; cpus: {os.cpu_count()}")


if __name__ == "__main__":
    main()
