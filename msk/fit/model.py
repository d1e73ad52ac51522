"""The fitted muscle model, evaluated with numpy only: lengths l(alpha) and the muscle Jacobian L(alpha).

``MuscleModel`` is what ``msk fit-jacobian`` writes and ``load_muscle_model(DIR)`` returns (design.md,
"Fitted muscle model").  It never imports torch: the MLP weights were exported to numpy arrays and the
Jacobian is the exact derivative of the fitted functions (analytic back-propagation through the MLP,
analytic derivative of the polynomials), not a finite difference.

Inputs (features).  For every joint of the skeleton, in skeleton order:

* a spherical joint contributes the four components ``(w, x, y, z)`` (thesis order) of the unit quaternion
  ``x = hemisphere(Qref~ o Q)``: the joint's orientation relative to a reference orientation ``Qref`` (the
  mean orientation of the samples), on the hemisphere ``w >= 0`` (Section 5.2).  Relative to the centre of
  the sampled workspace ``w`` stays far from 0, where the hemisphere flip would be discontinuous;
* a revolute (or prismatic) joint contributes its angle [rad] (position [m]).

The polynomials use the chart ``c``: the vector part ``(x, y, z)`` of each relative quaternion and the
angles.  Every muscle's length is

    l_i(alpha) = l0_i + p_i(c) + n_i(features)                                   (Eq. 4.61 / Section 4.3.3)

with ``p_i`` a polynomial in a tensor Legendre basis (Eq. 4.61; for a muscle on one revolute joint the
whole model, its degree chosen by validation) and ``n_i`` a multilayer perceptron (Eq. 2.17-2.23; absent
for polynomial muscles) that fits what the polynomial leaves.  Both depend only on the joints the muscle
spans (``muscle.joints`` in robot.toml); the Jacobian columns of the other joints are exactly zero.

Jacobian (Eq. 4.56-4.58).  ``L = dl/dfeatures . dfeatures/dv``: a revolute angle maps 1:1; for a
spherical joint ``dx/dt = 1/2 U(x)^T omega'`` (Eq. A.43 applied to ``x = Qref~ o Q``, omega' the
moving-frame angular velocity, Pinocchio's tangent), the product ``L_alpha(alpha) A(alpha)`` of Eq. 4.58
written in the relative chart.  The hemisphere sign cancels: ``U(-x)^T = -U(x)^T``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from msk.errors import InputError

Array = NDArray[np.float64]

#: Activation functions the evaluator knows (name -> (f, f' from (pre-activation, activation))).
ACTIVATIONS = ("tanh", "silu", "softplus")


class OutOfDomainWarning(UserWarning):
    """A muscle model was evaluated far outside the region its samples covered (extrapolation)."""


# ---- polynomial basis (shared with the fitting code) ------------------------------------------------
def legendre_to_monomial(degree: int) -> Array:
    """(degree+1, degree+1) matrix T with P_n(z) = sum_k T[k, n] z^k (Legendre polynomials, Eq. 4.61 basis)."""
    T = np.zeros((degree + 1, degree + 1))
    T[0, 0] = 1.0
    if degree >= 1:
        T[1, 1] = 1.0
    for n in range(1, degree):
        # (n+1) P_{n+1} = (2n+1) z P_n - n P_{n-1}
        T[1:, n + 1] += (2 * n + 1) * T[:-1, n]
        T[:, n + 1] -= n * T[:, n - 1]
        T[:, n + 1] /= n + 1
    return T


def legendre_values(z: Array, degree: int) -> tuple[Array, Array]:
    """Legendre polynomials P_0..P_degree and their derivatives at ``z`` (..., ) -> (..., degree+1) each."""
    z = np.asarray(z, dtype=float)
    P = np.empty(z.shape + (degree + 1,))
    dP = np.empty_like(P)
    P[..., 0] = 1.0
    dP[..., 0] = 0.0
    if degree >= 1:
        P[..., 1] = z
        dP[..., 1] = 1.0
    for n in range(1, degree):
        P[..., n + 1] = ((2 * n + 1) * z * P[..., n] - n * P[..., n - 1]) / (n + 1)
        dP[..., n + 1] = dP[..., n - 1] + (2 * n + 1) * P[..., n]
    return P, dP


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


# ---- the model -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class JointLayout:
    """Where a joint sits in ``alpha`` (idx_q), ``v`` (idx_v), the features (idx_f) and the chart (idx_c)."""

    name: str
    kind: str        # "spherical", "revolute", "prismatic"
    idx_q: int
    idx_v: int
    idx_f: int
    idx_c: int

    @property
    def is_spherical(self) -> bool:
        return self.kind == "spherical"

    @property
    def n_f(self) -> int:
        return 4 if self.is_spherical else 1

    @property
    def n_c(self) -> int:
        return 3 if self.is_spherical else 1

    @property
    def n_v(self) -> int:
        return 3 if self.is_spherical else 1


class FeatureMap:
    """alpha (N, nq) -> model features (N, n_features) and chart coordinates (N, n_chart).

    ``joints`` the layout, ``ref_quats`` (n_spherical, 4) the reference orientations Qref (thesis order),
    one per spherical joint in skeleton order.  See the module docstring.
    """

    def __init__(self, joints: list[JointLayout], nq: int, nv: int, ref_quats: Array) -> None:
        from msk.model import quaternion as quat

        self.joints = list(joints)
        self.nq, self.nv = int(nq), int(nv)
        self.ref_quats = np.asarray(ref_quats, dtype=float).reshape(-1, 4)
        self.n_features = sum(j.n_f for j in self.joints)
        self.n_chart = sum(j.n_c for j in self.joints)
        sph = [j for j in self.joints if j.is_spherical]
        if len(sph) != len(self.ref_quats):
            raise InputError(f"{len(sph)} spherical joints but {len(self.ref_quats)} reference quaternions")
        G = np.zeros((self.nq, self.n_features))
        perm = np.zeros((4, 4))          # thesis (w,x,y,z) = perm @ pinocchio (x,y,z,w)
        perm[0, 3] = perm[1, 0] = perm[2, 1] = perm[3, 2] = 1.0
        for s, j in enumerate(sph):
            rel = quat.left_matrix(quat.conjugate(self.ref_quats[s])) @ perm   # x = Qref~ o Q
            G[j.idx_q:j.idx_q + 4, j.idx_f:j.idx_f + 4] = rel.T
        for j in self.joints:
            if not j.is_spherical:
                G[j.idx_q, j.idx_f] = 1.0
        self.G = G
        self.sph_f = [j.idx_f for j in sph]
        self.sph_v = [j.idx_v for j in sph]
        self.chart_from_f = np.array([j.idx_f + (1 + k if j.is_spherical else 0)
                                      for j in self.joints for k in range(j.n_c)], dtype=np.int64)
        self.dof_f = np.array([j.idx_f for j in self.joints if not j.is_spherical], dtype=np.int64)
        self.dof_v = np.array([j.idx_v for j in self.joints if not j.is_spherical], dtype=np.int64)

    def joint(self, name: str) -> JointLayout:
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(name)

    def features(self, A: Array) -> Array:
        F = A @ self.G
        for f0 in self.sph_f:
            q = F[:, f0:f0 + 4]
            n = np.sqrt(np.einsum("ij,ij->i", q, q))
            q *= (np.where(q[:, 0] < 0.0, -1.0, 1.0) / n)[:, None]
        return F

    def chart(self, A: Array) -> Array:
        return self.features(A)[:, self.chart_from_f]


@dataclass
class MLPStack:
    """G multilayer perceptrons of identical shape evaluated together (batched matrix products).

    ``weights[0]`` (n_features, G, H1) acts on the raw features (input normalisation folded in; rows of
    features a network does not use are zero), ``weights[i]`` (G, H_i, H_{i+1}), the last (G, H_last, o)
    maps to the ``o`` outputs of each network (output scaling folded in); ``biases`` match.  ``rows``
    (G, o): the muscle index of each output.  ``activation`` in :data:`ACTIVATIONS`.
    """

    weights: list[Array]
    biases: list[Array]
    rows: NDArray[np.int64]
    activation: str = "tanh"

    def __post_init__(self) -> None:
        if self.activation not in ACTIVATIONS:
            raise InputError(f"unknown activation {self.activation!r}; valid: {', '.join(ACTIVATIONS)}")
        W0 = self.weights[0]
        self._nf, self._G, self._H = W0.shape
        self._W0 = np.ascontiguousarray(W0.reshape(self._nf, self._G * self._H))
        self._b0 = np.ascontiguousarray(self.biases[0].reshape(self._G * self._H))
        # (G, 1, H) biases for the batched layers
        self._hidden = [(np.ascontiguousarray(w), np.ascontiguousarray(b.reshape(self._G, 1, -1)))
                        for w, b in zip(self.weights[1:-1], self.biases[1:-1], strict=True)]
        self._Wout = np.ascontiguousarray(self.weights[-1])                # (G, H, o)
        self._bout = np.ascontiguousarray(self.biases[-1].reshape(self._G, 1, -1))
        self._WoutT = np.ascontiguousarray(np.swapaxes(self._Wout, 1, 2))  # (G, o, H)
        self._hiddenT = [np.ascontiguousarray(np.swapaxes(w, 1, 2)) for w, _ in self._hidden]
        self._W0g = np.ascontiguousarray(np.transpose(W0, (1, 2, 0)))     # (G, H, n_features)

    @property
    def n_outputs(self) -> int:
        return int(self._Wout.shape[2])

    @property
    def hidden_sizes(self) -> list[int]:
        return [int(self._H)] + [int(w.shape[2]) for w, _ in self._hidden]

    def _act(self, a: Array) -> tuple[Array, Array]:
        """Activation and its derivative."""
        if self.activation == "tanh":
            h = np.tanh(a)
            return h, 1.0 - h * h
        s = 1.0 / (1.0 + np.exp(-a))
        if self.activation == "silu":
            return a * s, s * (1.0 + a * (1.0 - s))
        return np.logaddexp(0.0, a), s

    def evaluate(self, F: Array, jacobian: bool) -> tuple[Array, Array | None]:
        """Outputs (G, N, o) and, if asked, d outputs / d features (G, o, N, n_features). ``F`` (N, n_f)."""
        N = F.shape[0]
        a = F @ self._W0 + self._b0                                  # (N, G*H)
        h, d = self._act(a)
        h = h.reshape(N, self._G, self._H).transpose(1, 0, 2)        # (G, N, H)
        derivs = [d.reshape(N, self._G, self._H).transpose(1, 0, 2)]
        for W, b in self._hidden:
            h, d = self._act(np.matmul(h, W) + b)
            derivs.append(d)
        out = np.matmul(h, self._Wout) + self._bout                  # (G, N, o)
        if not jacobian:
            return out, None
        # back-propagate each output: g (G, o, N, H)
        g = self._WoutT[:, :, None, :] * derivs[-1][:, None, :, :]
        for k in range(len(self._hidden) - 1, -1, -1):
            g = np.matmul(g, self._hiddenT[k][:, None, :, :]) * derivs[k][:, None, :, :]
        grad = np.matmul(g, self._W0g[:, None, :, :])                # (G, o, N, n_f)
        return out, grad


@dataclass
class DomainGrid:
    """Coverage of the samples in one group's chart coordinates: occupied cells of a regular grid.

    ``vars`` chart indices, ``lower`` and ``cell`` the grid origin and cell size, ``shape`` cells per
    dimension (padded by 2 cells on every side), ``inside`` the keys of cells within one cell of an
    occupied one, ``near`` those within two cells (outside ``near`` counts as far outside).
    """

    name: str
    vars: NDArray[np.int64]
    lower: Array
    cell: Array
    shape: NDArray[np.int64]
    inside: NDArray[np.int64]
    near: NDArray[np.int64]

    def __post_init__(self) -> None:
        self._strides = np.concatenate([np.cumprod(self.shape[::-1])[::-1][1:], [1]]).astype(np.int64)
        self._inside = set(self.inside.tolist())
        self._near = set(self.near.tolist())

    def keys(self, C: Array) -> NDArray[np.int64]:
        """Cell keys of chart points (N, n_chart); -1 outside the padded grid."""
        idx = np.floor((C[:, self.vars] - self.lower) / self.cell).astype(np.int64)
        ok = np.all((idx >= 0) & (idx < self.shape), axis=1)
        return np.where(ok, idx @ self._strides, -1)

    def contains(self, C: Array, near: bool = False) -> NDArray[np.bool_]:
        s = self._near if near else self._inside
        return np.array([k in s for k in self.keys(C).tolist()], dtype=bool)


@dataclass
class MuscleModel:
    """Fitted muscle lengths and muscle Jacobian of a robot (design.md; Eq. 4.44, 4.56-4.58, 4.61-4.62).

    Build it with :func:`msk.fit.fitting.fit_muscle_model` or load it with :func:`load_muscle_model`.
    ``lengths(alpha)`` (m,) [m] up to each muscle's constant offset, ``jacobian(alpha)`` (m, nv) [m/rad]
    with ``ldot = L v``, rows in robot.toml order; ``in_domain(alpha)``.  numpy only.
    """

    robot_name: str
    muscle_names: list[str]
    muscle_kinds: list[str]            # "polynomial" or "mlp" per muscle
    joints: list[JointLayout]
    nq: int
    nv: int
    ref_quats: Array                   # (n_spherical, 4) reference orientation Qref, thesis order
    offset: Array                      # (m,) l0 [m]
    poly_center: Array                 # (n_chart,)
    poly_scale: Array                  # (n_chart,)
    poly_exponents: NDArray[np.int64]  # (n_terms, n_chart)
    poly_coef: Array                   # (m, n_terms) [m]
    mlps: list[MLPStack]
    span: NDArray[np.bool_]            # (m, nv)
    domains: list[DomainGrid]
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.m = len(self.muscle_names)
        self.fmap = FeatureMap(self.joints, self.nq, self.nv, self.ref_quats)
        self.n_features = self.fmap.n_features
        self.n_chart = self.fmap.n_chart
        self._sph_f, self._sph_v = self.fmap.sph_f, self.fmap.sph_v
        self._chart_from_f = self.fmap.chart_from_f
        self._dof_f, self._dof_v = self.fmap.dof_f, self.fmap.dof_v
        # U(x)^T (4x3) = x[_UT_IDX] * _UT_SGN  (Eq. A.39, thesis order)
        self._ut_idx = np.array([[1, 2, 3], [0, 3, 2], [3, 0, 1], [2, 1, 0]])
        self._ut_sgn = 0.5 * np.array([[-1, -1, -1], [1, -1, 1], [1, 1, -1], [-1, 1, 1]], dtype=float)
        self._deg = int(self.poly_exponents.max(initial=0))
        self._T = legendre_to_monomial(self._deg)
        self._Tder = self._T[1:] * np.arange(1, self._deg + 1)[:, None]        # d/dz of z^k -> k z^(k-1)
        self._chart_cols = np.arange(self.n_chart)
        self._others = np.array([[i for i in range(self.n_chart) if i != j] for j in range(self.n_chart)],
                                dtype=np.int64).reshape(self.n_chart, max(self.n_chart - 1, 0))
        self._coef_scaled = self.poly_coef  # (m, n_terms)
        self._inv_scale = 1.0 / self.poly_scale
        self._span_f = np.ascontiguousarray(self.span.astype(float))
        self._warned = False

    # ---- public API ----------------------------------------------------------------------------------
    def lengths(self, alpha: ArrayLike) -> Array:
        """Muscle lengths l(alpha) [m], shape (m,), each up to its constant offset l0 (Eq. 4.44)."""
        return self._evaluate(self._alpha(alpha), jacobian=False)[0][0]

    def jacobian(self, alpha: ArrayLike) -> Array:
        """Muscle Jacobian L(alpha) = L_alpha A(alpha) (Eq. 4.58), shape (m, nv) [m/rad]: ldot = L v."""
        return self._evaluate(self._alpha(alpha), jacobian=True)[1][0]

    def lengths_and_jacobian(self, alpha: ArrayLike) -> tuple[Array, Array]:
        l, L = self._evaluate(self._alpha(alpha), jacobian=True)
        return l[0], L[0]

    def lengths_batch(self, alphas: ArrayLike) -> Array:
        """Lengths at many configurations: (N, nq) -> (N, m) [m]."""
        return self._evaluate(self._alphas(alphas), jacobian=False)[0]

    def jacobian_batch(self, alphas: ArrayLike) -> Array:
        """Jacobians at many configurations: (N, nq) -> (N, m, nv)."""
        return self._evaluate(self._alphas(alphas), jacobian=True)[1]

    def in_domain(self, alpha: ArrayLike) -> bool | NDArray[np.bool_]:
        """Whether ``alpha`` (nq,) lies in the region the samples covered (every group of joints within
        one grid cell of sampled poses); (N, nq) gives an (N,) array."""
        a = np.asarray(alpha, dtype=float)
        single = a.ndim == 1
        C = self.chart(np.atleast_2d(a))
        ok = np.ones(C.shape[0], dtype=bool)
        for d in self.domains:
            ok &= d.contains(C)
        return bool(ok[0]) if single else ok

    def features(self, alphas: ArrayLike) -> Array:
        """Model inputs (N, n_features): relative hemisphere quaternions (w, x, y, z) and angles."""
        return self._features(self._alphas(alphas))

    def chart(self, alphas: ArrayLike) -> Array:
        """Chart coordinates (N, n_chart): quaternion vector parts and angles (the polynomial variables)."""
        return self._features(self._alphas(alphas))[:, self._chart_from_f]

    def describe(self) -> str:
        kinds = {k: self.muscle_kinds.count(k) for k in sorted(set(self.muscle_kinds))}
        return (f"muscle model of {self.robot_name}: {self.m} muscles ("
                + ", ".join(f"{v} {k}" for k, v in kinds.items()) + ")")

    # ---- internals -----------------------------------------------------------------------------------
    def _alpha(self, alpha: ArrayLike) -> Array:
        a = np.asarray(alpha, dtype=float)
        if a.shape != (self.nq,):
            raise InputError(f"configuration alpha must have nq = {self.nq} entries for {self.robot_name}, "
                             f"got shape {a.shape}")
        return a[None, :]

    def _alphas(self, alphas: ArrayLike) -> Array:
        a = np.asarray(alphas, dtype=float)
        if a.ndim == 1:
            a = a[None, :]
        if a.ndim != 2 or a.shape[1] != self.nq:
            raise InputError(f"configurations must have shape (N, {self.nq}) for {self.robot_name}, "
                             f"got {a.shape}")
        return a

    def _features(self, A: Array) -> Array:
        return self.fmap.features(A)

    def _check_domain(self, C: Array) -> None:
        for d in self.domains:
            far = ~d.contains(C, near=True)
            if far.any():
                self._warned = True
                warnings.warn(OutOfDomainWarning(
                    f"muscle model of {self.robot_name} evaluated far outside the sampled workspace of "
                    f"{d.name} (chart coordinates {np.round(C[int(np.argmax(far))], 3).tolist()}); the fitted "
                    "lengths and Jacobian extrapolate there. Record samples that cover this region. "
                    "(warned once per model)"), stacklevel=4)
                return

    def _evaluate(self, A: Array, jacobian: bool) -> tuple[Array, Array | None]:
        N = A.shape[0]
        F = self._features(A)
        C = F[:, self._chart_from_f]
        if not self._warned and self.domains:
            self._check_domain(C)
        # polynomial part: Legendre values from powers (P = z^k @ T)
        Z = (C - self.poly_center) * self._inv_scale                         # (N, nc)
        Zp = Z[:, :, None] ** np.arange(self._deg + 1)                         # (N, nc, d+1)
        P = Zp @ self._T
        V = P[:, self._chart_cols, self.poly_exponents]                        # (N, nt, nc)
        B = V.prod(axis=2)                                                     # (N, nt)
        lengths = B @ self.poly_coef.T + self.offset                           # (N, m)
        gradF = None
        if jacobian:
            dP = Zp[:, :, :-1] @ self._Tder if self._deg > 0 else np.zeros_like(P)
            dV = dP[:, self._chart_cols, self.poly_exponents]                  # (N, nt, nc)
            if self.n_chart > 1:
                dB = dV * V[:, :, self._others].prod(axis=3)
            else:
                dB = dV
            gradC = np.einsum("mt,ntc->nmc", self.poly_coef, dB) * self._inv_scale   # (N, m, nc)
            gradF = np.zeros((N, self.m, self.n_features))
            gradF[:, :, self._chart_from_f] = gradC
        for stack in self.mlps:
            out, g = stack.evaluate(F, jacobian)                              # (G, N, o), (G, o, N, nf)
            rows = stack.rows                                                  # (G, o)
            lengths[:, rows.reshape(-1)] += out.transpose(1, 0, 2).reshape(N, -1)
            if jacobian:
                gradF[:, rows.reshape(-1), :] += g.transpose(2, 0, 1, 3).reshape(N, -1, self.n_features)
        if not jacobian:
            return lengths, None
        L = np.zeros((N, self.m, self.nv))
        for f0, v0 in zip(self._sph_f, self._sph_v, strict=True):
            x = F[:, f0:f0 + 4]
            Ut = x[:, self._ut_idx] * self._ut_sgn                            # (N, 4, 3) = 1/2 U(x)^T
            L[:, :, v0:v0 + 3] = gradF[:, :, f0:f0 + 4] @ Ut
        if len(self._dof_f):
            L[:, :, self._dof_v] = gradF[:, :, self._dof_f]
        L *= self._span_f
        return lengths, L


def load_muscle_model(directory: str | Path) -> MuscleModel:
    """Load a fitted muscle model directory written by ``msk fit-jacobian`` (numpy only, no torch).

    Raises :class:`~msk.errors.DataFileError` naming the directory and what is wrong with it.
    """
    from msk.fit.artifact import read_model

    return read_model(directory)
