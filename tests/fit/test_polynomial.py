"""msk.fit.polynomial: least-squares Legendre polynomials, degree by validation (Eq. 4.61-4.62)."""

from __future__ import annotations

import numpy as np

from msk.fit.basis import tensor_basis
from msk.fit.polynomial import fit_polynomial, fit_polynomial_by_validation, least_squares


def test_degree_is_chosen_by_validation():
    rng = np.random.default_rng(1)
    q = rng.uniform(-1, 1, 3000)
    y = 0.02 * q - 0.004 * q ** 2 + 0.003 * q ** 3 + rng.normal(scale=2e-5, size=q.size)
    train = np.arange(q.size) % 5 != 0
    s = np.zeros(q.size, dtype=np.int64)
    f = fit_polynomial_by_validation(q[:, None], y, train, ~train, s, 1, max_degree=10)
    assert f.degree == 3
    assert f.val_rmse_by_degree[3] < 3e-5 < f.val_rmse_by_degree[2]
    # Eq. 4.62: the analytic derivative
    _, dB = tensor_basis(np.array([[0.3]]), f.exponents, derivative=True)
    assert np.isclose(dB[0, :, 0] @ f.coef, 0.02 - 0.008 * 0.3 + 0.009 * 0.09, atol=2e-4)


def test_each_session_gets_its_own_offset():
    rng = np.random.default_rng(2)
    q = rng.uniform(-1, 1, 2000)
    s = (np.arange(q.size) >= 1000).astype(np.int64)
    y = 0.01 * q ** 2 + np.where(s == 1, 0.05, -0.02)
    f = fit_polynomial(q[:, None], y, np.ones(q.size, bool), s, 2, 2)
    assert np.allclose(f.session_offsets - f.session_offsets[0], [0.0, 0.07], atol=1e-9)
    assert np.allclose(f.predict(q[:, None], s), y, atol=1e-9)


def test_least_squares_drops_the_constant_column():
    B = np.column_stack([np.ones(10), np.arange(10.0)])
    coef, off = least_squares(B, 2.0 + 3.0 * np.arange(10.0), np.zeros(10, np.int64), 1)
    assert coef[0] == 0.0 and np.isclose(coef[1], 3.0) and np.isclose(off[0], 2.0)
