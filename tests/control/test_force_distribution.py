"""Contracts of the force distribution QP (Eq. 5.28): constraints, the analytic minimum-norm solution,
the fallback on infeasible poses, the objective weights."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from msk import load_robot
from msk.control.force_distribution import (
    ForceDistributor,
    ForceSolution,
    build_force_problem,
    solve_force_distribution,
)
from msk.core.errors import FaultError, InputError

M, NV = 11, 4  # the Anthrob: 11 muscles, 4 DoF


def random_jacobian(rng: np.random.Generator, m: int = M, nv: int = NV) -> np.ndarray:
    """Lever arms of 1-3 cm with mixed signs (antagonists), full column rank."""
    return rng.uniform(0.01, 0.03, (m, nv)) * rng.choice([-1.0, 1.0], (m, nv))


def assert_meets_constraints(problem, sol: ForceSolution, atol: float = 1e-8) -> None:
    assert np.all(sol.f >= problem.lb - 1e-12) and np.all(sol.f <= problem.ub + 1e-12)
    np.testing.assert_allclose(problem.A @ sol.f, problem.b, atol=atol)


def test_problem_is_inspectable_and_read_only():
    rng = np.random.default_rng(0)
    L, tau = random_jacobian(rng), rng.normal(0, 0.2, NV)
    p = build_force_problem(L, tau, 2.0, 50.0)
    np.testing.assert_array_equal(p.A, -L.T)
    np.testing.assert_array_equal(p.b, tau)
    np.testing.assert_array_equal(p.P, 2 * np.eye(M))  # G = diag(2) of Eq. 5.29
    assert p.m == M and p.nv == NV and np.all(p.lb == 2.0) and np.all(p.ub == 50.0)
    with pytest.raises(ValueError):
        p.A[0, 0] = 1.0


def test_constraints_hold_on_random_poses():
    rng = np.random.default_rng(1)
    n_feasible = 0
    for _ in range(50):
        L, tau = random_jacobian(rng), rng.normal(0, 0.3, NV)
        p = build_force_problem(L, tau, 2.0, 50.0)
        sol = solve_force_distribution(p)
        assert np.all(sol.f >= 2.0) and np.all(sol.f <= 50.0)
        if sol.feasible:
            n_feasible += 1
            assert not sol.fallback_used and sol.solver == "quadprog"
            assert_meets_constraints(p, sol)
            assert sol.residual < 1e-8
        else:
            assert sol.fallback_used and sol.message
    assert n_feasible >= 25  # most random poses are feasible


def test_inactive_bounds_give_the_minimum_norm_solution():
    rng = np.random.default_rng(2)
    for _ in range(10):
        L, tau = random_jacobian(rng), rng.normal(0, 0.3, NV)
        sol = solve_force_distribution(build_force_problem(L, tau, -1e4, 1e4))
        f_pinv = -np.linalg.pinv(L.T) @ tau
        assert sol.feasible and not sol.active_bounds
        np.testing.assert_allclose(sol.f, f_pinv, atol=1e-8)


def test_inactive_bounds_positive_forces():
    # tau produced by forces in the range of L: the minimum-norm forces are that f0, all inside [2, 50]
    rng = np.random.default_rng(3)
    f0 = rng.uniform(5.0, 40.0, M)
    L = random_jacobian(rng)
    L[:, 0] = 0.02 * f0 / np.linalg.norm(f0)  # f0 in range(L): the minimum-norm solution of -L^T f = tau
    tau = -L.T @ f0
    sol = solve_force_distribution(build_force_problem(L, tau, 2.0, 50.0))
    np.testing.assert_allclose(sol.f, -np.linalg.pinv(L.T) @ tau, atol=1e-8)
    np.testing.assert_allclose(sol.f, f0, atol=1e-8)


def test_active_bounds_reported():
    rng = np.random.default_rng(4)
    L, tau = random_jacobian(rng), rng.normal(0, 0.2, NV)
    sol = solve_force_distribution(build_force_problem(L, tau, 2.0, 50.0))
    assert sol.feasible
    at_min = np.isclose(sol.f, 2.0, atol=1e-6)
    np.testing.assert_array_equal(sol.active_lower, at_min)
    assert set(sol.active_bounds) == set(np.flatnonzero(at_min))
    assert at_min.any()  # minimising the forces presses some muscles onto f_min


def test_infeasible_pose_uses_the_bounded_least_squares_fallback():
    rng = np.random.default_rng(5)
    L = np.abs(random_jacobian(rng))  # every muscle lengthens with every joint: -L^T f <= 0 always
    tau = np.full(NV, 0.5)            # ... so a positive torque is unreachable
    p = build_force_problem(L, tau, 2.0, 50.0)
    sol = solve_force_distribution(p)
    assert not sol.feasible and sol.fallback_used and sol.solver == "lsq_linear"
    assert np.all(sol.f >= 2.0) and np.all(sol.f <= 50.0)  # never a silent zero: the bounds hold
    # the closest torque the bounds allow: all muscles at f_min here
    np.testing.assert_allclose(sol.f, 2.0, atol=1e-6)
    assert sol.residual == pytest.approx(np.linalg.norm(-L.T @ sol.f - tau))


def test_fallback_residual_is_minimal_over_bounded_forces():
    rng = np.random.default_rng(6)
    L = random_jacobian(rng)
    tau = -L.T @ np.full(M, 30.0) * 3.0  # asks for more than 50 N in many muscles
    p = build_force_problem(L, tau, 2.0, 50.0)
    sol = solve_force_distribution(p)
    assert sol.fallback_used and not sol.feasible
    # no bounded force does better (random candidates, and the clipped pseudo-inverse)
    candidates = rng.uniform(2.0, 50.0, (2000, M))
    candidates = np.vstack([candidates, np.clip(-np.linalg.pinv(L.T) @ tau, 2.0, 50.0)])
    best = np.min(np.linalg.norm(candidates @ p.A.T - p.b, axis=1))
    assert sol.residual <= best + 1e-9
    assert sol.residual < np.linalg.norm(tau)  # bounded: better than producing nothing


def test_distributor_counts_fallbacks_and_logs(caplog):
    robot = load_robot("anthrob")
    d = ForceDistributor.from_robot(robot)
    assert d.m == len(robot.muscles)
    np.testing.assert_array_equal(d.f_max, [m.force_max for m in robot.muscles])
    rng = np.random.default_rng(7)
    L = random_jacobian(rng)
    bad_L = np.abs(L)
    with caplog.at_level(logging.WARNING, logger="msk.control.force_distribution"):
        s1 = d.solve(L, rng.normal(0, 0.2, NV))
        s2 = d.solve(bad_L, np.full(NV, 0.5))
        s3 = d.solve(bad_L, np.full(NV, 0.6))
        s4 = d(L, rng.normal(0, 0.2, NV))
    assert not s1.fallback_used and s2.fallback_used and s3.fallback_used and not s4.fallback_used
    assert d.stats.solves == 4 and d.stats.fallbacks == 2
    assert d.stats.max_residual == pytest.approx(max(s2.residual, s3.residual))
    assert d.stats.mean_time > 0
    assert sum("infeasible" in r.message for r in caplog.records) == 1  # one warning per infeasible run
    d.reset_stats()
    assert d.stats.solves == 0


def test_distributor_matches_one_shot_solve():
    rng = np.random.default_rng(8)
    d = ForceDistributor(2.0, 50.0, m=M)
    for _ in range(5):
        L, tau = random_jacobian(rng), rng.normal(0, 0.2, NV)
        a = d.solve(L, tau)
        b = solve_force_distribution(build_force_problem(L, tau, 2.0, 50.0))
        np.testing.assert_allclose(a.f, b.f, atol=1e-9)
        assert a.feasible == b.feasible


def test_weights_shift_the_distribution():
    rng = np.random.default_rng(9)
    L, tau = random_jacobian(rng), rng.normal(0, 0.3, NV)
    base = solve_force_distribution(build_force_problem(L, tau, -1e4, 1e4))
    w = np.ones(M)
    w[0] = 10.0  # make muscle 0 expensive
    heavy = solve_force_distribution(build_force_problem(L, tau, -1e4, 1e4, weights=w))
    assert heavy.feasible
    assert abs(heavy.f[0]) < abs(base.f[0])
    np.testing.assert_allclose(-L.T @ heavy.f, tau, atol=1e-9)  # the torque is unchanged
    # weighted minimum norm: f = W^-1 (-L^T W^-1)^+ tau
    Winv = np.diag(1.0 / w)
    np.testing.assert_allclose(heavy.f, Winv @ np.linalg.pinv(-L.T @ Winv) @ tau, atol=1e-8)
    # uniform weights change nothing
    uni = solve_force_distribution(build_force_problem(L, tau, -1e4, 1e4, weights=3.0))
    np.testing.assert_allclose(uni.f, base.f, atol=1e-8)


def test_rank_deficient_jacobian_falls_back_not_crashes():
    rng = np.random.default_rng(10)
    L = random_jacobian(rng)
    L[:, 3] = L[:, 2]  # two joints indistinguishable for the muscles
    tau = np.array([0.1, -0.1, 0.2, 0.3])  # inconsistent with the duplicated column
    sol = solve_force_distribution(build_force_problem(L, tau, 2.0, 50.0))
    assert sol.fallback_used and np.all(np.isfinite(sol.f)) and np.all(sol.f >= 2.0)


def test_bad_input_raises_msk_errors():
    rng = np.random.default_rng(11)
    L = random_jacobian(rng)
    with pytest.raises(InputError):
        build_force_problem(L, np.zeros(3), 2.0, 50.0)
    with pytest.raises(InputError):
        build_force_problem(L, np.zeros(NV), 50.0, 2.0)
    with pytest.raises(InputError):
        build_force_problem(L, np.zeros(NV), 2.0, 50.0, weights=-np.ones(M))
    with pytest.raises(FaultError):
        build_force_problem(L, np.array([np.nan, 0, 0, 0]), 2.0, 50.0)
    with pytest.raises(InputError, match="not available"):
        solve_force_distribution(build_force_problem(L, np.zeros(NV), 2.0, 50.0), solver="nonexistent")
    with pytest.raises(InputError):
        ForceDistributor(2.0, 50.0, m=M).solve(L[:5], np.zeros(NV))


@pytest.mark.parametrize("warm", [True, False])
def test_daqp_gives_quadprogs_forces_and_the_same_fallbacks(warm):
    """The solvers agree on the same problems (a drifting pose, some infeasible), warm or cold start."""
    rng = np.random.default_rng(30)
    ref = ForceDistributor(2.0, 50.0, m=M, solver="quadprog")
    fast = ForceDistributor(2.0, 50.0, m=M, solver="daqp", warm_start=warm)
    L = random_jacobian(rng)
    for k in range(80):
        L = L + rng.normal(0, 1e-3, L.shape)
        tau = rng.normal(0, 0.3, NV) * (30.0 if k % 17 == 5 else 1.0)     # every 17th pose infeasible
        a, b = ref.solve(L, tau), fast.solve(L, tau)
        assert a.fallback_used == b.fallback_used and a.feasible == b.feasible
        np.testing.assert_allclose(b.f, a.f, rtol=0, atol=1e-9)
        assert b.solver == ("lsq_linear" if b.fallback_used else "daqp")
    assert fast.stats.fallbacks == ref.stats.fallbacks > 0 and fast.stats.solves == ref.stats.solves == 80


def test_proxsuite_is_selectable_and_close():
    rng = np.random.default_rng(31)
    d = ForceDistributor(2.0, 50.0, m=M, solver="proxsuite", warm_start=True)
    q = ForceDistributor(2.0, 50.0, m=M, solver="quadprog")
    for _ in range(5):
        L, tau = random_jacobian(rng), rng.normal(0, 0.2, NV)
        a, b = q.solve(L, tau), d.solve(L, tau)
        assert not b.fallback_used
        np.testing.assert_allclose(b.f, a.f, atol=1e-3)


def test_unknown_solver_is_an_input_error():
    with pytest.raises(InputError, match="not available"):
        ForceDistributor(2.0, 50.0, m=M, solver="nosuchsolver")


def test_controller_uses_the_control_toml_solver(anthrob):
    from msk.control.controller import ControlContext, make_controller
    from msk.io.control_toml import load_control_params
    from msk.model.path import MusclePaths

    params = load_control_params(anthrob)
    ctl = make_controller("dsc", ControlContext(anthrob, params, MusclePaths(anthrob)))
    assert ctl.distributor.solver == params.force_distribution.solver == "daqp"


def test_an_inactive_muscle_is_out_of_the_distribution():
    rng = np.random.default_rng(11)
    L, tau = random_jacobian(rng), rng.normal(0, 0.2, NV)
    mask = np.ones(M, dtype=bool)
    mask[[3, 8]] = False
    # with bounds that never bind, the answer is the minimum-norm force of the active muscles alone:
    # f_a = -pinv(L_a^T) tau, worked out independently of the QP
    d = ForceDistributor(-1e4, 1e4, m=M)
    d.set_active(mask)
    sol = d.solve(L, tau)
    want = np.zeros(M)
    want[mask] = -np.linalg.pinv(L[mask].T) @ tau
    np.testing.assert_allclose(sol.f, want, atol=1e-9)
    assert sol.feasible and not sol.fallback_used
    np.testing.assert_array_equal(d.active, mask)
    np.testing.assert_array_equal(d.f_min[~mask], 0.0)
    # with the robot's bounds: the inactive muscles pull nothing, the torque is still met
    d2 = ForceDistributor(2.0, 50.0, m=M)
    d2.set_active(mask)
    s2 = d2.solve(L, tau)
    if s2.feasible:
        np.testing.assert_allclose(-L.T @ s2.f, tau, atol=1e-8)
    assert np.all(s2.f[~mask] == 0.0) and np.all(s2.f[mask] >= 2.0 - 1e-9)
    # an infeasible torque: the fallback keeps the inactive muscles at 0 as well
    s3 = d2.solve(L, 100.0 * np.ones(NV))
    assert s3.fallback_used and np.all(s3.f[~mask] == 0.0)
    # a hold force: the inactive muscles are commanded it, and it adds no torque
    d2.set_active(mask, hold=3.0)
    s4 = d2.solve(L, tau)
    np.testing.assert_array_equal(s4.f[~mask], 3.0)
    np.testing.assert_allclose(s4.f[mask], s2.f[mask], atol=1e-9)
    with pytest.raises(InputError, match="hold force"):
        d2.set_active(mask, hold=-1.0)
    # all active again: the same as a distributor that never had a mask
    d2.set_active(np.ones(M, dtype=bool))
    np.testing.assert_allclose(d2.solve(L, tau).f, ForceDistributor(2.0, 50.0, m=M).solve(L, tau).f, atol=1e-12)
    with pytest.raises(InputError, match="no active muscle"):
        d2.set_active(np.zeros(M, dtype=bool))
    with pytest.raises(InputError, match="needs 11 entries"):
        d2.set_active(np.ones(3, dtype=bool))


def test_fallback_is_the_bounded_least_squares_optimum():
    """The fallback (daqp on the normal equations) is the optimum of the bounded least squares: its KKT
    conditions hold (the cost's gradient zero on the free muscles, pointing into the box at a bound), its
    cost is never above that of scipy's lsq_linear (BVLS) on the stacked system [A; lambda W] f = [b; 0], and
    it equals BVLS's forces wherever BVLS meets the KKT conditions too (the optimum is unique): random
    infeasible poses, weights, and muscles held at a fixed force (lb = ub)."""
    from scipy.optimize import lsq_linear

    from msk.control.force_distribution import FALLBACK_REGULARIZATION, bounded_least_squares

    def kkt(p, lam, x, lo, hi) -> bool:
        grad = 2.0 * (p.A.T @ (p.A @ x - p.b) + (lam * p.weights) ** 2 * x)
        tol = 1e-7 * (1.0 + np.max(np.abs(2.0 * p.A.T @ p.b)))
        free = (x > lo + 1e-7) & (x < hi - 1e-7)
        at_lo, at_hi = (x <= lo + 1e-7) & ~(hi <= lo), (x >= hi - 1e-7) & ~(hi <= lo)
        return bool(np.all(np.abs(grad[free]) <= tol) and np.all(grad[at_lo] >= -tol)
                    and np.all(grad[at_hi] <= tol))

    def cost(p, lam, x) -> float:
        return float(np.sum((p.A @ x - p.b) ** 2) + np.sum((lam * p.weights * x) ** 2))

    rng = np.random.default_rng(41)
    agreed = 0
    for k in range(60):
        L = random_jacobian(rng)
        tau = rng.normal(0, 1.0, NV) * 20.0
        lo, hi = np.full(M, 2.0), np.full(M, 50.0)
        if k % 3 == 0:
            lo[k % M] = hi[k % M] = 7.0                     # an inactive muscle's hold force
        w = rng.uniform(0.5, 2.0, M) if k % 2 else None
        p = build_force_problem(L, tau, lo, hi, w)
        f = bounded_least_squares(p)
        lam = FALLBACK_REGULARIZATION * np.linalg.norm(p.A, 2)
        ub_ = np.where(hi <= lo, lo + 1e-9 * np.maximum(1.0, lo), hi)
        ref = lsq_linear(np.vstack([p.A, lam * np.diag(p.weights)]), np.concatenate([p.b, np.zeros(M)]),
                         bounds=(lo, ub_), method="bvls").x
        ref = np.clip(np.where(hi <= lo, lo, ref), lo, hi)
        assert np.all(f >= lo) and np.all(f <= hi)
        assert np.all(f[hi <= lo] == lo[hi <= lo])
        assert kkt(p, lam, f, lo, hi), k
        assert cost(p, lam, f) <= cost(p, lam, ref) * (1 + 1e-9) + 1e-12
        if kkt(p, lam, ref, lo, hi):
            np.testing.assert_allclose(f, ref, rtol=0, atol=1e-5)
            agreed += 1
    assert agreed >= 50
