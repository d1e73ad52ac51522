"""DSC on the Anthrob over python-can's virtual bus with emulated ECUs (lockstep) against the same run on the
simulator: tracking (the acceptance: within 20 %), wall time, real-time factor, high-level step latency,
frames on the bus.

    python benchmarks/bench_can.py [--controller dsc] [--robot anthrob]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path


def run(args: list[str]) -> dict:
    res = subprocess.run([sys.executable, "-m", "msk.cli", "run", *args, "--json"], capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(res.stderr)
    return json.loads(res.stdout)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--controller", default="dsc")
    ap.add_argument("--robot", default="anthrob")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        base = ["-c", a.controller, "-r", a.robot]
        sim = run([*base, "-o", str(Path(d) / "sim.parquet")])
        can = run([*base, "--target", "can", "--interface", "virtual", "--emulate-ecus", "-o",
                   str(Path(d) / "can.parquet")])
    print(f"{a.controller} on {a.robot}: {sim['duration']:.1f} s of robot time")
    for name, s in (("sim", sim), ("can", can)):
        dq = " / ".join(f"{m['dq_mean']:.4f}" for m in s["metrics"])
        lat = s["step_latency"]
        print(f"  {name}: mean ||dq|| {dq} rad; {s['wall_time']:.1f} s wall ({s['real_time_factor']:.1f}x real time); "
              f"high-level step p50 {lat['p50'] * 1e3:.2f} ms, p99 {lat['p99'] * 1e3:.2f} ms")
    worst = max(abs(c["dq_mean"] - s["dq_mean"]) / s["dq_mean"] for c, s in zip(can["metrics"], sim["metrics"],
                                                                                strict=True))
    print(f"  can vs sim: largest relative difference of mean ||dq|| {100 * worst:.2f} % (acceptance: 20 %); "
          f"{can['can']['frames']} frames logged, {can['can']['garbage']} garbage")


if __name__ == "__main__":
    from _main import run  # (benchmarks/: the script's directory is on sys.path)

    run(main)
