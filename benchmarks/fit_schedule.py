"""The MLP training of msk fit-jacobian alone, on the inputs a session gives it: CPU time and per-muscle
validation RMSE for several training seeds or settings (issue 18: the accuracy's own noise, and what a
cheaper schedule costs).

    python benchmarks/fit_schedule.py SESSION [--robot anthrob] [--seeds 0 1 2] [--set epochs=100 lr=0.005]

The session is prepared once (samples, pose delay, polynomial base: what ``fit_muscle_model`` hands to
``train_mlp_stack``); then the networks are trained once per seed with ``MLPSettings(seed=s, **set)``.
The RMSE per muscle is the validation RMSE of its ensemble mean, exactly as the fitted model adds it
(with one session the polynomial part is the same for every seed).  Prints the spread over the seeds.
Asserts nothing about time.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np


def capture(session: Path, robot_name: str) -> tuple[dict[str, np.ndarray], list[str]]:
    """The arguments ``fit_muscle_model`` passes to ``train_mlp_stack`` (default FitSettings)."""
    import msk.fit.mlp as mlp_module
    from msk import load_robot
    from msk.fit.dataset import load_sessions
    from msk.fit.fitting import FitSettings, fit_muscle_model

    got: dict[str, np.ndarray] = {}

    class Captured(Exception):
        pass

    def grab(F, targets, train, val, fmask, settings, target_scale=None, progress=None):  # type: ignore[no-untyped-def]
        got.update(F=F, targets=targets, train=train, val=val, fmask=fmask, tscale=target_scale)
        raise Captured

    robot = load_robot(robot_name)
    real = mlp_module.train_mlp_stack
    mlp_module.train_mlp_stack = grab
    try:
        fit_muscle_model(load_sessions([session], robot), robot, FitSettings())
    except Captured:
        pass
    finally:
        mlp_module.train_mlp_stack = real
    names = [robot.muscles[i].name for i in range(len(robot.muscles)) if len(robot.muscles[i].joints) > 1
             or any(robot.skeleton.joint(j).kind == "spherical" for j in robot.muscles[i].joints)]
    return got, names


def muscle_rmse(d: dict[str, np.ndarray], weights: list[np.ndarray], biases: list[np.ndarray],
                activation: str) -> list[float]:
    """Validation RMSE [m] of each muscle's ensemble mean (networks with the same target are one muscle)."""
    from msk.fit.mlp_stack import MLPStack

    T, tr, va, F = d["targets"], d["train"], d["val"], d["F"]
    G = T.shape[1]
    groups: list[list[int]] = []
    for g in range(G):
        for grp in groups:
            if np.array_equal(tr[:, grp[0], 0], tr[:, g, 0]) and np.array_equal(T[:, grp[0], 0], T[:, g, 0]):
                grp.append(g)
                break
        else:
            groups.append([g])
    stack = MLPStack(weights, biases, np.arange(G)[:, None], activation)
    out = []
    for grp in groups:
        rows = va[:, grp[0], 0]
        y, _ = stack.evaluate(F[rows], jacobian=False)
        out.append(float(np.sqrt(np.mean((y[grp, :, 0].mean(axis=0) - T[rows, grp[0], 0]) ** 2))))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("session", type=Path)
    ap.add_argument("--robot", default="anthrob")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="MLPSettings fields")
    a = ap.parse_args()

    from msk.fit.mlp import MLPSettings, train_mlp_stack

    t0 = time.perf_counter()
    d, names = capture(a.session, a.robot)
    print(f"prepared {d['F'].shape[0]} samples, {d['targets'].shape[1]} networks in {time.perf_counter() - t0:.1f} s")
    kw: dict[str, object] = {}
    for item in a.set:
        k, v = item.split("=", 1)
        cur = getattr(MLPSettings(), k)
        kw[k] = type(cur)(v)
    kw.setdefault("threads", 1)
    rows = []
    for seed in a.seeds:
        st = MLPSettings(**{**kw, "seed": seed})  # type: ignore[arg-type]
        o0, w0 = os.times(), time.perf_counter()
        res = train_mlp_stack(d["F"], d["targets"], d["train"], d["val"], d["fmask"], st, d["tscale"])
        o1, wall = os.times(), time.perf_counter() - w0
        rm = np.array(muscle_rmse(d, res.weights, res.biases, st.activation)) * 1e3
        rows.append(rm)
        print(f"seed {seed}: wall {wall:.1f} s, CPU user {o1.user - o0.user:.1f} s + sys "
              f"{o1.system - o0.system:.1f} s, load average {os.getloadavg()[0]:.2f}; epochs {res.epochs_run}, "
              f"best epochs {int(res.best_epoch.min())}-{int(res.best_epoch.max())}")
        print("  RMSE [mm]: " + " ".join(f"{x:.4f}" for x in rm) + f"  mean {rm.mean():.4f}")
    R = np.array(rows)
    print("muscles: " + ", ".join(names))
    if len(R) > 1:
        print("spread over seeds (max - min) [mm]: " + " ".join(f"{x:.4f}" for x in np.ptp(R, axis=0))
              + f"  mean {np.ptp(R.mean(axis=1)):.4f}")
        sd = R.std(axis=0, ddof=1)
        print("mean +- 2 sd [mm]: " + " ".join(f"{m:.4f}+-{2 * s:.4f}" for m, s in zip(R.mean(axis=0), sd,
                                                                                        strict=True)))


if __name__ == "__main__":
    from _main import run  # (benchmarks/: the script's directory is on sys.path)

    run(main)
