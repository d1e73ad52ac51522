"""The host step against its physical floor (issue 18), measured in one run.  Prints figures and ratios;
asserts nothing about time.

    python benchmarks/bench_host.py [--robot anthrob] [--controller dsc-adaptive] [--jacobian DIR|geometric]
                                    [--repeat 1] [--seed 0]

1. The host step: ``msk run``'s own loop (:func:`msk.app.run.run_controller` on the simulator with the length
   monitor, as :func:`msk.app.run.execute_run` calls it: the reference, the state estimate with the observer,
   the controller's high-level step, the command, then, outside the step latency, the length monitor's period
   (slip watch, msk.control.adaptation)), its step latency p50 / p99 as the run summary reports it
   (``msk.app.loop.host_loop``: from the call of the period's step to the backend's command).  Then the same
   run without the length monitor (``RunConfig(monitor=False)``).
2. The floor, at every pose of that run: Pinocchio's CRBA (H) and NLE (C v + tau_G) at the pose, and one
   solve of the run's own bounded force-distribution QP (Eq. 5.28, the L and tau the controller solved),
   called directly (no wrapper): quadprog (the thesis' solver, the issue's definition of the floor) and daqp
   (the default solver).  The floor is the median over the poses of CRBA + NLE + QP.
3. The fitted muscle model (when the run uses one): lengths and Jacobian together at the run's poses, the
   compiled kernel (:func:`msk.fit.compiled.evaluate`) against the former numpy evaluation
   (``MuscleModel._single_numpy``) and against a floor of the same arithmetic (one numpy matrix-vector
   product with the kernel's multiply-add count), medians; the 10 us target as a ratio to both
   (:func:`fitted_model`).

``--robot`` takes any robot (a name or a robot.toml) with a control.toml for ``--controller``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402


def _median_time(fn, args_list, reps: int = 3) -> np.ndarray:
    """Per-item wall time [s] of ``fn(*args)``, the smallest of ``reps`` passes over ``args_list``."""
    best = np.full(len(args_list), np.inf)
    for _ in range(reps):
        for i, a in enumerate(args_list):
            t0 = time.perf_counter()
            fn(*a)
            best[i] = min(best[i], time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default="anthrob")
    ap.add_argument("--controller", default="dsc-adaptive")
    ap.add_argument("--jacobian", default=None, help="model DIR or 'geometric' (default: the robot's shipped)")
    ap.add_argument("--control", default=None, help="a control.toml instead of the robot's")
    ap.add_argument("--repeat", type=int, default=1, help="repetitions of the trajectory (default 1)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--components", action="store_true",
                    help="also replay the parts of the controller's step on the run's states (where the time goes)")
    ap.add_argument("--cpu-time", action="store_true",
                    help="also a third run (without the monitor) that records each step's CPU time (thread_time: the "
                         "step without the time it was preempted; its clock reads add ~1 us to the step)")
    ap.add_argument("--profile", action="store_true",
                    help="only the in-loop profile: one more run as msk run does it, its parts timed inside the loop "
                         "(median per call; the timers add ~0.3 us per part)")
    ap.add_argument("--solvers", action="store_true",
                    help="also replay the run's QPs with every solver (time, forces against quadprog's)")
    args = ap.parse_args()

    import daqp
    import pinocchio as pin
    import quadprog

    from msk.app.run import Guard, RunConfig, prepare_run, run_controller

    tmp = Path(tempfile.mkdtemp(prefix="msk-bench-host-"))
    if args.profile:
        profile(args, tmp)
        return
    run = prepare_run(RunConfig(controller=args.controller, robot=args.robot, jacobian=args.jacobian,
                                control=args.control, repeat=args.repeat, seed=args.seed,
                                output=str(tmp / "run.parquet")))
    ctl = run.controller
    # record the QPs the controller solves (a reference to its arrays: no copy, no time to speak of)
    problems: list[tuple[np.ndarray, np.ndarray]] = []
    solve = ctl.distributor.solve

    def recording_solve(L, tau):  # type: ignore[no-untyped-def]
        problems.append((L, tau))
        return solve(L, tau)
    ctl.distributor.solve = recording_solve  # type: ignore[method-assign]
    states: list = []
    step = ctl.step

    def recording_step(state, ref):  # type: ignore[no-untyped-def]
        states.append((state, ref))
        return step(state, ref)
    if args.components:
        ctl.step = recording_step  # type: ignore[method-assign]
    res = run_controller(run.robot, ctl, run.backend, run.trajectory, run.output, "sim", run.observer,
                         Guard(), run.metadata, lengths=run.monitor)
    run.backend.shutdown()
    del ctl.distributor.solve          # the recording wrappers off again (the class's methods)
    if args.components:
        del ctl.step
    lat = res.step_latency
    problems = problems[1:]          # the first is the start-up solve, outside the loop
    print(f"{args.controller} on {run.robot.name} ({run.metadata['msk.kinematics']}, solver "
          f"{ctl.distributor.solver}): {len(problems)} host steps, exit {res.exit_reason}; load average "
          f"{os.getloadavg()[0]:.2f} at the end")
    print(f"  host step (msk run's step latency, with the length monitor): p50 {lat['p50'] * 1e6:.1f} us, "
          f"p99 {lat['p99'] * 1e6:.1f} us")
    dq = [round(r["dq_mean"], 4) for r in res.metrics]
    print(f"  tracking: mean ||dq|| per repetition {dq} rad, QP fallbacks "
          f"{ctl.summary().get('qp_fallbacks')}")
    # the same run without the length monitor: the controller's part of the step alone
    run2 = prepare_run(RunConfig(controller=args.controller, robot=args.robot, jacobian=args.jacobian,
                                 control=args.control, repeat=args.repeat, seed=args.seed,
                                 output=str(tmp / "run2.parquet"), monitor=False))
    res2 = run_controller(run2.robot, run2.controller, run2.backend, run2.trajectory, run2.output, "sim",
                          run2.observer, Guard(), run2.metadata)
    run2.backend.shutdown()
    lat2 = res2.step_latency
    dq2 = [round(r["dq_mean"], 4) for r in res2.metrics]
    print(f"  host step without the length monitor: p50 {lat2['p50'] * 1e6:.1f} us, p99 {lat2['p99'] * 1e6:.1f} us "
          f"(tracking {dq2} rad); load average {os.getloadavg()[0]:.2f} at the end")
    lat3 = cpu3 = None
    if args.cpu_time:
        run3 = prepare_run(RunConfig(controller=args.controller, robot=args.robot, jacobian=args.jacobian,
                                     control=args.control, repeat=args.repeat, seed=args.seed,
                                     output=str(tmp / "run3.parquet"), monitor=False))
        res3 = run_controller(run3.robot, run3.controller, run3.backend, run3.trajectory, run3.output, "sim",
                              run3.observer, Guard(), run3.metadata, cpu_time=True)
        run3.backend.shutdown()
        lat3, cpu3 = res3.step_latency, res3.extra["step_cpu_time"]
        print(f"  without the monitor, CPU time recorded: step latency p50 {lat3['p50'] * 1e6:.1f} us, p99 "
              f"{lat3['p99'] * 1e6:.1f} us; the step's CPU time p50 {cpu3['p50'] * 1e6:.1f} us, p99 "
              f"{cpu3['p99'] * 1e6:.1f} us; load average {os.getloadavg()[0]:.2f} at the end")

    # the poses of the run (the log: estimated configuration and velocity per period)
    from msk.io.runlog import read_run_log

    frame = read_run_log(run.output).frame
    sk = run.robot.skeleton
    qcols, vcols = [], []
    for j in sk.joints:
        if j.is_spherical:
            qcols += [f"q.{j.name}.{c}" for c in "xyzw"]
            vcols += [f"v.{j.name}.{c}" for c in "xyz"]
        else:
            qcols.append(f"q.{j.name}")
            vcols.append(f"v.{j.name}")
    Q = np.ascontiguousarray(frame[qcols].to_numpy(dtype=float))
    V = np.ascontiguousarray(np.nan_to_num(frame[vcols].to_numpy(dtype=float)))
    n = min(len(Q), len(problems))
    Q, V, problems = Q[:n], V[:n], problems[:n]
    model, data = sk.model, sk.data
    crba = _median_time(lambda q: pin.crba(model, data, q), [(q,) for q in Q])
    nle = _median_time(lambda q, v: pin.nonLinearEffects(model, data, q, v), list(zip(Q, V, strict=True)))
    m = ctl.m
    lo, hi = ctl.distributor.f_min, ctl.distributor.f_max
    P = np.diag(np.asarray(2.0 * ctl.distributor.weights ** 2))
    qv = np.zeros(m)
    Cb = np.vstack([np.eye(m), -np.eye(m)]).T                     # bounds as quadprog inequalities
    bb = np.concatenate([lo, -hi])
    nv = problems[0][1].shape[0]
    qp_args = []
    for L, tau in problems:
        qp_args.append((np.ascontiguousarray(np.hstack([-np.asarray(L), Cb])), np.concatenate([tau, bb])))

    def quadprog_solve(C, b):  # type: ignore[no-untyped-def]
        try:
            return quadprog.solve_qp(P, qv, C, b, nv)
        except ValueError:        # an infeasible pose: it took its time too
            return None
    t_qp = _median_time(quadprog_solve, qp_args)
    bu = np.concatenate([hi, np.zeros(nv)])
    bl = np.concatenate([lo, np.zeros(nv)])
    sense = np.zeros(m + nv, dtype=np.intc)
    sense[m:] = 5
    d_args = []
    for L, tau in problems:
        u, lw = bu.copy(), bl.copy()
        u[m:] = tau
        lw[m:] = tau
        d_args.append((np.ascontiguousarray(-np.asarray(L).T), u, lw))
    t_daqp = _median_time(lambda A, u, lw: daqp.solve(P, qv, A, u, lw, sense), d_args)
    floor_qp = float(np.median(crba + nle + t_qp))
    floor_daqp = float(np.median(crba + nle + t_daqp))
    print(f"  floor per pose (medians): CRBA {np.median(crba) * 1e6:.2f} us, NLE {np.median(nle) * 1e6:.2f} us, "
          f"QP quadprog {np.median(t_qp) * 1e6:.2f} us, QP daqp {np.median(t_daqp) * 1e6:.2f} us")
    rows = [("msk run", lat), ("without the monitor", lat2)] + ([("its CPU time", cpu3)] if cpu3 else [])
    for what, lt in rows:
        for name, fl in (("quadprog", floor_qp), ("daqp", floor_daqp)):
            print(f"  {what:19s} floor with {name:8s} {fl * 1e6:6.2f} us: p50 / floor {lt['p50'] / fl:5.1f} "
                  f"(target <= 6), p99 / floor {lt['p99'] / fl:5.1f} (target <= 15)")

    kin = ctl.kin
    if hasattr(kin, "_single_numpy"):
        fitted_model(getattr(kin, "base", kin), Q)
        if getattr(kin, "base", kin) is not kin:     # the run's length monitor wraps the model (its cache)
            t_w = _median_time(kin.lengths_and_jacobian, [(q,) for q in Q])
            print(f"    through the run's {type(kin).__name__} (the length monitor's per-pose cache, a new pose "
                  f"at every call; read-only, not copied since 24 Dec): {np.median(t_w) * 1e6:.2f} us")
    else:
        t_j = _median_time(kin.jacobian, [(q,) for q in Q])
        print(f"  muscle Jacobian ({type(kin).__name__}): {np.median(t_j) * 1e6:.2f} us")
    if args.components:
        components(ctl, sk, states, problems)
    if args.solvers:
        solvers(ctl, problems)


def profile(args, tmp: Path) -> None:  # type: ignore[no-untyped-def]
    """The parts of the host step timed inside msk run's loop (a run with the length monitor, as execute_run):
    a timer around each part (reference, state estimate, length monitor, controller step and, inside those, the
    fitted model's kernel, the force distribution and its daqp call, the friction networks), median per call.
    Works on older versions of msk too (a part it does not have is left out)."""
    import functools

    import daqp

    import msk.app.run as app_run
    import msk.control.trajectory as traj_mod
    from msk.app.run import Guard, RunConfig, prepare_run, run_controller

    times: dict[str, list[float]] = {}

    def timed(fn, label):  # type: ignore[no-untyped-def]
        @functools.wraps(fn)
        def w(*a, **k):  # type: ignore[no-untyped-def]
            t0 = time.perf_counter()
            out = fn(*a, **k)
            times.setdefault(label, []).append(time.perf_counter() - t0)
            return out
        return w

    run = prepare_run(RunConfig(controller=args.controller, robot=args.robot, jacobian=args.jacobian,
                                control=args.control, repeat=args.repeat, seed=args.seed,
                                output=str(tmp / "profile.parquet")))
    ctl, mon = run.controller, run.monitor
    parts = [(traj_mod.ReferenceGenerator, "at", "reference (Eq. 5.37-5.39)"),
             (app_run.StateEstimator, "estimate", "state estimate (observer Eq. 8.2)"),
             (ctl, "step", "controller.step")]
    if mon is not None:
        parts += [(mon, "observe", "length monitor (observe)"),
                  (mon.basis, "features", "  its chart features (ChartBasis.features)"),
                  (mon.sensor, "measure", "  its measured lengths (sensor.measure, Eq. 4.30)"),
                  (mon, "_detect", "  its slip windows (_detect)"),
                  (mon, "_flush", "  its least squares (_flush, every solve_every)"),
                  (mon, "_solve", "  its solve (_solve, every solve_every)")]
    base = getattr(mon, "base", None) if mon is not None else None
    kin = base if base is not None else ctl.kin
    name = "lengths_and_jacobian" if hasattr(kin, "lengths_and_jacobian") else "jacobian"
    parts += [(kin, name, "  fitted model kernel (" + name + ")"),
              (ctl.distributor, "solve", "  force distribution (solve)"),
              (daqp, "solve", "    daqp.solve"),
              (ctl.distributor, "_daqp_model_solve", "    daqp (its Model: update + solve)"),
              (ctl.distributor, "_solve_daqp_direct", "    daqp's C functions (fill, solve, finish: one call)"),
              (ctl, "add_friction" if hasattr(ctl, "add_friction") else "friction_terms", "  friction networks")]
    saved = []
    for obj, attr, label in parts:
        if hasattr(obj, attr):
            saved.append((obj, attr, vars(obj).get(attr)))   # a class's / module's own entry, an instance's none
            setattr(obj, attr, timed(getattr(obj, attr), label))
    try:
        res = run_controller(run.robot, ctl, run.backend, run.trajectory, run.output, "sim", run.observer, Guard(),
                             run.metadata, lengths=mon)
    finally:
        run.backend.shutdown()
        for obj, attr, orig in saved:
            if orig is not None:
                setattr(obj, attr, orig)
            else:
                delattr(obj, attr)
    lat = res.step_latency
    print(f"{args.controller} on {run.robot.name}, in-loop profile (msk run's loop with the length monitor, timers "
          f"on): step latency p50 {lat['p50'] * 1e6:.1f} us, p99 {lat['p99'] * 1e6:.1f} us; load average "
          f"{os.getloadavg()[0]:.2f} at the end")
    for label, t in times.items():
        x = np.array(t[1:]) * 1e6                      # the first call (start-up) left out
        print(f"  {label:42s} {len(x):5d} calls, median {np.median(x):7.1f} us")


def fitted_model(kin, Q: np.ndarray) -> None:  # type: ignore[no-untyped-def]
    """Section 3: lengths and Jacobian together at the run's poses (the fitted model itself, not the run's
    length monitor around it), the compiled kernel against its two references measured in this run (per
    call the best of 3 passes, the median over the poses):

    * the former numpy evaluation (``MuscleModel._single_numpy``: lengths, then the Jacobian);
    * the floor: one numpy matrix-vector product (BLAS dgemv, one call) with the kernel's multiply-add count
      (:func:`msk.fit.compiled.multiply_adds`, a k x k float64 matrix, each weight read once, from cache).

    The 10 us target is printed as a ratio to both, so that it can be checked against a run on another load.
    """
    from msk.fit import compiled

    poses = [(q,) for q in Q]
    t_new = _median_time(kin.lengths_and_jacobian, poses)

    def old(q):  # type: ignore[no-untyped-def]
        kin._single_numpy(q, False)
        kin._single_numpy(q, True, lengths=False)
    t_old = _median_time(old, poses)
    t_old_j = _median_time(lambda q: kin._single_numpy(q, True, lengths=False), poses)
    t_len = _median_time(kin.lengths, poses)
    macs = compiled.multiply_adds(kin._packed)
    k = int(round(np.sqrt(macs)))
    rng = np.random.default_rng(0)
    M, x = rng.normal(size=(k, k)), rng.normal(size=k)
    t_floor = _median_time(lambda i: np.dot(M, x), [(i,) for i in range(len(poses))])
    err_l = err_j = 0.0
    for (q,) in poses[:: max(1, len(poses) // 200)]:
        ln, Jn = kin.lengths_and_jacobian(q)
        lo_, _ = kin._single_numpy(q, False)
        _, Jo = kin._single_numpy(q, True, lengths=False)
        err_l = max(err_l, float(np.max(np.abs(ln - lo_)) / np.max(np.abs(lo_))))
        err_j = max(err_j, float(np.max(np.abs(Jn - Jo)) / np.max(np.abs(Jo))))
    new, old_, floor = (float(np.median(t)) for t in (t_new, t_old, t_floor))
    target = 10e-6
    print(f"  fitted model, lengths + Jacobian ({kin.m} muscles, {macs} multiply-adds): compiled {new * 1e6:.2f} us, "
          f"target <= 10 us: {'met' if new <= target else 'NOT met'} (lengths alone {np.median(t_len) * 1e6:.2f} us)")
    print(f"    against the former numpy evaluation {old_ * 1e6:.2f} us (Jacobian alone {np.median(t_old_j) * 1e6:.2f} "
          f"us): numpy / compiled {old_ / new:.1f}, the target is numpy / {old_ / target:.1f}")
    print(f"    against the floor, one {k} x {k} numpy matrix-vector product ({k * k} multiply-adds) "
          f"{floor * 1e6:.2f} us: compiled / floor {new / floor:.2f}, the target is floor x {target / floor:.2f}")
    print(f"    max difference relative to the largest entry: lengths {err_l:.1e}, Jacobian {err_j:.1e}")


def solvers(ctl, problems) -> None:  # type: ignore[no-untyped-def]
    """The run's QPs with each solver of [force_distribution]: time per solve, forces against quadprog's."""
    from msk.control.force_distribution import ForceDistributor

    print("  the run's QPs by solver (ForceDistributor.solve, median of the best of 3 passes):")
    ref = None
    for name, kw in (("quadprog", {"solver": "quadprog"}), ("daqp, warm start", {"solver": "daqp"}),
                     ("daqp, cold", {"solver": "daqp", "warm_start": False}),
                     ("proxsuite, warm start", {"solver": "proxsuite"})):
        best = None
        for _ in range(3):
            d = ForceDistributor(ctl.distributor.f_min, ctl.distributor.f_max, ctl.distributor.weights, **kw)
            t, f = [], []
            for L, tau in problems:
                t0 = time.perf_counter()
                f.append(d.solve(L, tau).f)
                t.append(time.perf_counter() - t0)
            best = np.array(t) if best is None else np.minimum(best, t)
        F = np.array(f)
        ref = F if ref is None else ref
        print(f"    {name:24s} {np.median(best) * 1e6:7.1f} us, max |f - f_quadprog| {np.abs(F - ref).max():.1e} N, "
              f"fallbacks {d.stats.fallbacks}")


def components(ctl, sk, states, problems) -> None:  # type: ignore[no-untyped-def]
    """Median time per call of the parts of the controller's step, replayed on the run's states."""
    import copy

    from msk.control.force_distribution import ForceDistributor

    print("  components of the controller's step, replayed on the run's states (median per call, best of 3):")
    args = [(s,) for s, _ in states]
    rows = [("fitted model / kinematics: jacobian", lambda s: ctl.kin.jacobian(s.alpha)),
            ("fitted model / kinematics: lengths", lambda s: ctl.kin.lengths(s.alpha)),
            ("mass matrix H", lambda s: sk.mass_matrix(s.alpha)),
            ("Coriolis matrix C", lambda s: sk.coriolis_matrix(s.alpha, s.v)),
            ("gravity torque", lambda s: sk.gravity(s.alpha))]
    refs = [r for _, r in states]
    it = iter(range(10 ** 9))
    rows.append(("joint error dq (Eq. 5.23)", lambda s: sk.error(s.alpha, refs[next(it) % len(refs)].alpha)))
    for name in ("jf", "mf"):
        bank = getattr(ctl, name, None)
        if bank is not None:
            b = copy.deepcopy(bank)
            x = (lambda s: s.v) if name == "jf" else (lambda s: s.force)
            rows.append((f"RBF update ({name})", lambda s, b=b, x=x: b.update(x(s), np.zeros(b.n), ctl.host_period)))
    for name, fn in rows:
        print(f"    {name:40s} {np.median(_median_time(fn, args)) * 1e6:8.2f} us")
    d = ForceDistributor(ctl.distributor.f_min, ctl.distributor.f_max, ctl.distributor.weights,
                         ctl.distributor.solver, **({"warm_start": ctl.distributor.warm_start}
                                                    if hasattr(ctl.distributor, "warm_start") else {}))
    t = _median_time(lambda L, tau: d.solve(L, tau), problems)
    print(f"    {'force distribution (' + d.solver + ')':40s} {np.median(t) * 1e6:8.2f} us")
    t = _median_time(lambda s, r: ctl.step(s, r), states, reps=1)
    print(f"    {'the whole controller.step':40s} {np.median(t) * 1e6:8.2f} us")


if __name__ == "__main__":
    from _main import run  # (benchmarks/: the script's directory is on sys.path)

    run(main)
