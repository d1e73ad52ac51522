"""Contracts of the RBF friction networks (Eq. 7.10-7.13, 7.31): layout, normalisation, learning, bounds."""

from __future__ import annotations

import numpy as np
import pytest

from msk import load_robot
from msk.control.rbf import (
    RbfBank,
    RbfLayout,
    equidistant_centres,
    log_spaced_centres,
    widths_from_spacing,
)
from msk.core.errors import FaultError, InputError
from msk.io.control_toml import load_control_params
from msk.model.friction import JointFriction

DT = 5e-3  # host period [s]


def test_log_spaced_centres_symmetric_and_denser_near_zero():
    c = log_spaced_centres(15)
    assert c.shape == (15,)
    np.testing.assert_allclose(c, -c[::-1])          # symmetric about zero
    assert c[7] == 0.0 and c[0] == -1.0 and c[-1] == 1.0
    gaps = np.diff(c[7:])
    assert np.all(np.diff(gaps) > 0)                 # gaps grow away from zero
    assert np.all(np.diff(c) > 0)
    even = log_spaced_centres(10)
    np.testing.assert_allclose(even, -even[::-1])
    assert 0.0 not in even


def test_equidistant_centres_and_widths_cover_the_range():
    c = equidistant_centres(11)
    np.testing.assert_allclose(np.diff(c), 0.2)
    for lay in (RbfLayout.linear(11), RbfLayout.log(15)):
        u = np.linspace(-1, 1, 2001)
        phi = np.exp(-((u[:, None] - lay.centres[None]) ** 2) / lay.widths[None] ** 2)
        assert phi.max(axis=1).min() > 0.7  # no holes between centres
    w = widths_from_spacing([0.0, 1.0, 3.0])
    np.testing.assert_allclose(w, [1.0, 2.0, 2.0])
    with pytest.raises(InputError):
        widths_from_spacing([0.0, 0.0, 1.0])


def test_normalisation_maps_range_to_unit_interval():
    bank = RbfBank(RbfLayout.linear(11), [0.0, -2.0], [100.0, 2.0], gamma=1.0, sigma=0.1, lower=0, upper=1)
    np.testing.assert_allclose(bank.normalise([0.0, -2.0]), [-1.0, -1.0])
    np.testing.assert_allclose(bank.normalise([100.0, 2.0]), [1.0, 1.0])
    np.testing.assert_allclose(bank.normalise([50.0, 0.0]), [0.0, 0.0])
    np.testing.assert_allclose(bank.normalise([25.0, 1.0]), [-0.5, 0.5])
    np.testing.assert_allclose(bank.normalise([500.0, -9.0]), [1.0, -1.0])  # clipped outside the range
    # features: the centre nearest the normalised input is the most active
    phi = bank.features([50.0, -2.0])
    assert phi.shape == (2, 11)
    assert np.argmax(phi[0]) == 5 and np.argmax(phi[1]) == 0


def test_evaluate_is_linear_in_the_weights():
    rng = np.random.default_rng(0)
    bank = RbfBank(RbfLayout.log(15), -np.ones(3), np.ones(3), gamma=1.0, sigma=0.1, lower=-1, upper=1)
    w = rng.normal(size=(3, 15))
    bank.weights = w
    x = rng.uniform(-1, 1, 3)
    np.testing.assert_allclose(bank.evaluate(x), np.sum(w * bank.features(x), axis=1))
    bank.reset()
    np.testing.assert_array_equal(bank.evaluate(x), 0.0)


def test_learns_a_stribeck_curve_from_a_stationary_signal():
    # four joints sweep sinusoidally in velocity (different frequencies); the error signal is the
    # estimation error, so Eq. 7.13 is gradient descent on it (Gamma > 0 with e = F_hat - F)
    friction = JointFriction(viscous=0.02, epsilon=1e-5, static=0.05, coulomb=0.04, stribeck_velocity=0.05)
    n, vmax = 4, 1.0
    bank = RbfBank(RbfLayout.log(15), -vmax * np.ones(n), vmax * np.ones(n), gamma=20.0, sigma=0.1,
                   lower=-0.1, upper=0.1)
    freqs = np.array([0.5, 0.7, 0.9, 1.1])
    for k in range(40_000):  # 200 s at 200 Hz
        v = vmax * np.sin(2 * np.pi * freqs * k * DT)
        bank.update(v, bank.evaluate(v) - friction.torque(v), DT)
    grid = np.linspace(-vmax, vmax, 201)
    grid = grid[np.abs(grid) > 0.02]  # the jump at zero velocity is not a continuous function
    est = np.array([bank.evaluate(np.full(n, g)) for g in grid])
    err = est - friction.torque(grid)[:, None]
    rms = np.sqrt(np.mean(err ** 2, axis=0))
    assert np.all(rms < 0.1 * friction.static), rms  # < 10 % of the friction level
    # the learned curve has the friction's sign on both sides
    assert np.all(bank.evaluate(np.full(n, 0.3)) > 0) and np.all(bank.evaluate(np.full(n, -0.3)) < 0)


def test_sigma_modification_bounds_the_output_under_adversarial_errors():
    rng = np.random.default_rng(1)
    n, gamma, sigma, emax = 6, 80.0, 0.1, 0.05
    lay = RbfLayout.linear(11)
    kw = dict(gamma=gamma, lower=0.0, upper=15.0)
    damped = RbfBank(lay, np.zeros(n), 100 * np.ones(n), sigma=sigma, **kw)
    undamped = RbfBank(lay, np.zeros(n), 100 * np.ones(n), sigma=0.0, **kw)
    grid = np.linspace(0, 100, 101)
    # worst case: an error that always pushes the output up (e = -emax with Gamma > 0), at random inputs
    peak = 0.0
    for k in range(20_000):
        x = rng.uniform(0, 100, n)
        e = -emax * np.ones(n) * np.where(rng.random(n) < 0.9, 1.0, -1.0)
        damped.update(x, e, DT)
        undamped.update(x, e, DT)
        if k % 500 == 0:
            peak = max(peak, max(np.abs(damped.evaluate(np.full(n, g))).max() for g in grid[::10]))
    # equilibrium of dTheta = -Gamma Phi e - sigma Theta: |Theta_k| <= Gamma emax / sigma
    bound = gamma * emax / sigma * lay.size
    assert peak <= bound
    final_damped = max(np.abs(damped.evaluate(np.full(n, g))).max() for g in grid)
    final_undamped = max(np.abs(undamped.evaluate(np.full(n, g))).max() for g in grid)
    assert final_damped < 2 * 15.0            # held near the physical bound f_F max = 15 N
    assert final_undamped > 4 * final_damped  # without sigma the weights keep growing
    assert np.abs(damped.weights).max() <= gamma * emax / sigma * 1.01


def test_sigma_acts_only_outside_the_physical_bounds():
    lay = RbfLayout.linear(11)
    bank = RbfBank(lay, [0.0, 0.0], [100.0, 100.0], gamma=1.0, sigma=0.5, lower=0.0, upper=15.0)
    w = np.zeros((2, 11))
    w[0, 5] = 5.0   # output 5 N at mid range: inside [0, 15]
    w[1, 5] = 40.0  # output 40 N: above f_F max
    bank.weights = w
    x = np.array([50.0, 50.0])
    before = bank.evaluate(x)
    for _ in range(100):
        bank.update(x, np.zeros(2), DT)  # no error: only the sigma-modification can act
    after = bank.evaluate(x)
    assert after[0] == pytest.approx(before[0])          # inside: weights are free
    assert after[1] < before[1] and after[1] > 15.0      # outside: damped towards the bounds
    np.testing.assert_allclose(bank.weights[1, 5], 40.0 * (1 - 0.5 * DT) ** 100)


def test_from_params_uses_control_toml():
    robot = load_robot("anthrob")
    p = load_control_params(robot)
    jf = RbfBank.from_params(p.joint_friction)
    mf = RbfBank.from_params(p.muscle_friction)
    assert jf.n == robot.skeleton.nv and jf.layout.size == 15
    assert mf.n == len(robot.muscles) and mf.layout.size == 11
    np.testing.assert_allclose(mf.upper, 0.25 * np.array([m.force_max for m in robot.muscles]))
    np.testing.assert_allclose(np.diff(mf.layout.centres), 0.2)
    assert jf.evaluate(np.zeros(jf.n)).shape == (jf.n,)


def test_bad_shapes_raise_input_errors():
    bank = RbfBank(RbfLayout.linear(5), [0.0, 0.0], [1.0, 1.0], gamma=1.0, sigma=0.1, lower=0, upper=1)
    with pytest.raises(InputError):
        bank.update([0.5, 0.5], [0.1], DT)
    with pytest.raises(InputError):
        bank.weights = np.zeros((3, 5))
    with pytest.raises(InputError):
        RbfBank(RbfLayout.linear(5), [1.0], [0.0], gamma=1.0, sigma=0.1, lower=0, upper=1)
    with pytest.raises(FaultError):  # a diverged controller must not poison the weights silently
        bank.update([0.5, 0.5], [np.nan, 0.0], DT)
    assert np.all(np.isfinite(bank.weights))


def test_small_layouts_by_hand():
    np.testing.assert_allclose(log_spaced_centres(5), [-1.0, -0.01, 0.0, 0.01, 1.0], rtol=1e-12)
    np.testing.assert_allclose(log_spaced_centres(4, smallest=0.1), [-1.0, -0.1, 0.1, 1.0], rtol=1e-12)
    np.testing.assert_allclose(log_spaced_centres(7, smallest=0.01), [-1.0, -0.1, -0.01, 0.0, 0.01, 0.1, 1.0],
                               rtol=1e-12)
    np.testing.assert_array_equal(log_spaced_centres(3), [-1.0, 0.0, 1.0])
    np.testing.assert_array_equal(log_spaced_centres(2), [-1.0, 1.0])
    np.testing.assert_allclose(equidistant_centres(5), [-1.0, -0.5, 0.0, 0.5, 1.0])
    # widths: the larger gap to the neighbours, times the overlap
    np.testing.assert_allclose(widths_from_spacing([-1.0, 0.0, 0.5, 2.0]), [1.0, 1.0, 1.5, 1.5])
    np.testing.assert_allclose(widths_from_spacing([-1.0, 0.0, 0.5, 2.0], overlap=2.0), [2.0, 2.0, 3.0, 3.0])


def test_features_evaluate_and_update_by_hand():
    """Eq. 7.10-7.13, 7.31 with numbers: centres -1, 0, 1 (widths 1), input range 0..4, so x = 3 -> u = 0.5."""
    bank = RbfBank(RbfLayout.linear(3), [0.0], [4.0], gamma=2.0, sigma=0.5, lower=-1.0, upper=1.0,
                   weights=[[0.1, 0.2, 0.3]])
    phi = np.exp(-np.array([1.5 ** 2, 0.5 ** 2, 0.5 ** 2]))
    np.testing.assert_allclose(bank.features([3.0]), [phi], rtol=1e-12)
    y = 0.1 * phi[0] + 0.2 * phi[1] + 0.3 * phi[2]
    np.testing.assert_allclose(bank.evaluate([3.0]), [y], rtol=1e-12)
    # inside the bounds: dTheta = -Gamma Phi e
    assert bank.update([3.0], [0.4], 0.01)[0] == pytest.approx(y, rel=1e-12)
    w1 = np.array([0.1, 0.2, 0.3]) - 0.01 * 2.0 * 0.4 * phi
    np.testing.assert_allclose(bank.weights, [w1], rtol=1e-12)
    # outside the bounds (y > 1): and the sigma term -sigma Theta
    bank.weights = [[2.0, 2.0, 2.0]]
    bank.update([3.0], [0.4], 0.01)
    np.testing.assert_allclose(bank.weights, [2.0 - 0.01 * (2.0 * 0.4 * phi + 0.5 * 2.0)], rtol=1e-12)
    # below the lower bound, too
    bank.weights = [[-2.0, -2.0, -2.0]]
    bank.update([3.0], [0.0], 0.01)
    np.testing.assert_allclose(bank.weights, [-2.0 + 0.01 * 0.5 * 2.0 * np.ones(3)], rtol=1e-12)


def _numpy_update(bank, x, e, dt):
    """Eq. 7.13 with Eq. 7.31 written with numpy (the former implementation of RbfBank.update)."""
    phi = bank.features(x)
    y = np.einsum("nl,nl->n", bank.weights, phi)
    grad = -(bank.gamma * e)[:, None] * phi
    outside = (y < bank.lower) | (y > bank.upper)
    grad -= (bank.sigma * outside)[:, None] * bank.weights
    return y, bank.weights + dt * grad


def test_compiled_update_equals_the_numpy_formula():
    rng = np.random.default_rng(40)
    bank = RbfBank(RbfLayout.log(15), -2.0 * np.ones(4), 2.0, rng.uniform(0.5, 2, 4), 0.3, -0.05, 0.05,
                   weights=rng.normal(0, 0.02, (4, 15)))
    for _ in range(50):
        x, e = rng.normal(0, 1.5, 4), rng.normal(0, 0.5, 4)
        y_ref, theta_ref = _numpy_update(bank, x, e, 0.005)
        y = bank.update(x, e, 0.005)
        np.testing.assert_allclose(y, y_ref, rtol=1e-13, atol=1e-16)
        np.testing.assert_allclose(bank.weights, theta_ref, rtol=1e-13, atol=1e-16)
    before = bank.weights
    with pytest.raises(FaultError):
        bank.update(np.array([np.nan, 0, 0, 0]), np.zeros(4), 0.005)
    np.testing.assert_array_equal(bank.weights, before)      # a refused step leaves the weights
