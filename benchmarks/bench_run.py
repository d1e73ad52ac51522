"""High-level control step of the controllers on the Anthrob (issue 6): observer, muscle Jacobian, dynamics,
force distribution (QP) and adaptive terms, timed alone (the simulator excluded).  Prints p50/p99/max;
asserts nothing about time.

    python benchmarks/bench_run.py [--controller dsc-adaptive] [--steps 3000] [--jacobian DIR|geometric]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from msk.app.run import RunConfig, prepare_run  # noqa: E402
from msk.control.controller import HostState  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--controller", default="dsc-adaptive")
    ap.add_argument("--robot", default="anthrob")
    ap.add_argument("--jacobian", default=None, help="model DIR or 'geometric' (default: the robot's shipped)")
    ap.add_argument("--steps", type=int, default=3000)
    args = ap.parse_args()
    run = prepare_run(RunConfig(controller=args.controller, robot=args.robot, jacobian=args.jacobian,
                                  output=os.devnull))
    ctl, be, traj, obs = run.controller, run.backend, run.trajectory, run.observer
    sk = run.robot.skeleton
    gen = traj.generator(be.host_period)
    alpha0 = sk.normalize(traj.start)
    f0 = ctl.distributor.solve(ctl.kin.jacobian(alpha0), sk.gravity(alpha0)).f
    meas = be.start(alpha0, forces=f0)
    be.configure(ctl.low_level_mode, ctl.ecu_gains())
    n = min(args.steps, gen.n_ticks)
    lat = np.empty(n)
    import gc

    gc.collect()
    gc.freeze()      # as msk run does: no garbage-collector pauses inside the control loop
    gc.disable()
    for k in range(n):
        ref = gen.at(k)
        t0 = time.perf_counter()
        if obs is not None:
            est = obs.step(meas.alpha, gamma0=ref.a, v_meas=meas.v)
            alpha, v = est.alpha, est.v
        else:
            alpha, v = meas.alpha, meas.v
        cmd = ctl.step(HostState(meas.t, sk.normalize(alpha), np.nan_to_num(v), meas.theta, meas.theta_dot,
                                 meas.force), ref)
        lat[k] = time.perf_counter() - t0
        be.command(cmd.setpoint)
        meas = be.step()
    gc.enable()
    be.shutdown()
    p50, p99 = np.percentile(lat, [50, 99])
    print(f"{args.controller} on {args.robot} ({run.metadata['msk.kinematics']}): high-level step over {n} "
          f"periods: p50 {p50 * 1e3:.3f} ms, p99 {p99 * 1e3:.3f} ms, max {lat.max() * 1e3:.3f} ms "
          f"(period {be.host_period * 1e3:.1f} ms)")


if __name__ == "__main__":
    from _main import run  # (benchmarks/: the script's directory is on sys.path)

    run(main)
