"""msk's simulator against MuJoCo on the same robot (issue 18).  Prints figures; asserts nothing about time.

    pip install -e '.[bench]'          # mujoco: a benchmark-only extra, never imported by msk
    python benchmarks/bench_sim_mujoco.py [--robot benchmarks/robots/leg9] [--seconds 60] [--repeats 3]

* msk: ``msk collect``'s recording loop (prepare_collect + execute_collect: the plant, the emulated ECUs'
  force control at 1 kHz, the host at 200 Hz, the simulated hand, the joint sensors, the session writer at
  50 Hz), startup excluded (the backend is built and numba's kernels are loaded by a 1 s warm-up session
  first; the figure is the summary's robot time over its wall time); the host periods run in compiled
  blocks (msk.sim.blocks), and the per-period host loop (``blocks=False``) is measured too, in the same run;
* MuJoCo: the same robot as MJCF (benchmarks/mjcf_tendons.py: the skeleton, every muscle a spatial tendon
  through its anchors and around its sphere or cylinder wrap, a motor on each), mj_step at 1 ms from a
  plain Python loop, the motors' controls set every 5 ms (the host period), each tendon pulling 2 N.

MuJoCo has no motor, spring, ECU or sensor dynamics; msk runs all of them.  The last line compares the
compiled physics alone (CPU time per ECU tick of one long Plant.run_ticks call, no Python per host period)
with mj_step: the ratio msk's recording loop could reach with no Python at all.  Each side runs ``--repeats``
times, alternating, and the best of each counts (the machine is shared); the same runs are also reported in
CPU time of the process (what other processes on a loaded machine do not stretch).  The ratio msk / MuJoCo is the
figure of issue 18 (target >= 0.5).  The default robot is benchmarks/robots/leg9 (ball hip, hinged knee,
nine muscles wrapping a sphere and a cylinder); ``--robot`` takes any robot msk loads (a name or a
directory with robot.toml).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
LEG9 = str(Path(__file__).resolve().parent / "robots" / "leg9")


def msk_collect_rtf(robot: str, seconds: float, tmp: str, seed: int = 0, blocks: bool = True) -> float:
    """Real-time factor of msk collect's recording loop (startup excluded); ``blocks`` False: the per-period
    host loop (the reference path, one Python round trip per 5 ms host period)."""
    from msk.app.collect import CollectConfig, execute_collect, prepare_collect

    out = os.path.join(tmp, f"s{time.perf_counter_ns()}.parquet")
    prep = prepare_collect(CollectConfig(output=out, robot=robot, duration=seconds, seed=seed, blocks=blocks))
    c0 = time.process_time()
    s = execute_collect(prep)
    cpu = time.process_time() - c0
    os.remove(out)
    CPU_RTF.append(s.duration / cpu)
    return s.duration / s.wall_time


#: the CPU-time real-time factor of each call, in call order (robot time over the process's CPU time: what
#: the machine's other load does not stretch, unlike the wall time)
CPU_RTF: list[float] = []


def mujoco_rtf(model, seconds: float, force: float = 2.0) -> float:  # type: ignore[no-untyped-def]
    """Real-time factor of mj_step at the model's timestep from a plain Python loop."""
    import mujoco

    data = mujoco.MjData(model)
    mujoco.mj_resetData(model, data)
    n = int(round(seconds / model.opt.timestep))
    ctrl = np.full(model.nu, -force)   # a tendon motor pulls with a negative force
    step = mujoco.mj_step
    t0 = time.perf_counter()
    c0 = time.process_time()
    for k in range(n):
        if k % 5 == 0:
            data.ctrl[:] = ctrl
        step(model, data)
    wall = time.perf_counter() - t0
    CPU_RTF.append(n * model.opt.timestep / (time.process_time() - c0))
    return n * model.opt.timestep / wall


def physics_only(robot, model, ticks: int = 2000, repeats: int = 5) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    """CPU time [s] per ECU tick of msk's compiled physics alone (one Plant.run_ticks call: ECU laws, muscles,
    paths, skeleton; no Python per tick) and per mj_step of MuJoCo, best of ``repeats``, alternating."""
    import mujoco

    from msk.control.gains import default_ecu_gains
    from msk.ecu import low_level as ll
    from msk.sim.backend import SimBackend

    be = SimBackend(robot, seed=0)
    be.start(forces=2.0)
    be.configure(ll.MODE_FORCE_SS, default_ecu_gains(robot))
    be.command(np.full(len(robot.muscles), 2.0))
    plant = be.plant
    data = mujoco.MjData(model)
    data.ctrl[:] = -2.0
    plant.run_ticks(100)
    ours = theirs = np.inf
    for _ in range(repeats):
        t0 = time.process_time()
        plant.run_ticks(ticks)
        ours = min(ours, (time.process_time() - t0) / ticks)
        t0 = time.process_time()
        for _ in range(ticks):
            mujoco.mj_step(model, data)
        theirs = min(theirs, (time.process_time() - t0) / ticks)
    return ours, theirs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default=LEG9, help="robot name or directory (default: benchmarks/robots/leg9)")
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()

    import mujoco
    from mjcf_tendons import robot_to_mjcf

    from msk import load_robot

    robot = load_robot(a.robot)
    model = mujoco.MjModel.from_xml_string(robot_to_mjcf(robot, timestep=1e-3))
    with tempfile.TemporaryDirectory() as tmp:
        msk_collect_rtf(a.robot, 1.0, tmp)       # warm-up: numba's kernels, the robot's caches
        msk_collect_rtf(a.robot, 1.0, tmp, blocks=False)
        mujoco_rtf(model, 1.0)
        ours, theirs, per_period = [], [], []
        cpu: list[tuple[float, float, float]] = []
        for _ in range(a.repeats):
            CPU_RTF.clear()
            ours.append(msk_collect_rtf(a.robot, a.seconds, tmp))
            theirs.append(mujoco_rtf(model, a.seconds))
            per_period.append(msk_collect_rtf(a.robot, a.seconds, tmp, blocks=False))
            cpu.append((CPU_RTF[0], CPU_RTF[1], CPU_RTF[2]))
        phys, mj_step = physics_only(robot, model)
    r_msk, r_mj, r_pp = max(ours), max(theirs), max(per_period)
    c_msk, c_mj, c_pp = (max(c[i] for c in cpu) for i in range(3))
    print(f"{robot.name}: {len(robot.muscles)} muscles, nq {robot.skeleton.nq}, nv {robot.skeleton.nv}; "
          f"{a.seconds:g} s simulated, best of {a.repeats}")
    print(f"  msk collect (plant + ECUs + hand + sensors + recorder), startup excluded: real-time factor "
          f"{r_msk:.1f}x  (runs: {', '.join(f'{x:.1f}' for x in ours)})")
    print(f"  MuJoCo mj_step at 1 ms, spatial tendons with wraps, Python loop:       real-time factor "
          f"{r_mj:.1f}x  (runs: {', '.join(f'{x:.1f}' for x in theirs)})")
    print(f"  ratio msk / MuJoCo: {r_msk / r_mj:.2f}  (issue 18 target >= 0.5)")
    print(f"  msk collect, the per-period host loop (blocks=False, the reference path): real-time factor "
          f"{r_pp:.1f}x  (runs: {', '.join(f'{x:.1f}' for x in per_period)}), ratio {r_pp / r_mj:.2f}")
    print(f"  the same in CPU time (robot s per CPU s of the process, best of {a.repeats}): msk collect {c_msk:.1f}x, "
          f"MuJoCo {c_mj:.1f}x, ratio {c_msk / c_mj:.2f}; per-period host loop {c_pp:.1f}x, ratio {c_pp / c_mj:.2f}")
    print(f"  the compiled physics alone (one Plant.run_ticks call, CPU time): {phys * 1e6:.2f} us per ECU tick, "
          f"MuJoCo {mj_step * 1e6:.2f} us per step: ratio of rates {mj_step / phys:.2f} (msk's floor)")


if __name__ == "__main__":
    from _main import run  # (benchmarks/: the script's directory is on sys.path)

    run(main)
