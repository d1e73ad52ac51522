"""Online re-fitting (docs/adaptation.md) on a logged run of the Anthrob, offline.

    python benchmarks/bench_adaptation.py identify PLANT.toml RUN.parquet   # torque errors of the corrections
    python benchmarks/bench_adaptation.py cost RUN.parquet                  # per-period cost of the monitor

``identify``: on the poses and forces of RUN (a frozen-model run on PLANT), the torque error
``mean |(L - L_true)^T f|`` [Nm] of the shipped model, of the moved-anchor correction learned by batch least
squares on the first repetition (on the exact geometric length change and on the measured lengths, several
ridges and pose pairings), of the online monitor replayed over the whole log (as ``msk run --adapt-model``
builds it, from lengths and the momentum balance; from the lengths alone in the anchor subspace and in the
plain polynomial), and of the true anchor displacements (oracle).  ``L_true`` is robot.toml's path model with
PLANT's anchors.

``cost``: per period, the model's Jacobian (the frozen DSC's model call) against the monitor's observe plus
the adapted Jacobian, interleaved in one process [us].
"""

from __future__ import annotations

import sys
import time
import warnings

import numpy as np


def _log(path):
    from msk.io.runlog import read_run_log

    fr = read_run_log(path).frame
    A = fr[[c for c in fr.columns if c.startswith("q.")]].to_numpy()[:, [1, 2, 3, 0, 4]]   # Pinocchio order
    TH = fr[[c for c in fr.columns if c.startswith("theta.")]].to_numpy()
    F = fr[[c for c in fr.columns if c.startswith("force.")]].to_numpy()
    V = fr[[c for c in fr.columns if c.startswith("v.")]].to_numpy()
    return fr["t"].to_numpy(), fr["rep"].to_numpy().astype(int), A, TH, F, V


def identify(plant: str, run: str) -> None:
    from msk.app.run import build_monitor
    from msk.control.adaptation import AdaptedKinematics, LengthMonitor, measured_lengths
    from msk.fit import load_muscle_model
    from msk.model.path import MusclePaths
    from msk.model.robot import load_robot
    from msk.sim.deviation import plant_from_spec

    robot = load_robot("anthrob")
    mm = load_muscle_model(robot.file("model"))
    prob, _, drawn = plant_from_spec(robot, plant, None)
    true, nom = MusclePaths(prob), MusclePaths(robot)
    t, rep, A, TH, F, V = _log(run)
    sk = robot.skeleton
    check = np.arange(10, len(t), 60)

    def torque_error(kin) -> float:
        err = []
        for i in check:
            a = sk.normalize(A[i])
            err.append(np.linalg.norm((kin.jacobian(a) - true.jacobian(a)).T @ F[i]))
        return float(np.mean(err))

    mon = build_monitor(robot, mm, 0.005, True)
    print(f"shipped model (frozen): {torque_error(mm):.4f} Nm")
    adk = AdaptedKinematics(mon)

    def with_w(w) -> float:
        mon.W = np.einsum("mqp,mq->mp", mon.B, w)
        mon._cache = None
        return torque_error(adk)

    dp = np.array([drawn["muscles"][n]["origin_offset"] + drawn["muscles"][n]["insertion_offset"]
                   for n in robot.muscle_names])
    oracle = with_w(np.concatenate([np.zeros((len(dp), 1)), dp], 1))
    print(f"oracle (true anchor displacements in the subspace): {oracle:.4f} Nm")
    # batch least squares on the first repetition
    sel = np.arange(10, min(3000, len(t)), 10)
    LM = measured_lengths(robot, TH, F)
    Psi, Rg, Rm, Rd = [], [], [], []
    for i in sel:
        a = sk.normalize(A[i])
        Psi.append(mon.B @ mon.basis.features(a, jacobian=False)[0])
        lm = mm.lengths(a)
        Rg.append(true.lengths(a) - nom.lengths(a))
        Rm.append(LM[i] - lm)
        Rd.append(LM[i - 3] - lm)
    Psi = np.array(Psi)
    sv = np.linalg.svd(Psi[:, 2], compute_uv=False)
    print("singular values of the features of", robot.muscle_names[2], np.round(sv, 4))

    def batch(R, rho):
        R = np.asarray(R)
        q = Psi.shape[2]
        return np.array([np.linalg.solve(Psi[:, i].T @ Psi[:, i] + rho * np.eye(q), Psi[:, i].T @ R[:, i])
                         for i in range(len(robot.muscles))])
    for rho in (1e-6, 1e-2, 1.0):
        print(f"batch, exact geometric length change, ridge {rho:g}: {with_w(batch(Rg, rho)):.4f} Nm")
    print(f"batch, measured lengths, same period: {with_w(batch(Rm, 1e-6)):.4f} Nm")
    print(f"batch, measured lengths 3 periods before the pose: {with_w(batch(Rd, 1e-6)):.4f} Nm")
    # the online monitor replayed over the whole log: as msk run builds it (lengths and the momentum balance),
    # then from the lengths alone
    m1 = build_monitor(robot, mm, 0.005, True)
    for i in range(len(t)):
        m1.observe(t[i], A[i], TH[i], F[i], rep[i], v=V[i])
    print(f"online replay, lengths and torques (msk run --adapt-model): {torque_error(AdaptedKinematics(m1)):.4f} Nm")
    for name, kw in (("anchors, lengths alone", {}), ("anchors, rho 1e-3", {"rho": 1e-3}),
                     ("anchors, rho 20", {"rho": 20.0}), ("anchors, rho 2000", {"rho": 2000.0})):
        m2 = build_monitor(robot, mm, 0.005, True)
        for k, v in kw.items():
            setattr(m2.s, k, v)
        m2 = LengthMonitor(robot, mm, m2.basis, 0.005, m2.s, applied=True, domain=m2.domain, subspace=m2.B)
        for i in range(len(t)):
            m2.observe(t[i], A[i], TH[i], F[i], rep[i])
        print(f"online replay, {name}: {torque_error(AdaptedKinematics(m2)):.4f} Nm")
    from msk.control.adaptation import AdaptationSettings, ChartBasis

    basis = ChartBasis.for_skeleton(sk, 3, mm.ref_quats, mm.poly_center, mm.poly_scale)
    m3 = LengthMonitor(robot, mm, basis, 0.005, AdaptationSettings(rho=20.0), applied=True, domain=mon.domain)
    for i in range(len(t)):
        m3.observe(t[i], A[i], TH[i], F[i], rep[i])
    print(f"online replay, plain polynomial (degree 3, rho 20): {torque_error(AdaptedKinematics(m3)):.4f} Nm")


def cost(run: str) -> None:
    from msk.app.run import build_monitor
    from msk.control.adaptation import AdaptedKinematics
    from msk.fit import load_muscle_model
    from msk.model.robot import load_robot

    robot = load_robot("anthrob")
    mm = load_muscle_model(robot.file("model"))
    t, rep, A, TH, F, V = _log(run)
    mon = build_monitor(robot, mm, 0.005, True, n_poses=30)
    adk = AdaptedKinematics(mon)
    watch = build_monitor(robot, mm, 0.005, False)
    wk = AdaptedKinematics(watch)
    n = min(len(A), 4000)
    out = {"model jacobian (frozen run)": [], "observe + adapted jacobian (--adapt-model)": [],
           "observe + jacobian (monitor only)": []}
    for k in range(n):
        a = A[k]
        t0 = time.perf_counter()
        mm.jacobian(a)
        t1 = time.perf_counter()
        mon.observe(k * 0.005, a, TH[k], F[k], v=V[k])
        adk.jacobian(a)
        t2 = time.perf_counter()
        watch.observe(k * 0.005, a, TH[k], F[k])
        wk.jacobian(a)
        t3 = time.perf_counter()
        for key, dt in zip(out, (t1 - t0, t2 - t1, t3 - t2), strict=True):
            out[key].append(dt)
    for key, v in out.items():
        us = np.array(v) * 1e6
        print(f"{key}: min {us.min():.0f} us, median {np.median(us):.0f} us, p99 {np.percentile(us, 99):.0f} us")


if __name__ == "__main__":
    warnings.simplefilter("ignore")
    if len(sys.argv) >= 2 and sys.argv[1] == "identify" and len(sys.argv) == 4:
        identify(sys.argv[2], sys.argv[3])
    elif len(sys.argv) >= 2 and sys.argv[1] == "cost" and len(sys.argv) == 3:
        cost(sys.argv[2])
    else:
        sys.exit(__doc__)
