"""The polynomial basis of the muscle model (Eq. 4.61-4.62): tensor Legendre polynomials and their monomials.

Legendre values, derivatives and the conversion to monomials come from :mod:`numpy.polynomial.legendre`
(``legvander``, ``legder``, ``leg2poly``).  They are used at fit time (batch design matrices) and at load
time (the tables of :class:`~msk.fit.model.MuscleModel`); the single-pose path of the control loop
evaluates the precomputed monomial tables only, so numpy.polynomial never runs per control period.
"""

from __future__ import annotations

import numpy as np
from numpy.polynomial import legendre as npleg
from numpy.typing import NDArray

Array = NDArray[np.float64]


def legendre_to_monomial(degree: int) -> Array:
    """(degree+1, degree+1) matrix T with P_n(z) = sum_k T[k, n] z^k (Legendre polynomials, Eq. 4.61 basis)."""
    T = np.zeros((degree + 1, degree + 1))
    for n in range(degree + 1):
        c = npleg.leg2poly(np.eye(degree + 1)[n])
        T[:c.size, n] = c
    return T


def legendre_values(z: Array, degree: int) -> tuple[Array, Array]:
    """Legendre polynomials P_0..P_degree and their derivatives at ``z`` (..., ) -> (..., degree+1) each."""
    z = np.asarray(z, dtype=float)
    P = npleg.legvander(z, degree)
    if degree == 0:
        return P, np.zeros_like(P)
    # d P_n / dz in the Legendre basis of degree - 1: column n of legder(I)
    D = npleg.legder(np.eye(degree + 1), axis=0)                   # (degree, degree+1)
    return P, npleg.legvander(z, degree - 1) @ D


def total_degree_exponents(n_vars: int, degree: int) -> NDArray[np.int64]:
    """All exponent tuples (n_terms, n_vars) with total degree <= ``degree``, ordered by total degree."""
    out: list[tuple[int, ...]] = [()]
    for _ in range(n_vars):
        out = [e + (k,) for e in out for k in range(degree + 1) if sum(e) + k <= degree]
    arr = np.array(sorted(out, key=lambda e: (sum(e), tuple(-x for x in e))), dtype=np.int64)
    return arr.reshape(len(out), n_vars)


def tensor_basis(z: Array, exponents: NDArray[np.int64], degree: int | None = None,
                 derivative: bool = False) -> tuple[Array, Array | None]:
    """Tensor Legendre basis B[..., t] = prod_j P_{E[t,j]}(z[..., j]) and optionally dB/dz [..., t, j].

    ``z`` (..., n_vars) in [-1, 1] (scaled chart coordinates), ``exponents`` (n_terms, n_vars).
    """
    z = np.asarray(z, dtype=float)
    d = int(exponents.max(initial=0)) if degree is None else degree
    P, dP = legendre_values(z, d)                                   # (..., n_vars, d+1)
    nv = z.shape[-1]
    cols = np.arange(nv)
    V = P[..., cols, exponents]                                     # (..., n_terms, n_vars)
    B = V.prod(axis=-1)
    if not derivative:
        return B, None
    dV = dP[..., cols, exponents]
    dB = np.empty(V.shape)
    for j in range(nv):
        others = np.delete(V, j, axis=-1).prod(axis=-1) if nv > 1 else 1.0
        dB[..., j] = dV[..., j] * others
    return B, dB


def monomial_form(exponents: NDArray[np.int64], coef: Array, inv_scale: Array
                  ) -> tuple[list[tuple[int, ...]], Array, Array]:
    """The tensor Legendre polynomials ``coef @ B(z)`` (:func:`tensor_basis`) in monomials of z.

    Returns the monomial exponents (the downward closure of ``exponents``, ordered by total degree), the
    coefficients C (m, n_mono) with ``coef @ B(z) = C @ z^monos`` and the chart gradients D (n_vars, m,
    n_mono): ``d/dc_j (coef @ B) = D[j] @ z^monos`` for the chart variables ``c = centre + z / inv_scale``.
    """
    n_vars = exponents.shape[1]
    d = int(exponents.max(initial=0))
    T = legendre_to_monomial(d)
    closure: set[tuple[int, ...]] = {(0,) * n_vars}
    todo = [tuple(int(x) for x in e) for e in exponents]
    while todo:
        f = todo.pop()
        if f not in closure:
            closure.add(f)
            todo += [f[:j] + (f[j] - 1,) + f[j + 1:] for j in range(n_vars) if f[j] > 0]
    monos = sorted(closure, key=lambda e: (sum(e), tuple(-x for x in e)))
    index = {e: i for i, e in enumerate(monos)}
    C = np.zeros((coef.shape[0], len(monos)))
    for t, row in enumerate(exponents.tolist()):
        # prod_j P_{e_j}(z_j) = prod_j sum_k T[k, e_j] z_j^k
        terms: list[tuple[tuple[int, ...], float]] = [((), 1.0)]
        for ej in row:
            terms = [(kk + (k,), w * T[k, ej]) for kk, w in terms for k in range(ej + 1) if T[k, ej] != 0.0]
        for kk, w in terms:
            C[:, index[kk]] += coef[:, t] * w
    D = np.zeros((n_vars, coef.shape[0], len(monos)))
    for i, e in enumerate(monos):
        for j in range(n_vars):
            if e[j] > 0:
                D[j, :, index[e[:j] + (e[j] - 1,) + e[j + 1:]]] += C[:, i] * e[j] * inv_scale[j]
    return monos, C, D
