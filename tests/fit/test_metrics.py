"""msk.fit.metrics: Table 4.2 figures and Jacobian errors."""

from __future__ import annotations

import numpy as np
import pytest

from msk.fit.metrics import jacobian_errors, length_metrics


def test_length_metrics_known_values():
    y = np.array([0.0, 1.0, 2.0, 3.0])
    p = y + np.array([0.1, -0.1, 0.1, -0.1])
    m = length_metrics(y, p)
    assert m.n == 4
    assert np.isclose(m.mae, 0.1) and np.isclose(m.mse, 0.01) and np.isclose(m.rmse, 0.1)
    assert np.isclose(m.r2, 1 - 0.04 / 5.0)
    with pytest.raises(ValueError):
        length_metrics(y, p[:3])
    assert np.isnan(length_metrics(np.zeros(0), np.zeros(0)).rmse)


def test_jacobian_errors_use_spanned_entries():
    span = np.array([[True, False], [True, True]])
    exact = np.array([[[1.0, 0.0], [2.0, -2.0]]])
    fitted = exact + np.array([[[0.1, 0.0], [0.2, -0.2]]])
    e = jacobian_errors(fitted, exact, np.zeros((1, 3)), span)
    assert np.allclose(e.mae, [0.1, 0.2]) and np.allclose(e.max, [0.1, 0.2])
    assert np.allclose(e.rel, [0.1, 0.1])
    assert np.isclose(e.mae_all, 0.5 / 4) and np.isclose(e.mean, 0.15)
    e2 = jacobian_errors(lambda a: fitted[0], lambda a: exact[0], np.zeros((2, 3)), span)
    assert e2.n == 2 and np.allclose(e2.mae, e.mae)
