"""msk.fit.basis: the tensor Legendre basis of Eq. 4.61-4.62 (numpy.polynomial.legendre) and its monomials."""

from __future__ import annotations

import numpy as np

from msk.fit.basis import (
    legendre_to_monomial,
    legendre_values,
    monomial_form,
    tensor_basis,
    total_degree_exponents,
)


def test_legendre_values_follow_bonnets_recurrence():
    """Against the recurrence written out here: (n+1) P_{n+1} = (2n+1) z P_n - n P_{n-1} and
    P'_{n+1} = P'_{n-1} + (2n+1) P_n, to 1e-12."""
    z = np.random.default_rng(3).uniform(-1, 1, (40, 3))
    d = 9
    P = [np.ones_like(z), z]
    dP = [np.zeros_like(z), np.ones_like(z)]
    for n in range(1, d):
        P.append(((2 * n + 1) * z * P[n] - n * P[n - 1]) / (n + 1))
        dP.append(dP[n - 1] + (2 * n + 1) * P[n])
    got, dgot = legendre_values(z, d)
    assert np.allclose(got, np.stack(P, axis=-1), atol=1e-12, rtol=0)
    assert np.allclose(dgot, np.stack(dP, axis=-1), atol=1e-12, rtol=0)
    for deg in (0, 1):
        g, dg = legendre_values(z, deg)
        assert g.shape == dg.shape == z.shape + (deg + 1,)
        assert np.array_equal(g, np.stack(P[:deg + 1], axis=-1)) and np.array_equal(dg, np.stack(dP[:deg + 1], -1))


def test_monomial_form_is_the_tensor_basis():
    rng = np.random.default_rng(5)
    E = total_degree_exponents(3, 4)
    coef = rng.standard_normal((2, len(E)))
    inv_scale = np.array([2.0, 0.5, 1.5])
    monos, C, D = monomial_form(E, coef, inv_scale)
    z = rng.uniform(-1, 1, (30, 3))
    zm = np.prod(z[:, None, :] ** np.array(monos)[None], axis=-1)             # (N, n_mono)
    B, dB = tensor_basis(z, E, derivative=True)
    assert np.allclose(zm @ C.T, B @ coef.T, atol=1e-12)
    for j in range(3):
        assert np.allclose(zm @ D[j].T, (dB[..., j] @ coef.T) * inv_scale[j], atol=1e-12)


def test_legendre_values_and_monomial_form_agree():
    z = np.linspace(-1, 1, 11)
    P, dP = legendre_values(z, 9)
    assert np.allclose(P[:, 2], 0.5 * (3 * z ** 2 - 1))
    T = legendre_to_monomial(9)
    Zp = z[:, None] ** np.arange(10)
    assert np.allclose(Zp @ T, P, atol=1e-12)
    h = 1e-6
    Pp, _ = legendre_values(z + h, 9)
    Pm, _ = legendre_values(z - h, 9)
    assert np.allclose((Pp - Pm) / (2 * h), dP, atol=1e-6)


def test_total_degree_exponents():
    E = total_degree_exponents(3, 4)
    assert len(E) == 35 and E.sum(axis=1).max() == 4
    assert tuple(E[0]) == (0, 0, 0)
    assert len({tuple(e) for e in E}) == 35


def test_tensor_basis_derivative_is_analytic():
    rng = np.random.default_rng(0)
    E = total_degree_exponents(3, 5)
    z = rng.uniform(-0.9, 0.9, size=(4, 3))
    B, dB = tensor_basis(z, E, derivative=True)
    h = 1e-6
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        fd = (tensor_basis(z + e, E)[0] - tensor_basis(z - e, E)[0]) / (2 * h)
        assert np.allclose(dB[..., j], fd, atol=1e-6)
