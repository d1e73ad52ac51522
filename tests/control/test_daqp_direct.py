"""msk.control.daqp_direct: daqp's C solver called from compiled code gives daqp.solve's results to the bit
(the struct layouts of the verified version), and the force distribution on it equals the one on daqp.Model,
fallbacks, warm starts and non-finite inputs included."""

from __future__ import annotations

import daqp
import numpy as np
import pytest
from numba import njit

from msk.control import daqp_direct
from msk.control.daqp_direct import (
    EXITFLAG,
    UPDATE_A_B_SENSE,
    DirectProblem,
    call_setup,
    call_solve,
    call_update,
    functions,
)
from msk.control.force_distribution import ForceDistributor
from msk.core.errors import FaultError

pytestmark = pytest.mark.skipif(functions() is None, reason="the installed daqp is not a verified version")


@njit
def _call(setup, update, solve, d_problem, d_result, d_work, ready):  # type: ignore[no-untyped-def]
    """What the force distribution's kernel calls: setup on the first solve, then update and solve."""
    if ready[0] == 0:
        flag = call_setup(setup, d_problem, d_work, 0)
        if flag < 0:
            return flag
        ready[0] = 1
    else:
        call_update(update, UPDATE_A_B_SENSE, d_work, d_problem)
    call_solve(solve, d_result, d_work)
    return 1


def _solve(d):  # type: ignore[no-untyped-def]
    f = d.fns
    return _call(f.setup_address, f.update_address, f.solve_address, d.problem_address, d.result_address,
                 d.work_address, d.ready)


def _qp(rng, n, k, feasible=True):  # type: ignore[no-untyped-def]
    """A bounded QP with k equality rows: H diagonal positive, bounds [lo, hi], A x = b from a point inside
    the bounds (feasible) or far outside them."""
    H = np.diag(rng.uniform(0.5, 3.0, n))
    f = rng.normal(size=n)
    A = rng.normal(size=(k, n))
    lo, hi = rng.uniform(-2, 0, n), rng.uniform(0.5, 3, n)
    x0 = rng.uniform(lo, hi) if feasible else hi + 50.0
    b = A @ x0
    bu = np.concatenate([hi, b])
    bl = np.concatenate([lo, b])
    sense = np.zeros(n + k, dtype=np.intc)
    sense[n:] = 5
    return H, f, A, bu, bl, sense


@pytest.mark.parametrize("feasible", [True, False])
def test_the_direct_call_gives_daqp_solves_results_to_the_bit(feasible):
    rng = np.random.default_rng(3 if feasible else 4)
    for n, k in [(5, 3), (11, 4), (9, 6), (2, 1)]:
        H, f, A, bu, bl, sense = _qp(rng, n, k, feasible)
        H0 = H.copy()
        d = DirectProblem(functions(), H, f, A, bu, bl, sense)
        assert _solve(d) == 1 and d.ready[0] == 1
        x, fval, flag, info = daqp.solve(H, f, A, bu, bl, sense)
        assert d.flags[EXITFLAG] == flag
        assert (flag > 0) == feasible
        if flag > 0:
            np.testing.assert_array_equal(d.x, x)
            np.testing.assert_array_equal(d.lam, info["lam"])
        np.testing.assert_array_equal(H, H0)                    # daqp reads H, does not factor it in place


def test_later_solves_update_the_workspace_as_daqp_model_does():
    """The structs hold the arrays' addresses: new rows and bounds in the same arrays are the next problem,
    solved on the workspace of the first (as daqp.Model.update + solve: the same bits)."""
    rng = np.random.default_rng(5)
    H, f, A, bu, bl, sense = _qp(rng, 6, 3)
    d = DirectProblem(functions(), H, f, A, bu, bl, sense)
    model = daqp.Model()
    model.setup(H, f, A, bu, bl, sense)
    for k in range(8):
        if k:
            _, _, A2, bu2, bl2, _ = _qp(rng, 6, 3, feasible=k % 3 != 0)
            A[:], bu[:], bl[:] = A2, bu2, bl2
            model.update(A=A, bupper=bu, blower=bl, sense=sense)
        _solve(d)
        x, _, flag, info = model.solve()
        assert d.flags[EXITFLAG] == flag
        if flag > 0:
            np.testing.assert_array_equal(d.x, x)
            np.testing.assert_array_equal(d.lam, info["lam"])


def test_direct_problem_checks_its_arrays():
    H, f, A, bu, bl, sense = _qp(np.random.default_rng(0), 4, 2)
    fns = functions()
    with pytest.raises(ValueError, match="sense"):
        DirectProblem(fns, H, f, A, bu, bl, sense.astype(np.int64))
    with pytest.raises(ValueError, match="A"):
        DirectProblem(fns, H, f, np.zeros((2, 8))[:, ::2], bu, bl, sense)
    with pytest.raises(ValueError, match="rows"):
        DirectProblem(fns, H, f, A[:1], bu, bl, sense)


def test_an_unverified_daqp_version_is_not_called_directly(monkeypatch):
    monkeypatch.setattr(daqp_direct, "_FUNCTIONS", [])
    monkeypatch.setattr(daqp_direct.metadata, "version", lambda name: "0.0.1")
    assert functions() is None
    dist = ForceDistributor(np.full(5, 2.0), np.full(5, 80.0), solver="daqp")
    L, tau = np.random.default_rng(1).uniform(-0.03, 0.03, (5, 3)), np.array([0.1, -0.2, 0.05])
    sol = dist.solve(L, tau)
    assert dist._daqp_direct is None and sol.solver == "daqp" and not sol.fallback_used


@pytest.mark.parametrize("warm", [False, True])
def test_the_distribution_equals_the_one_on_daqp_model(warm):
    """A run of poses (some infeasible: the fallback) on the direct call and on daqp.Model: the same forces,
    bounds, residuals and fallbacks, with and without the warm start; a non-finite L is a fault either way."""
    rng = np.random.default_rng(11)
    m, nv = 9, 4
    lo, hi = np.full(m, 3.0), np.full(m, 60.0)
    direct = ForceDistributor(lo, hi, solver="daqp", warm_start=warm)
    model = ForceDistributor(lo, hi, solver="daqp", warm_start=warm)
    L0 = rng.uniform(0.01, 0.03, (m, nv)) * rng.choice([-1.0, 1.0], (m, nv))
    fallbacks = 0
    for k in range(60):
        L = L0 + 0.002 * rng.normal(size=(m, nv))
        tau = rng.normal(0, 0.3 if k % 7 else 4.0, nv)               # every 7th pose out of reach
        a = direct.solve(L, tau)
        if k == 0:
            model._daqp_shape(nv)
            model._daqp_direct = None                                  # the daqp.Model path
        b = model.solve(L, tau)
        assert direct._daqp_direct is not None
        np.testing.assert_array_equal(a.f, b.f)
        assert (a.feasible, a.fallback_used, a.solver, a.residual) == (b.feasible, b.fallback_used, b.solver,
                                                                       b.residual)
        np.testing.assert_array_equal(a.active_lower, b.active_lower)
        np.testing.assert_array_equal(a.active_upper, b.active_upper)
        fallbacks += a.fallback_used
        assert not a.f.flags.writeable
    assert 0 < fallbacks < 60 and direct.stats.fallbacks == model.stats.fallbacks == fallbacks
    bad = L0.copy()
    bad[2, 1] = np.nan
    for dist in (direct, model):
        with pytest.raises(FaultError):
            dist.solve(bad, np.zeros(nv))


def test_the_workspace_is_freed_with_its_problem():
    """What setup allocated is freed when the problem goes (as daqp.Model's on deletion), here for 200
    problems in a row; a problem never solved frees nothing."""
    import gc

    rng = np.random.default_rng(9)
    readies = []
    for k in range(200):
        d = DirectProblem(functions(), *_qp(rng, 5, 2))
        if k % 2:
            _solve(d)
        readies.append(d.ready)
        del d
    gc.collect()
    assert all(r[0] == 0 for r in readies)


def test_a_pickled_distributor_builds_its_own_structs():
    """A distributor sent to another process must not carry this one's addresses: the copy rebuilds them and
    solves the same."""
    import copy
    import pickle

    rng = np.random.default_rng(2)
    dist = ForceDistributor(np.full(6, 2.0), np.full(6, 70.0), solver="daqp")
    L, tau = rng.uniform(-0.03, 0.03, (6, 3)), np.array([0.1, -0.05, 0.2])
    first = dist.solve(L, tau)
    for twin in (pickle.loads(pickle.dumps(dist)), copy.deepcopy(dist)):
        assert not any(k.startswith("_daqp_") for k in vars(twin))
        np.testing.assert_array_equal(twin.solve(L, tau).f, first.f)
        assert twin._daqp_direct is not None and twin._daqp_direct.problem_address != \
            dist._daqp_direct.problem_address
