"""msk.control.adaptation: the measured lengths, the chart basis and its Jacobian, the forgetting least squares
against the closed-form solution, the gating, the slip detector and the adapted kinematics."""

from __future__ import annotations

import numpy as np
import pytest

from msk.control.adaptation import (
    AdaptationSettings,
    AdaptedKinematics,
    ChartBasis,
    ForgettingLeastSquares,
    LengthMonitor,
    _LengthSensor,
    measured_lengths,
)


def _random_pose(sk, rng):
    a = sk.neutral()
    for j in sk.joints:
        if j.is_spherical:
            q = rng.normal(size=4) * np.array([0.3, 0.3, 0.3, 0.0]) + np.array([0.0, 0.0, 0.0, 1.0])
            a[j.idx_q:j.idx_q + 4] = q / np.linalg.norm(q)
        else:
            a[j.idx_q] = rng.uniform(0.3, 1.4)
    return a


def test_measured_lengths_are_the_fits_formula(anthrob):
    from msk.fit.dataset import measured_lengths as fit_lengths

    rng = np.random.default_rng(1)
    theta = rng.normal(size=(50, len(anthrob.muscles)))
    force = rng.uniform(0.0, 40.0, size=(50, len(anthrob.muscles)))

    class S:
        pass
    s = S()
    s.theta, s.force = theta, force
    ref = fit_lengths(s, anthrob, "model")
    np.testing.assert_allclose(measured_lengths(anthrob, theta, force), ref, rtol=1e-12, atol=1e-15)
    sensor = _LengthSensor(anthrob)
    np.testing.assert_allclose(sensor(theta[3], force[3]), ref[3], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_basis_jacobian_is_the_derivative(anthrob, degree):
    sk = anthrob.skeleton
    rng = np.random.default_rng(degree)
    basis = ChartBasis.for_skeleton(sk, degree, ref_quats=[[0.99, 0.05, -0.1, 0.02]],
                                    center=[0.01, -0.02, 0.0, 0.8], scale=[0.5, 0.5, 0.3, 0.9])
    for _ in range(3):
        a = _random_pose(sk, rng)
        _, dphi = basis.features(a)
        h = 1e-6
        for k in range(sk.nv):
            dv = np.zeros(sk.nv)
            dv[k] = h
            fp = basis.features(sk.integrate(a, dv), jacobian=False)[0]
            fm = basis.features(sk.integrate(a, -dv), jacobian=False)[0]
            np.testing.assert_allclose(dphi[:, k], (fp - fm) / (2 * h), atol=1e-6)


def test_basis_chart_is_the_models_chart(anthrob):
    from msk.fit import load_muscle_model

    mm = load_muscle_model(anthrob.file("model"))
    basis = ChartBasis.for_skeleton(anthrob.skeleton, 2, mm.ref_quats, mm.poly_center, mm.poly_scale)
    rng = np.random.default_rng(3)
    for _ in range(5):
        a = _random_pose(anthrob.skeleton, rng)
        np.testing.assert_allclose(basis.chart(a)[0], mm.chart(a)[0], atol=1e-12)


def test_forgetting_least_squares_is_the_closed_form():
    rng = np.random.default_rng(0)
    m, p, n, lam = 3, 5, 200, 0.97
    masks = np.ones((m, p), dtype=bool)
    masks[1, 3:] = False
    rho = np.array([1e-3, 0.5, 0.5, 0.5, 0.5])
    ls = ForgettingLeastSquares(masks, lam, rho)
    ls2 = ForgettingLeastSquares(masks, lam, rho)
    Phi = rng.normal(size=(n, m, p))
    R = rng.normal(size=(n, m))
    U = rng.uniform(size=(n, m)) > 0.2
    for k in range(n):
        ls.update(Phi[k], R[k], U[k])
    ls2.update_batch(Phi[:60], R[:60], U[:60])
    ls2.update_batch(Phi[60:], R[60:], U[60:])
    W, W2 = ls.solve(), ls2.solve()
    for i in range(m):
        rows = np.flatnonzero(U[:, i])
        # weight of a used sample: lam to the number of this muscle's used samples after it
        wt = lam ** (len(rows) - 1 - np.arange(len(rows)))
        cols = np.flatnonzero(masks[i])
        X = Phi[rows][:, i, cols] * np.sqrt(wt)[:, None]
        y = R[rows, i] * np.sqrt(wt)
        Xa = np.vstack([X, np.diag(np.sqrt(rho[cols]))])
        ya = np.concatenate([y, np.zeros(len(cols))])
        ref = np.linalg.lstsq(Xa, ya, rcond=None)[0]
        np.testing.assert_allclose(W[i, cols], ref, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(W2[i, cols], ref, rtol=1e-9, atol=1e-12)
        assert np.all(W[i, ~masks[i]] == 0.0)


def test_shift_relearns_an_offset():
    rng = np.random.default_rng(2)
    ls = ForgettingLeastSquares(np.ones((1, 3), dtype=bool), 0.999, np.array([1e-6, 1.0, 1.0]))
    Phi = np.column_stack([np.ones(300), rng.normal(size=(300, 2))])[:, None, :]
    w_true = np.array([0.01, 0.002, -0.003])
    ls.update_batch(Phi, (Phi[:, 0] @ w_true)[:, None], np.ones((300, 1), bool))
    ls.shift(0, -0.01)
    np.testing.assert_allclose(ls.solve()[0], w_true - [0.01, 0, 0], atol=5e-5)


class _Linear:
    """A toy muscle model: lengths a fixed linear function of the chart of the Anthrob."""

    def __init__(self, basis, W):
        self.basis, self.W = basis, W

    def lengths_and_jacobian(self, alpha):
        phi, dphi = self.basis.features(alpha)
        return self.W @ phi, self.W @ dphi

    def lengths(self, alpha):
        return self.lengths_and_jacobian(alpha)[0]

    def jacobian(self, alpha):
        return self.lengths_and_jacobian(alpha)[1]


def _monitor(anthrob, settings=None, truth_shift=None):
    basis = ChartBasis.for_skeleton(anthrob.skeleton, 1)
    m = len(anthrob.muscles)
    rng = np.random.default_rng(5)
    W0 = rng.normal(scale=0.01, size=(m, basis.p)) * np.array([basis.mask(basis.joint_vars(mu.joints))
                                                                for mu in anthrob.muscles])
    model = _Linear(basis, W0)
    mon = LengthMonitor(anthrob, model, ChartBasis.for_skeleton(anthrob.skeleton, 1), 0.005, settings,
                        applied=True)
    return mon, model, W0


def _drive(anthrob, mon, W_true, n, rng, t0=0.0, force=10.0, extra=None):
    """Feed ``n`` samples whose true lengths are W_true phi (+ extra(k)), inverting Eq. 4.30 for theta."""
    sk = anthrob.skeleton
    rs = np.array([mu.spindle_radius for mu in anthrob.muscles])
    sensor = _LengthSensor(anthrob)
    out = []
    for k in range(n):
        a = _random_pose(sk, rng)
        phi = mon.basis.features(a, jacobian=False)[0]
        l_true = W_true @ phi + (extra(k) if extra is not None else 0.0)
        f = np.full(len(rs), force)
        theta = (sensor(np.zeros(len(rs)), f) - l_true) / rs
        out += mon.observe(t0 + 0.005 * k, a, theta, f)
    return out


def test_monitor_learns_a_changed_model_and_the_jacobian_is_exact(anthrob):
    mon, model, W0 = _monitor(anthrob, AdaptationSettings(rho=1.0, significant_min=0.0))
    rng = np.random.default_rng(7)
    dW = rng.normal(scale=0.002, size=W0.shape) * (W0 != 0)
    dW[:, 0] = 0.003
    assert _drive(anthrob, mon, W0 + dW, 600, rng) == []
    np.testing.assert_allclose(mon.W, dW, atol=2e-4)
    adapted = AdaptedKinematics(mon)
    a = _random_pose(anthrob.skeleton, rng)
    l, L = adapted.lengths_and_jacobian(a)
    np.testing.assert_allclose(l, (W0 + mon.W) @ mon.basis.features(a)[0], atol=1e-12)
    h = 1e-6
    for k in range(anthrob.skeleton.nv):
        dv = np.zeros(anthrob.skeleton.nv)
        dv[k] = h
        fd = (adapted.lengths(anthrob.skeleton.integrate(a, dv)) - adapted.lengths(anthrob.skeleton.integrate(a, -dv)))
        np.testing.assert_allclose(L[:, k], fd / (2 * h), atol=1e-7)
    s = mon.summary()
    assert [mu["name"] for mu in s["muscles"]] == anthrob.muscle_names
    assert all(mu["updates"] > 500 for mu in s["muscles"])


def test_gating_outliers_outside_domain_slack_and_faults(anthrob):
    mon, model, W0 = _monitor(anthrob)
    rng = np.random.default_rng(8)
    _drive(anthrob, mon, W0, 100, rng)
    n0 = mon.ls.n.copy()
    # an outlier of 3 cm on every muscle for one sample: gated, not learned
    _drive(anthrob, mon, W0, 1, rng, t0=1.0, extra=lambda k: 0.03)
    mon._flush()
    assert np.all(mon.ls.n == n0) and np.all(mon.gated >= 1)
    # slack tendons (force below f_min) and muscles in fault are not learned from
    _drive(anthrob, mon, W0, 5, rng, t0=2.0, force=0.5)
    mon._flush()
    assert np.all(mon.ls.n == n0)
    act = np.ones(len(anthrob.muscles), dtype=bool)
    act[2] = False
    a = _random_pose(anthrob.skeleton, rng)
    mon.observe(3.0, a, np.zeros(len(act)), np.full(len(act), 10.0), active=act)
    mon._flush()
    assert mon.ls.n[2] == n0[2]
    # outside the domain: nothing learned
    mon.domain = lambda c: False
    _drive(anthrob, mon, W0, 5, rng, t0=4.0)
    mon._flush()
    assert mon.ls.n[2] == n0[2] and mon.outside == 5


def test_slip_is_detected_and_relearned_noise_is_not(anthrob):
    mon, model, W0 = _monitor(anthrob)
    rng = np.random.default_rng(9)
    noise = lambda k: rng.normal(scale=3e-4, size=len(anthrob.muscles))  # noqa: E731
    assert _drive(anthrob, mon, W0, 2000, rng, extra=noise) == []
    tri = anthrob.muscle_index("triceps")

    def slip(k):
        e = noise(k)
        e[tri] -= 0.010
        return e
    found = _drive(anthrob, mon, W0, 400, rng, t0=10.0, extra=slip)
    assert [d.muscle for d in found] == [tri]
    assert found[0].t - 10.0 < 0.1 and abs(found[0].jump + 0.010) < 1e-3
    assert abs(mon.W[tri, 0] + 0.010) < 1e-3


def test_trust_region_raises_the_ridge_until_the_weights_fit():
    rng = np.random.default_rng(11)
    ls = ForgettingLeastSquares(np.ones((2, 4), dtype=bool), 0.999, np.full(4, 1e-6))
    Phi = rng.normal(size=(100, 2, 4))
    w_true = np.array([[0.0, 0.001, -0.002, 0.0005], [0.0, 0.05, -0.04, 0.02]])   # muscle 1 far outside
    ls.update_batch(Phi, np.einsum("nmp,mp->nm", Phi, w_true), np.ones((100, 2), bool))
    free = ls.solve().copy()
    W = ls.solve_within(0.01)
    np.testing.assert_allclose(W[0], free[0])                  # inside: the plain solution
    assert np.all(np.abs(W[1, 1:]) <= 0.01 + 1e-15)
    assert not np.allclose(W[1], np.clip(free[1], -0.01, 0.01))   # a larger ridge, not only a clip


def test_shape_is_learned_only_when_the_residual_is_significant(anthrob):
    rng = np.random.default_rng(12)
    mon, model, W0 = _monitor(anthrob, AdaptationSettings(rho=1.0, significant_min=0.002))
    dW = rng.normal(scale=0.002, size=W0.shape) * (W0 != 0)
    dW[:, 0] = 0.003
    _drive(anthrob, mon, W0 + dW, 400, rng)
    # a residual spread below 2 mm: the model keeps its shape, the offset is learned
    assert not mon.shaped.any()
    assert np.all(mon.W[:, 1:] == 0.0)
    np.testing.assert_allclose(mon.W[:, 0], 0.003, atol=2.5e-3)   # the offset plus the mean of the shape
