"""Reproduce thesis Table B.5 on msk's simulator: sphere5, Table B.4 gains, two repetitions of the default
trajectory, the exact path model (``--jacobian geometric``, as the thesis' own simulation).  Prints mean
and max of ||dv|| [rad/s] and ||dq|| [rad] per repetition next to the thesis' figures.

    python benchmarks/table_b5.py [--out DIR]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from msk.app.run import RunConfig, execute_run

# controller, friction, force sensor, thesis (mean dv, mean dq) for the 1st and 2nd run
ROWS = [
    ("backstepping", "low", "driving-end", ((0.006, 0.005), (0.006, 0.005))),
    ("dsc", "low", "driving-end", ((0.005, 0.004), (0.004, 0.004))),
    ("dsc", "high", "load-end", ((0.008, 0.014), (0.009, 0.015))),
    ("dsc", "high", "driving-end", ((0.021, 0.069), (0.022, 0.069))),
    ("dsc-jf", "high", "driving-end", ((0.015, 0.035), (0.011, 0.025))),
    ("dsc-mf", "high", "driving-end", ((0.015, 0.028), (0.020, 0.035))),
    ("dsc-adaptive", "high", "driving-end", ((0.008, 0.011), (0.007, 0.009))),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default=None, help="directory for the run logs (default: a temporary one)")
    args = ap.parse_args()
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="msk-b5-"))
    out.mkdir(parents=True, exist_ok=True)
    print("| controller | friction | force sensor | rep | mean dv [rad/s] | mean dq [rad] | max dv | max dq "
          "| thesis mean dv / dq |")
    print("|---|---|---|---|---|---|---|---|---|")
    for ctl, fr, fs, thesis in ROWS:
        log = out / f"{ctl}-{fr}-{fs}.parquet"
        res = execute_run(RunConfig(controller=ctl, robot="sphere5", jacobian="geometric", friction=fr,
                                    force_sensor=fs, output=str(log)))
        for m, th in zip(res.metrics, thesis, strict=False):
            print(f"| {ctl} | {fr} | {fs} | {m['rep']} | {m['dv_mean']:.4f} | {m['dq_mean']:.4f} | "
                  f"{m['dv_max']:.3f} | {m['dq_max']:.4f} | {th[0]:.3f} / {th[1]:.3f} |")
    print(f"logs in {out}; compare them with: msk report {out}/*.parquet")


if __name__ == "__main__":
    main()
