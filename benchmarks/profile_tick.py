"""Where the simulator's compiled ECU tick spends its time (issue 18), part by part.  Prints figures; asserts
nothing about time.

    python benchmarks/profile_tick.py [--robot benchmarks/robots/leg9] [--ticks 20000]

The plant is set up as ``bench_sim_mujoco.py``'s "physics alone" (every muscle force-controlled at 2 N) and
run for 0.2 s; then each part of :func:`msk.sim.kernels.run_period_into` is called ``--ticks`` times from a
compiled loop of its own (no Python between calls) on copies of the plant's arrays, and the whole period is
timed the same way (one ``run_period`` call of ``--ticks`` ticks).  Figures are CPU time per call [us], the
best of five passes.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from msk.model.muscle_geometry import muscle_geometry_into  # noqa: E402
from msk.model.tree import forward_kinematics_into, integrate_config  # noqa: E402
from msk.sim import kernels as kn  # noqa: E402
from msk.sim.dynamics import mass_matrix_and_bias_into  # noqa: E402

LEG9 = str(Path(__file__).resolve().parent / "robots" / "leg9")


@njit(cache=False)
def _loop_ecu(n, mode, gains, setpoint, ecu_state, enabled, mp, theta, i_a, f_drive, f_load, load_end, noise,
              theta_prev, dt, meas, voltage):  # type: ignore[no-untyped-def]
    for _ in range(n):
        kn.ecu_tick(mode, gains, setpoint, ecu_state, enabled, mp, theta, i_a, f_drive, f_load, load_end, noise,
                    theta_prev, dt, meas, voltage)


@njit(cache=False)
def _loop_dynamics(n, parent, kind, idx_q, idx_v, axis, rot0, pos0, inertia, gravity, q, v, H, bias, R, p, zero,
                   e, col, V, A, F):  # type: ignore[no-untyped-def]
    for _ in range(n):
        mass_matrix_and_bias_into(parent, kind, idx_q, idx_v, axis, rot0, pos0, inertia, gravity, q, v, H, bias,
                                  R, p, zero, e, col, V, A, F)


@njit(cache=False)
def _loop_solve(n, H, rhs, dv):  # type: ignore[no-untyped-def]
    a = H.copy()
    b = rhs.copy()
    for _ in range(n):
        a[:, :] = H
        b[:] = rhs
        kn._solve_inplace(a, b, dv)


@njit(cache=False)
def _loop_actuators(n, mp, full, i_a, theta, theta_dot, voltage, f_drive, h):  # type: ignore[no-untyped-def]
    i0, t0, w0 = i_a.copy(), theta.copy(), theta_dot.copy()
    for _ in range(n):
        i_a[:] = i0
        theta[:] = t0
        theta_dot[:] = w0
        kn.actuators_step(mp, full, i_a, theta, theta_dot, voltage, f_drive, h)


@njit(cache=False)
def _loop_integrate(n, kind, idx_q, idx_v, q, v, h, out):  # type: ignore[no-untyped-def]
    for _ in range(n):
        integrate_config(kind, idx_q, idx_v, q, v, h, out)


@njit(cache=False)
def _loop_fk(n, parent, kind, idx_q, axis, rot0, pos0, q, rot, pos, rj, tmp):  # type: ignore[no-untyped-def]
    for _ in range(n):
        forward_kinematics_into(parent, kind, idx_q, axis, rot0, pos0, q, rot, pos, rj, tmp)


@njit(cache=False)
def _loop_geometry(n, parent, kind, idx_q, idx_v, axis, rot0, pos0, mus_i, mus_pts, w_rot, w_radius, q, rot, pos,
                   l, L, wstatus, g_p, g_x, g_c, g_r, g_rj, g_tmp):  # type: ignore[no-untyped-def]
    for _ in range(n):
        muscle_geometry_into(parent, kind, idx_q, idx_v, axis, rot0, pos0, mus_i[0], mus_pts[0], mus_i[1],
                             mus_pts[1], mus_i[3], mus_i[2], mus_pts[2], w_rot, w_radius, mus_i[4:], q, rot,
                             pos, l, L, wstatus, g_p, g_x, g_c, g_r, g_rj, g_tmp)


@njit(cache=False)
def _loop_forces(n, mp, theta, l, L, v, q, kind, idx_q, idx_v, jf, teps, lim, lim_k, lim_c, hand_on, hand_q,
                 hand_v, hand_k, hand_c, tau_ext, f_drive, f_load, tau, damp):  # type: ignore[no-untyped-def]
    for _ in range(n):
        kn.plant_forces(mp, theta, l, L, v, q, kind, idx_q, idx_v, jf, teps, lim[:, 0], lim[:, 1], lim[:, 2:7],
                        lim_k, lim_c, hand_on, hand_q, hand_v, hand_k, hand_c, tau_ext, f_drive, f_load, tau, damp)


def _best(fn, n: int, passes: int = 5) -> float:  # type: ignore[no-untyped-def]
    fn(10)
    best = np.inf
    for _ in range(passes):
        t0 = time.process_time()
        fn(n)
        best = min(best, (time.process_time() - t0) / n)
    return best * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default=LEG9)
    ap.add_argument("--ticks", type=int, default=20000)
    a = ap.parse_args()

    from msk import load_robot
    from msk.control.gains import default_ecu_gains
    from msk.ecu import low_level as ll
    from msk.sim.backend import SimBackend

    robot = load_robot(a.robot)
    be = SimBackend(robot, seed=0)
    be.start(forces=2.0)
    be.configure(ll.MODE_FORCE_SS, default_ecu_gains(robot))
    be.command(np.full(len(robot.muscles), 2.0))
    plant = be.plant
    plant.run_ticks(200)
    const, state = plant._kernel_args()
    (nsub, dt, full, vb, fb, load_end, tree_i, axis, rot0, pos0, inertia, gravity, mus_i, mus_pts, w_rot, w_radius,
     mp, jf, teps, lim, lim_k, lim_c) = const
    hand_on, hand_q, hand_v, hand_k, hand_c = plant._k_hand
    (tau_ext, q, v, i_a, theta, theta_dot, voltage, l, L, wstatus, f_drive, f_load, tau, damp, mode, gains,
     setpoint, ecu_state, enabled, meas, theta_prev) = (x.copy() if isinstance(x, np.ndarray) else x for x in state)
    parent, kind, idx_q, idx_v = (np.ascontiguousarray(tree_i[:, k]) for k in range(4))
    nj, nq, nv, m = parent.shape[0], q.shape[0], v.shape[0], l.shape[0]
    h = dt / nsub
    sc = kn.period_scratch(nj, nq, nv)
    (H, bias, rhs, dv, qnew, rot, pos, s_R, s_p, s_zero, s_e, s_col, s_V, s_A, s_F, g_p, g_x, g_c, g_r,
     g_rj, g_tmp) = sc
    n = a.ticks
    noise0 = np.zeros(m)
    rows: list[tuple[str, float]] = []
    rows.append(("ECU tick (sensors, low-level law of every muscle)", _best(
        lambda k: _loop_ecu(k, mode, gains, setpoint, ecu_state.copy(), enabled, mp, theta, i_a, f_drive, f_load,
                            load_end, noise0, theta_prev.copy(), dt, meas, voltage.copy()), n)))
    rows.append(("skeleton: H and C v + tau_G (mass_matrix_and_bias_into)", _best(
        lambda k: _loop_dynamics(k, parent, kind, idx_q, idx_v, axis, rot0, pos0, inertia, gravity, q, v, H, bias,
                                 s_R, s_p, s_zero, s_e, s_col, s_V, s_A, s_F), n)))
    Hs = H + h * damp
    rhs[:] = h * (tau - bias)
    rows.append(("skeleton: the implicit solve (H + h D) dv = h (tau - b)", _best(
        lambda k: _loop_solve(k, Hs, rhs, dv), n)))
    rows.append(("actuators (exact 2x2 solution per muscle)", _best(
        lambda k: _loop_actuators(k, mp, full, i_a, theta, theta_dot, voltage, f_drive, h), n)))
    rows.append(("configuration update (quaternion exponential)", _best(
        lambda k: _loop_integrate(k, kind, idx_q, idx_v, q, v, h, qnew), n)))
    rows.append(("  of the geometry: forward kinematics", _best(
        lambda k: _loop_fk(k, parent, kind, idx_q, axis, rot0, pos0, q, rot, pos, g_rj, g_tmp), n)))
    rows.append(("muscle geometry: FK, l, L with wraps (muscle_geometry_into)", _best(
        lambda k: _loop_geometry(k, parent, kind, idx_q, idx_v, axis, rot0, pos0, mus_i, mus_pts, w_rot, w_radius,
                                 q, rot, pos, l, L, wstatus, g_p, g_x, g_c, g_r, g_rj, g_tmp), n)))
    rows.append(("forces: springs, routing friction, joint friction, limits, hand", _best(
        lambda k: _loop_forces(k, mp, theta, l, L, v, q, kind, idx_q, idx_v, jf, teps, lim, lim_k, lim_c, hand_on,
                               hand_q, hand_v, hand_k, hand_c, tau_ext, f_drive, f_load, tau, damp), n)))
    parts = sum(r[1] for r in rows if not r[0].startswith("  "))
    t0 = time.process_time()
    plant.run_ticks(n)
    whole = (time.process_time() - t0) / n * 1e6
    for _ in range(4):
        t0 = time.process_time()
        plant.run_ticks(n)
        whole = min(whole, (time.process_time() - t0) / n * 1e6)
    print(f"{robot.name}: {m} muscles, nq {nq}, nv {nv}; CPU time per call [us], best of 5 passes of {n} calls")
    print("| part | us per tick | share of the tick |")
    print("|---|---:|---:|")
    for name, us in rows:
        print(f"| {name} | {us:.3f} | {us / whole:.0%} |")
    print(f"| sum of the parts | {parts:.3f} | {parts / whole:.0%} |")
    print(f"| the whole tick (Plant.run_ticks({n})) | {whole:.3f} | 100% |")


if __name__ == "__main__":
    from _main import run  # (benchmarks/: the script's directory is on sys.path)

    run(main)
