"""Where a sphere5 run's tracking error is: mean ||dq|| [rad] (Eq. 5.23) in the 2 s after each step of the
default trajectory (moving) and in the 3 s hold after it, in the last second of each hold, and the largest.
For the run logs of ``benchmarks/table_b5.py --out DIR`` (docs/reality-gap.md, "sphere5 against Table B.5"):

    python benchmarks/table_b5.py --out b5 && python benchmarks/b5_phases.py b5/*.parquet
"""

from __future__ import annotations

import argparse

import numpy as np
import pyarrow.parquet as pq


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("logs", nargs="+", help="run logs (run/1 Parquet) of sphere5's default trajectory")
    ap.add_argument("--step", type=float, default=5.0, help="time between the steps of the trajectory [s]")
    args = ap.parse_args()
    print("| run log | mean | moving | holding | last 1 s of hold | max |")
    print("|---|---|---|---|---|---|")
    for f in args.logs:
        t = pq.read_table(f, columns=["t", "dq.0", "dq.1", "dq.2"]).to_pandas()
        dq = np.linalg.norm(t[["dq.0", "dq.1", "dq.2"]].to_numpy(), axis=1)
        ph = np.mod(t["t"].to_numpy(), args.step)
        moving, late = ph < 2.0, ph >= args.step - 1.0
        print(f"| {f} | {dq.mean():.4f} | {dq[moving].mean():.4f} | {dq[~moving].mean():.4f} | "
              f"{dq[late].mean():.4f} | {dq.max():.4f} |")


if __name__ == "__main__":
    main()
