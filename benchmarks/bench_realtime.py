"""DSC on the Anthrob in real time (``--target can --emulate-ecus --realtime``: the ECUs in a process of
their own on msk's broker, against the wall clock) for N minutes, idle and again with a CPU-bound process
beside it, against the lockstep run: tracking (the acceptance: within 20 % of lockstep), faults, motor-off
acknowledgements, the host's deadline figures (step latency, overruns, heartbeat jitter on the bus).

    python benchmarks/bench_realtime.py [--minutes 10] [--robot anthrob] [--controller dsc]

The machine's load average (``os.getloadavg``) is printed next to each run: real time depends on it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

_BURN = "while True:\n    pass\n"


def run(args: list[str]) -> tuple[int, dict | None, str]:
    res = subprocess.run([sys.executable, "-m", "msk.cli", "run", *args, "--json"], capture_output=True, text=True)
    try:
        return res.returncode, json.loads(res.stdout), res.stderr
    except json.JSONDecodeError:
        return res.returncode, None, res.stderr


def tracking(s: dict) -> float:
    """Mean ||dq|| over the repetitions [rad]."""
    return float(np.mean([m["dq_mean"] for m in s["metrics"]])) if s and s["metrics"] else math.nan


def ms(x: float | None) -> str:
    return f"{x * 1e3:.2f}" if x is not None else "-"


def report(name: str, code: int, s: dict | None, err: str, ref: float, load: tuple[float, ...]) -> None:
    la = " ".join(f"{x:.2f}" for x in load)
    if s is None:
        print(f"  {name}: exit {code}, no summary (load {la}): {err.strip()[-300:]}")
        return
    dq = tracking(s)
    c = s.get("can") or {}
    d = c.get("deadline") or {}
    lat = d.get("step_latency") or {}
    print(f"  {name}: exit {code} ({s['exit_reason']}), {s['duration']:.1f} s robot time in {s['wall_time']:.1f} s "
          f"wall, load before {la}")
    print(f"    mean ||dq|| {dq:.5f} rad = {dq / ref:.3f} x lockstep ({ref:.5f})"
          + (f"; fault: {s['fault'].get('message')}" if s.get("fault") else "; no fault"))
    print(f"    motor-off acknowledged {c.get('off_acknowledged')} (not: {c.get('off_unacknowledged')}, "
          f"re-armed: {c.get('off_rearmed')}); ECU lag max {ms((c.get('ecus') or {}).get('lag_max'))} ms")
    print(f"    step latency p50 {ms(lat.get('p50'))} / p99 {ms(lat.get('p99'))} / max {ms(lat.get('max'))} ms; "
          f"overruns {d.get('overruns')} of {d.get('periods')}; heartbeat jitter p99 {ms(d.get('jitter_p99'))} ms; "
          f"host stalled {ms(d.get('stalled'))} ms in all")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--controller", default="dsc")
    ap.add_argument("--robot", default="anthrob")
    ap.add_argument("--rep-seconds", type=float, default=15.0, help="one repetition of the trajectory [s]")
    ap.add_argument("--keep", metavar="DIR", help="keep the run logs and CAN logs in DIR (default: a temporary "
                    "directory, deleted)")
    ap.add_argument("--only", choices=("idle", "loaded"), help="run only one of the two real-time runs")
    a = ap.parse_args()
    reps = max(1, math.ceil(a.minutes * 60.0 / a.rep_seconds))
    base = ["-c", a.controller, "-r", a.robot, "--target", "can", "--interface", "virtual", "--emulate-ecus"]
    with tempfile.TemporaryDirectory() as tmp:
        d = a.keep or tmp
        Path(d).mkdir(parents=True, exist_ok=True)
        code, lock, err = run([*base, "--repeat", "2", "-o", str(Path(d) / "lockstep.parquet"), "--overwrite"])
        if lock is None or code != 0:
            raise SystemExit(f"the lockstep run failed: {err}")
        ref = tracking(lock)
        print(f"{a.controller} on {a.robot}, {reps} repetitions ({reps * a.rep_seconds / 60:.1f} min) in real time")
        print(f"  lockstep: mean ||dq|| {ref:.5f} rad")
        rt = [*base, "--realtime", "--repeat", str(reps), "--overwrite"]
        if a.only != "loaded":
            load = os.getloadavg()
            report("idle", *run([*rt, "-o", str(Path(d) / "idle.parquet"), "--can-log", str(Path(d) / "idle.blf")]),
                   ref, load)
        if a.only == "idle":
            return
        burner = subprocess.Popen([sys.executable, "-c", _BURN])
        try:
            load = os.getloadavg()
            report("beside a CPU-bound process", *run([*rt, "-o", str(Path(d) / "loaded.parquet"), "--can-log",
                                                       str(Path(d) / "loaded.blf")]), ref, load)
        finally:
            burner.kill()
            burner.wait()


if __name__ == "__main__":
    from _main import run  # (benchmarks/: the script's directory is on sys.path)

    run(main)
