"""Benchmark of msk fit-jacobian (issue 5): fit time and the per-call time of MuscleModel.jacobian.

    python benchmarks/bench_fit.py                     # 60 000 synthetic Anthrob samples (20 min at 50 Hz)
    python benchmarks/bench_fit.py --session s.parquet # a recorded session (e.g. from msk collect)
    python benchmarks/bench_fit.py --model robots/anthrob/model --session s.parquet
                                                       # only the call times of a fitted model (no fit)

Prints the fit wall and CPU time (torch threads: --threads, default msk's automatic choice; issue 18's target:
<= 45 s for 60 000 samples of 11 muscles on 2 cores), also as a multiple of a reference training step measured
in the same run, the per-call time of ``jacobian(alpha)`` and ``lengths(alpha)`` (target: <= 50 us),
and the accuracy against the exact path model (validation RMSE, Jacobian MAE on covered poses).
Call times are the minimum over --repeats runs of --calls calls each (the machine is shared) and their
median.  Asserts nothing about time.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default="anthrob")
    ap.add_argument("--session", type=Path, default=None, help="a session/1 file (default: synthetic)")
    ap.add_argument("--duration", type=float, default=1200.0, help="synthetic session length [s]")
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: msk's MLPSettings)")
    ap.add_argument("--batch", type=int, default=None, help="MLP minibatch (default: msk's MLPSettings)")
    ap.add_argument("--lr", type=float, default=None, help="MLP peak learning rate (default: msk's MLPSettings)")
    ap.add_argument("--epochs", type=int, default=None, help="MLP epochs (default: msk's MLPSettings)")
    ap.add_argument("--no-plots", action="store_true", help="time writing the model without the PNG plots")
    ap.add_argument("--calls", type=int, default=5000)
    ap.add_argument("--repeats", type=int, default=7, help="timing runs (min and median reported)")
    ap.add_argument("--model", type=Path, default=None,
                    help="time the calls of this fitted model directory only (poses from --session, else "
                         "random poses of the robot's workspace); no fit")
    a = ap.parse_args()
    if a.model is not None:
        time_model(a)
        return

    from fit_synth import exact_paths, write_synthetic_session

    from msk import load_robot
    from msk.fit.fitting import FitSettings, fit_muscle_model
    from msk.fit.metrics import jacobian_errors
    from msk.fit.mlp import MLPSettings
    from msk.io.session import read_session

    robot = load_robot(a.robot)
    with tempfile.TemporaryDirectory() as tmp:
        path = a.session
        if path is None:
            path = Path(tmp) / "synthetic.parquet"
            t0 = time.perf_counter()
            write_synthetic_session(path, robot, duration=a.duration, seed=11)
            print(f"synthetic session: {a.duration:.0f} s at 50 Hz written in {time.perf_counter() - t0:.1f} s")
        session = read_session(path, robot)
        given = {k: getattr(a, k) for k in ("threads", "batch", "lr", "epochs") if getattr(a, k) is not None}
        settings = FitSettings(mlp=MLPSettings(**given))
        a.threads = settings.mlp.threads
        from msk.fit.mlp import auto_threads

        threads = settings.mlp.threads or auto_threads()
        ref0 = reference_step(threads)
        t0, c0 = time.perf_counter(), time.process_time()
        res = fit_muscle_model([session], robot, settings)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        from msk.fit.artifact import write_artifact

        t1, c1 = time.perf_counter(), time.process_time()
        write_artifact(res, Path(tmp) / "model", plots=not a.no_plots)
        wall_w, cpu_w = time.perf_counter() - t1, time.process_time() - c1
        ref = min(ref0, reference_step(threads))
        print(f"reference (same run, before and after the fit): one Adam step of 19 stacked 2x32 tanh networks on "
              f"2048 samples, torch threads {threads}: {ref * 1e3:.1f} ms; the fit took {wall / ref:.0f} of them "
              f"(wall), the MLP stage {res.timings.get('mlp', float('nan')) / ref:.0f}")
    print(f"fit: {len(session)} samples x {len(robot.muscles)} muscles: wall {wall:.1f} s, CPU {cpu:.1f} s "
          f"(torch threads {a.threads}); stages: "
          + ", ".join(f"{k} {v:.1f} s" for k, v in res.timings.items()))
    print(f"writing the model directory{'' if a.no_plots else ' with plots'}: wall {wall_w:.1f} s, CPU {cpu_w:.1f} s; "
          f"load average {os.getloadavg()[0]:.2f} (1 min) at the end")
    rm = np.array([f.rmse for f in res.muscles])
    print(f"validation RMSE [mm]: max {rm.max() * 1e3:.3f}, mean {rm.mean() * 1e3:.3f}")
    for f in res.muscles:
        print(f"  {f.name:20s} {f.model:10s} {f.detail:42s} RMSE {f.rmse * 1e3:.3f} mm  R^2 {f.r2:.6f}")

    d = res.data
    A = d.alpha[np.flatnonzero(d.val_rows)[::20]]
    A = A[np.asarray(res.model.in_domain(A))]
    paths = exact_paths(robot)
    e = jacobian_errors(res.model.jacobian_batch(A), np.array([paths.jacobian(x) for x in A]), A,
                        res.model.span)
    print(f"Jacobian MAE vs exact L on {e.n} covered validation poses [mm/rad]: mean over muscles "
          f"{e.mean * 1e3:.3f}, worst muscle {e.mae.max() * 1e3:.3f}, over all entries {e.mae_all * 1e3:.3f}")
    print("  per muscle: " + ", ".join(f"{n} {v * 1e3:.3f}" for n, v in zip(robot.muscle_names, e.mae,
                                                                                  strict=True)))

    time_calls(res.model, d.alpha[np.linspace(0, d.n - 1, 100).astype(int)], a.calls, a.repeats)


def reference_step(threads: int, steps: int = 20) -> float:
    """Wall time [s] of one training step of a fixed stacked network (19 networks of 2 x 32 tanh, 16 inputs,
    a batch of 2048, Adam) with ``threads`` torch threads: the reference the fit time is divided by, measured
    in the same run (the machine's load moves absolute times)."""
    import torch

    old = torch.get_num_threads()
    torch.set_num_threads(int(threads))
    try:
        g = torch.Generator().manual_seed(0)
        G, nf, H, B = 19, 16, 32, 2048
        x, y = torch.randn(B, nf, generator=g), torch.randn(B, G, 1, generator=g)
        P = [(torch.randn(*s, generator=g) * 0.1).requires_grad_()
             for s in ((G, nf, H), (G, 1, H), (G, H, H), (G, 1, H), (G, H, 1), (G, 1, 1))]
        opt = torch.optim.Adam(P, lr=1e-3)

        def step() -> None:
            h = torch.tanh(torch.baddbmm(P[1], x.unsqueeze(0).expand(G, -1, -1), P[0]))
            h = torch.tanh(torch.baddbmm(P[3], h, P[2]))
            loss = ((torch.baddbmm(P[5], h, P[4]).permute(1, 0, 2) - y) ** 2).sum()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()

        for _ in range(3):
            step()
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            for _ in range(steps):
                step()
            best = min(best, (time.perf_counter() - t0) / steps)
        return float(best)
    finally:
        torch.set_num_threads(old)


def time_calls(mm, poses: np.ndarray, calls: int, repeats: int) -> None:  # type: ignore[no-untyped-def]
    """Per-call time of jacobian(alpha), lengths(alpha) and lengths_and_jacobian(alpha) over ``poses``."""
    for p in poses[:10]:
        mm.jacobian(p)
    for name, fn in (("jacobian", mm.jacobian), ("lengths", mm.lengths),
                     ("lengths_and_jacobian", mm.lengths_and_jacobian)):
        runs = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for k in range(calls):
                fn(poses[k % len(poses)])
            runs.append((time.perf_counter() - t0) / calls * 1e6)
        print(f"{name}(alpha): {min(runs):.1f} us per call (min of {repeats} x {calls} calls; median "
              f"{float(np.median(runs)):.1f} us; target <= 50 us)")


def time_model(a: argparse.Namespace) -> None:
    import warnings

    from fit_synth import random_poses

    from msk import load_robot
    from msk.fit import load_muscle_model
    from msk.io.session import read_session

    mm = load_muscle_model(a.model)
    robot = load_robot(mm.robot_name)
    if a.session is not None:
        alpha = np.asarray(read_session(a.session, robot).alpha)
        poses = alpha[np.linspace(0, len(alpha) - 1, 100).astype(int)]
        src = f"100 poses of {a.session}"
    else:
        poses = random_poses(robot, 100, np.random.default_rng(0), shrink=0.8)
        src = "100 random poses"
    print(f"{mm.describe()} ({a.model}); {src}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        time_calls(mm, poses, a.calls, a.repeats)


if __name__ == "__main__":
    from _main import run  # (benchmarks/: the script's directory is on sys.path)

    run(main)
