"""Score a fitted muscle model against the simulator's exact path model (issue 5's acceptance figures).

    python benchmarks/eval_model.py MODEL_DIR SESSION [--robot anthrob] [--poses 500]

Prints the validation figures the fit recorded (Table 4.2 format) and the mean absolute error of the muscle
Jacobian L(alpha) against the exact L of msk/model/path.py on poses of the session (poses inside the covered
workspace by construction), per muscle over the joints it spans, and over all entries.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model", type=Path)
    ap.add_argument("session", type=Path)
    ap.add_argument("--robot", default="anthrob")
    ap.add_argument("--poses", type=int, default=500)
    a = ap.parse_args()

    from msk import load_robot
    from msk.fit import load_muscle_model
    from msk.fit.metrics import jacobian_errors
    from msk.io.session import read_session
    from msk.model.path import MusclePaths

    robot = load_robot(a.robot)
    mm = load_muscle_model(a.model)
    meta = json.loads((a.model / "metadata.json").read_text())
    print("validation (from the fit):")
    for m in meta["metrics"]:
        print(f"  {m['name']:18s} {m['model']:11s} n_val {m['n_val']:6d}  RMSE {m['rmse'] * 1e3:.3f} mm  "
              f"MAE {m['mae'] * 1e3:.3f} mm  R^2 {m['r2']:.6f}")
    s = read_session(a.session, robot)
    idx = np.linspace(0, len(s) - 1, a.poses).astype(int)
    alphas = s.alpha[idx]
    exact = MusclePaths(robot)
    span = np.zeros((len(robot.muscles), robot.skeleton.nv), dtype=bool)
    for i, mu in enumerate(robot.muscles):
        for jn in mu.joints:
            j = robot.skeleton.joint(jn)
            span[i, j.idx_v:j.idx_v + j.nv] = True
    e = jacobian_errors(mm.jacobian, exact.jacobian, alphas, span)
    print(f"Jacobian MAE vs the exact L on {len(alphas)} poses of the session [mm/rad]: "
          f"mean over muscles {1e3 * e.mae.mean():.3f}, worst {1e3 * e.mae.max():.3f}, all entries "
          f"{1e3 * e.mae_all:.3f}")
    print("  " + ", ".join(f"{mu.name} {1e3 * v:.3f}" for mu, v in zip(robot.muscles, e.mae, strict=True)))


if __name__ == "__main__":
    from _main import run  # (benchmarks/: the script's directory is on sys.path)

    run(main)
