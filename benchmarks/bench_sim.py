"""Simulator real-time factor (issue 3): the Anthrob, 11 muscles in state-space force control at 1 kHz, the
host at 200 Hz, on one core.  Prints figures; asserts nothing about time.

    python benchmarks/bench_sim.py [--seconds 20] [--robot anthrob]

Also times the end-to-end `msk collect` path (hand, sensors, session writer) over the same duration.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from msk import load_robot  # noqa: E402
from msk.control.gains import default_ecu_gains  # noqa: E402
from msk.ecu import low_level as ll  # noqa: E402


def plant_only(robot, seconds: float) -> float:
    from msk.sim.backend import SimBackend

    be = SimBackend(robot, seed=0)
    be.start(forces=2.0)
    be.configure(ll.MODE_FORCE_SS, default_ecu_gains(robot))
    be.command(np.full(len(robot.muscles), 2.0))
    for _ in range(20):  # warm-up (numba compile cache load)
        be.step()
    n = int(seconds / be.host_period)
    t0 = time.perf_counter()
    for _ in range(n):
        be.step()
    wall = time.perf_counter() - t0
    be.shutdown()
    return n * be.host_period / wall


def collect(robot, seconds: float, blocks: bool = True) -> float:
    """msk collect's recording loop with its hand (msk.app.collect.hand_driver, speed 0.3 rad/s): the host
    periods in compiled blocks (msk.sim.blocks), or with ``blocks`` False the per-period host loop."""
    from msk.app.collect import hand_driver, record_session
    from msk.sim.backend import SimBackend

    be = SimBackend(robot, seed=0)
    drive = hand_driver(robot, be.plant, 0, 0.3)
    with tempfile.TemporaryDirectory() as d:
        s = record_session(be, os.path.join(d, "s.parquet"), seconds, 50.0, 2.0, "sim", driver=drive,
                           blocks=blocks)
    return s.duration / s.wall_time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--robot", default="anthrob")
    args = ap.parse_args()
    robot = load_robot(args.robot)
    rtf = plant_only(robot, args.seconds)
    print(f"{robot.name}: plant + ECUs (force control, 1 kHz) + host loop at 200 Hz: real-time factor {rtf:.1f}x")
    collect(robot, 1.0)   # warm-up: the block kernel's compile cache load
    rtf_c = collect(robot, args.seconds)
    rtf_p = collect(robot, args.seconds, blocks=False)
    print(f"{robot.name}: msk collect's recording loop (hand, sensors, Parquet at 50 Hz): real-time factor "
          f"{rtf_c:.1f}x (the per-period host loop: {rtf_p:.1f}x)")
    import subprocess
    import sys

    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "msk.cli", "collect", "--robot", robot.name, "--duration", "120",
                        "-o", os.path.join(d, "s.parquet"), "--json"], check=True, capture_output=True)
        wall = time.perf_counter() - t0
    print(f"{robot.name}: `msk collect --duration 120` end to end (process start included): {wall:.2f} s wall "
          f"= 1/{120 / wall:.1f} of the session")


if __name__ == "__main__":
    from _main import run  # (benchmarks/: the script's directory is on sys.path)

    run(main)
