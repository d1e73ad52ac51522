"""Polynomial regression of muscle lengths (Section 2.3.1, Eq. 2.13-2.16; Section 4.3.2, Eq. 4.61-4.62).

For a muscle on one revolute joint the length is a polynomial of the angle, ``l(q) = sum_k a_k q^k``
(Eq. 4.61), fitted by least squares (Eq. 2.16) with its degree chosen by the validation error, and the
Jacobian entry is its analytic derivative (Eq. 4.62).  msk writes the polynomial in the Legendre basis of
the angle scaled to [-1, 1] (the same space of functions as Eq. 4.61, but well conditioned up to high
degrees).

The same least squares fits a tensor Legendre polynomial of low total degree in several chart variables
(quaternion vector parts and angles): the smooth base of the MLP muscles (:mod:`msk.fit.mlp` fits what it
leaves).  With several sessions each session gets its own constant (the spindle angle's zero may differ
between recordings); the shape is shared.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from msk.fit.basis import tensor_basis, total_degree_exponents

Array = NDArray[np.float64]


@dataclass
class PolyFit:
    """A least-squares polynomial fit of one muscle.

    ``exponents`` (n_terms, n_vars) over the scaled variables (the constant term has coefficient 0:
    the constant is ``session_offsets``), ``coef`` (n_terms,) [m], ``session_offsets`` (n_sessions,) [m],
    ``degree``, and for a degree search ``val_rmse_by_degree`` {degree: validation RMSE [m]}.
    """

    exponents: NDArray[np.int64]
    coef: Array
    session_offsets: Array
    degree: int
    val_rmse_by_degree: dict[int, float]

    def predict(self, z: Array, session: NDArray[np.int64]) -> Array:
        """Fitted lengths [m] at scaled variables ``z`` (N, n_vars) of samples from ``session`` (N,)."""
        B, _ = tensor_basis(z, self.exponents)
        return B @ self.coef + self.session_offsets[session]


def least_squares(B: Array, y: Array, session: NDArray[np.int64], n_sessions: int,
                  ridge: float = 1e-10) -> tuple[Array, Array]:
    """Solve min ||[B | S] [a; c] - y||^2 (Eq. 2.14-2.16) with one constant per session.

    ``B`` (N, n_terms) must have its constant column first (it is replaced by the session constants);
    a tiny ridge ``ridge * trace / n`` keeps the normal equations regular.  Returns (coef, offsets).
    """
    n_terms = B.shape[1]
    S = np.zeros((B.shape[0], n_sessions))
    S[np.arange(B.shape[0]), session] = 1.0
    X = np.hstack([B[:, 1:], S])
    A = X.T @ X
    A[np.diag_indices_from(A)] += ridge * np.trace(A) / A.shape[0]
    sol = np.linalg.solve(A, X.T @ y)
    coef = np.zeros(n_terms)
    coef[1:] = sol[:n_terms - 1]
    return coef, sol[n_terms - 1:]


def fit_polynomial(z: Array, y: Array, train: NDArray[np.bool_], session: NDArray[np.int64],
                   n_sessions: int, degree: int) -> PolyFit:
    """Tensor Legendre polynomial of total degree ``degree`` in ``z`` (N, n_vars), fitted on ``train``."""
    E = total_degree_exponents(z.shape[1], degree)
    B, _ = tensor_basis(z[train], E)
    coef, off = least_squares(B, y[train], session[train], n_sessions)
    return PolyFit(E, coef, off, degree, {})


def fit_polynomial_by_validation(z: Array, y: Array, train: NDArray[np.bool_], val: NDArray[np.bool_],
                                 session: NDArray[np.int64], n_sessions: int, max_degree: int = 12,
                                 tolerance: float = 0.02) -> PolyFit:
    """Eq. 4.61 with the degree chosen by validation: the lowest degree 1..``max_degree`` whose validation
    RMSE is within ``tolerance`` (relative) of the best one; refitted on the training samples."""
    scores: dict[int, float] = {}
    fits: dict[int, PolyFit] = {}
    for d in range(1, max_degree + 1):
        f = fit_polynomial(z, y, train, session, n_sessions, d)
        r = f.predict(z[val], session[val]) - y[val]
        scores[d] = float(np.sqrt(np.mean(r * r)))
        fits[d] = f
    best = min(scores.values())
    chosen = min(d for d, s in scores.items() if s <= best * (1.0 + tolerance))
    out = fits[chosen]
    out.val_rmse_by_degree = scores
    return out


def scale_to_unit(x: Array, lower: Array, upper: Array) -> tuple[Array, Array]:
    """Centre and half-width mapping [lower, upper] to [-1, 1] (zero widths become 1)."""
    c = 0.5 * (np.asarray(lower) + np.asarray(upper))
    s = 0.5 * (np.asarray(upper) - np.asarray(lower))
    s = np.where(s > 1e-12, s, 1.0)
    return c, s
