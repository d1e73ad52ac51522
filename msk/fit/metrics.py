"""Error measures of a fitted muscle model: the columns of Table 4.2 and the Jacobian errors of Table 4.1.

Lengths: mean absolute error, MSE, RMSE [m, m^2, m] and the coefficient of determination R^2 on the
validation samples.  Jacobian: the mean absolute error of L(alpha) against an exact model (the simulator's
path geometry), over the entries of the joints each muscle spans [m/rad].
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class LengthMetrics:
    """``mae`` [m], ``mse`` [m^2], ``rmse`` [m], ``r2`` and the sample count ``n``."""

    n: int
    mae: float
    mse: float
    rmse: float
    r2: float


def length_metrics(measured: ArrayLike, fitted: ArrayLike) -> LengthMetrics:
    """Table 4.2 figures of fitted against measured lengths [m] (1-D arrays of equal length)."""
    y = np.asarray(measured, dtype=float)
    p = np.asarray(fitted, dtype=float)
    if y.shape != p.shape or y.ndim != 1:
        raise ValueError(f"measured and fitted must be 1-D arrays of one shape, got {y.shape}, {p.shape}")
    n = int(y.size)
    if n == 0:
        return LengthMetrics(0, float("nan"), float("nan"), float("nan"), float("nan"))
    e = p - y
    mse = float(np.mean(e * e))
    sst = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(np.sum(e * e)) / sst if sst > 0 else float("nan")
    return LengthMetrics(n, float(np.mean(np.abs(e))), mse, float(np.sqrt(mse)), r2)


@dataclass(frozen=True)
class JacobianErrors:
    """Jacobian errors against an exact model over ``n`` poses: per muscle ``mae`` and ``max`` [m/rad]
    over the spanned entries, ``mae_all`` over every entry of L (unspanned ones included), ``rel`` the
    per-muscle MAE relative to the mean |L| of the exact spanned entries."""

    n: int
    mae: Array
    max: Array
    rel: Array
    mae_all: float

    @property
    def mean(self) -> float:
        return float(np.mean(self.mae))


def jacobian_errors(fitted: Callable[[Array], Array] | Array, exact: Callable[[Array], Array] | Array,
                    alphas: ArrayLike, span: NDArray[np.bool_]) -> JacobianErrors:
    """Compare Jacobians at ``alphas`` (N, nq).  ``fitted`` and ``exact`` are functions alpha -> (m, nv)
    or precomputed (N, m, nv) arrays; ``span`` (m, nv) marks the entries of the joints each muscle spans."""
    A = np.atleast_2d(np.asarray(alphas, dtype=float))

    def stack(f: Callable[[Array], Array] | Array) -> Array:
        if callable(f):
            return np.array([f(a) for a in A])
        return np.asarray(f, dtype=float)

    Lf, Le = stack(fitted), stack(exact)
    err = np.abs(Lf - Le)
    sp = np.asarray(span, dtype=bool)
    cnt = np.maximum(sp.sum(axis=1), 1) * len(A)
    mae = (err * sp).sum(axis=(0, 2)) / cnt
    mx = np.where(sp[None], err, 0.0).max(axis=(0, 2))
    ref = (np.abs(Le) * sp).sum(axis=(0, 2)) / cnt
    rel = mae / np.where(ref > 0, ref, np.nan)
    return JacobianErrors(len(A), mae, mx, rel, float(err.mean()))
