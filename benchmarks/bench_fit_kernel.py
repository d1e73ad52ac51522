"""Where the time of one fitted-model evaluation (lengths and Jacobian together) goes, measured in one run.
Prints figures and ratios; asserts nothing about time.

    python benchmarks/bench_fit_kernel.py [--model DIR] [--poses 200] [--seed 0]

The rows are differences of timed calls, each timed call the best of ``--reps`` passes over the poses, the
median over the poses (a pose is ``neutral (+) 0.3 N(0, 1)`` per velocity direction):

* the Python wrapper: ``MuscleModel.lengths_and_jacobian`` minus the kernel called on preallocated outputs;
* the call: the kernel on the same tables with every count zeroed (argument passing, the work row), or, for
  the former kernel (``evaluate(alpha, *packed, jacobian)``, 23 arguments, returning new arrays), an empty
  numba function of the same arguments that returns new arrays of the same shapes;
* inputs and polynomial values: the kernel without networks and derivatives minus the call;
* the networks' forward passes: the kernel without derivatives minus the kernel without derivatives and
  without networks;
* the derivatives (backward passes, polynomial gradients, velocity map): the kernel minus the kernel without
  derivatives;
* weights in L1: the kernel with every network reading the first network's weights (same arithmetic, the
  weights in L1 instead of L2; the new kernel only): what the weights' transfer from L2 costs.

The floor: one numpy matrix-vector product with the kernel's multiply-add count (new kernel only).
Works on the former kernel too (run it with PYTHONPATH on a checkout of an older commit).
"""

from __future__ import annotations

import argparse
import os
import time
import warnings

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402


def _time(fn, poses, reps: int) -> float:  # type: ignore[no-untyped-def]
    """Median over the poses of the best of ``reps`` single calls [us]."""
    best = np.full(len(poses), np.inf)
    for _ in range(reps):
        for i, a in enumerate(poses):
            t0 = time.perf_counter()
            fn(a)
            best[i] = min(best[i], time.perf_counter() - t0)
    return float(np.median(best)) * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default=None, help="fitted model DIR (default: the Anthrob's shipped model)")
    ap.add_argument("--poses", type=int, default=200)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    from msk.fit import compiled, load_muscle_model
    from msk.model.robot import load_robot

    robot = load_robot("anthrob")
    mm = load_muscle_model(args.model or robot.file("model"))
    sk = robot.skeleton if args.model is None else load_robot(mm.robot_name).skeleton
    rng = np.random.default_rng(args.seed)
    neutral = np.asarray(sk.neutral() if callable(sk.neutral) else sk.neutral, dtype=float)
    poses = [np.ascontiguousarray(sk.integrate(neutral, 0.3 * rng.normal(size=sk.nv))) for _ in range(args.poses)]
    warnings.simplefilter("ignore")
    rows: list[tuple[str, float]] = []
    whole = _time(mm.lengths_and_jacobian, poses, args.reps)
    new = hasattr(compiled, "multiply_adds")
    if new:
        pk = mm._packed
        l, L = np.empty(pk.m), np.empty((pk.m, pk.nv))

        def kern(ints, jac):  # type: ignore[no-untyped-def]
            return lambda a: compiled.evaluate(a, ints, pk.flts, l, L, jac)

        def tables(**counts: int) -> np.ndarray:
            t = pk.ints.copy()
            for key, val in counts.items():
                t[getattr(compiled, key)] = val
            return t
        empty = tables(_NJ=0, _NC=0, _NMONO=0, _NBATCH=0, _NDE=0, _M=0)
        nonets = tables(_NBATCH=0)
        same = pk.ints.copy()                              # every network reads network 0's weights
        I = pk.ints                                                                  # noqa: E741
        to, ntw = int(I[compiled._I_NETS]), int(I[compiled._NTW])
        for k in range(int(I[compiled._NNETS])):
            for col in (compiled._T_W, compiled._T_NR, compiled._T_ROWS):
                same[to + k * ntw + col] = I[to + col]
        t_k, t_kn = _time(kern(pk.ints, True), poses, args.reps), _time(kern(pk.ints, False), poses, args.reps)
        t_call = _time(kern(empty, False), poses, args.reps)
        t_nnn = _time(kern(nonets, False), poses, args.reps)
        t_l1 = _time(kern(same, True), poses, args.reps)
    else:                                                  # the former kernel: evaluate(alpha, *packed, jac)
        from numba import njit

        pk = tuple(mm._packed)
        m, nv = mm.m, mm.nv
        nets_at = list(mm._packed._fields).index("nets")

        @njit
        def call(alpha, joints, jG, PtanT, center, iscale, z_lo, z_hi, pidx, dmax, CstT, W0, W0T,  # type: ignore
                 hw, hwT, hb, ow, orow, nets, n_in, nv_, hmax, jacobian):
            return np.zeros(m), np.zeros((m, nv)), False
        nonets_pk = tuple(np.ascontiguousarray(x[:0]) if i == nets_at else x for i, x in enumerate(pk))
        t_k = _time(lambda a: compiled.evaluate(a, *pk, True), poses, args.reps)
        t_kn = _time(lambda a: compiled.evaluate(a, *pk, False), poses, args.reps)
        t_call = _time(lambda a: call(a, *pk, True), poses, args.reps)
        t_nnn = _time(lambda a: compiled.evaluate(a, *nonets_pk, False), poses, args.reps)
        t_l1 = float("nan")
    rows += [("the whole call, lengths_and_jacobian(alpha)", whole),
             ("  the Python wrapper (checks, the two result arrays)", whole - t_k),
             ("  the kernel", t_k),
             ("    the call (arguments, allocation)", t_call),
             ("    inputs and polynomial values", t_nnn - t_call),
             ("    the networks' forward passes", t_kn - t_nnn),
             ("    the derivatives (backward passes, gradients, velocity map)", t_k - t_kn),
             ("  lengths alone (the kernel without derivatives)", t_kn)]
    if new:
        rows.append(("  the kernel with every network on one network's weights (L1)", t_l1))
    n_nets = sum(st._G for st in mm.mlps)
    print(f"{mm.describe()}; {n_nets} networks; kernel {'new' if new else 'former'}; {len(poses)} poses")
    for name, t in rows:
        print(f"  {name:68s} {t:7.2f} us")
    if new:
        macs = compiled.multiply_adds(pk)
        k = int(round(np.sqrt(macs)))
        M, x = rng.normal(size=(k, k)), rng.normal(size=k)
        t_floor = _time(lambda a: np.dot(M, x), poses, args.reps)
        print(f"  {macs} multiply-adds, {pk.flts.nbytes / 1024:.0f} kB of tables; the floor, one {k} x {k} numpy "
              f"matrix-vector product: {t_floor:.2f} us; the whole call / floor {whole / t_floor:.2f}, "
              f"the kernel / floor {t_k / t_floor:.2f}; weights from L2 cost {t_k - t_l1:.2f} us")


if __name__ == "__main__":
    main()
