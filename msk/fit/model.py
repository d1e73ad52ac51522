"""The fitted muscle model, evaluated with numpy only: lengths l(alpha) and the muscle Jacobian L(alpha).

``MuscleModel`` is what ``msk fit-jacobian`` writes and ``load_muscle_model(DIR)`` returns (design.md,
"Fitted muscle model").  It never imports torch: the MLP weights were exported to numpy arrays and the
Jacobian is the exact derivative of the fitted functions (analytic differentiation of the MLPs --
back-propagation in the batch path, forward mode along the velocity directions in the single-pose path
of the control loop -- and of the polynomials), not a finite difference.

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
whole model, its degree chosen by validation) and ``n_i`` the mean of one or more multilayer perceptrons
(Eq. 2.17-2.23; absent for polynomial muscles) that fit what the polynomial leaves.  The networks' first,
fixed layer expands the features into the network inputs (:meth:`FeatureMap.inputs`): each quaternion and
its rotation matrix R(x), each revolute angle with its cosine and sine.  Both depend only on the joints the muscle
spans (``muscle.joints`` in robot.toml); the Jacobian columns of the other joints are exactly zero.

Jacobian (Eq. 4.56-4.58).  ``L = dl/dfeatures . dfeatures/dv``: a revolute angle maps 1:1; for a
spherical joint ``dx/dt = 1/2 U(x)^T omega'`` (Eq. A.43 applied to ``x = Qref~ o Q``, omega' the
moving-frame angular velocity, Pinocchio's tangent), the product ``L_alpha(alpha) A(alpha)`` of Eq. 4.58
written in the relative chart.  The hemisphere sign cancels: ``U(-x)^T = -U(x)^T``.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from msk.core.errors import InputError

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


def _rotation_quadratic_forms() -> tuple[Array, Array]:
    """R(x)_k = c_k + x^T Q_k x for a unit quaternion x = (w, x, y, z) (Eq. A.23, row-major k)."""
    c = np.zeros(9)
    Q = np.zeros((9, 4, 4))

    def sym(k: int, a: int, b: int, v: float) -> None:
        Q[k, a, b] += v / 2.0
        Q[k, b, a] += v / 2.0

    W, X, Y, Z = 0, 1, 2, 3
    c[0] = c[4] = c[8] = 1.0
    Q[0, Y, Y] = Q[0, Z, Z] = -2.0
    sym(1, X, Y, 2.0), sym(1, W, Z, -2.0)
    sym(2, X, Z, 2.0), sym(2, W, Y, 2.0)
    sym(3, X, Y, 2.0), sym(3, W, Z, 2.0)
    Q[4, X, X] = Q[4, Z, Z] = -2.0
    sym(5, Y, Z, 2.0), sym(5, W, X, -2.0)
    sym(6, X, Z, 2.0), sym(6, W, Y, -2.0)
    sym(7, Y, Z, 2.0), sym(7, W, X, 2.0)
    Q[8, X, X] = Q[8, Y, Y] = -2.0
    return c, Q


_R_CONST, _R_QUAD = _rotation_quadratic_forms()


def _levi_civita(i: int, j: int, k: int) -> int:
    return int((i - j) * (j - k) * (k - i) / 2)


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
        # network inputs: per spherical joint (w, x, y, z) and the 9 entries of R(x); per revolute joint
        # (q, cos q, sin q); per prismatic joint q.  idx_e[j] = first input of joint j.
        self.idx_e: dict[str, int] = {}
        k = 0
        for j in self.joints:
            self.idx_e[j.name] = k
            k += self.n_inputs_of(j)
        self.n_inputs = k
        self._rev = [j for j in self.joints if j.kind == "revolute"]

    @staticmethod
    def n_inputs_of(j: JointLayout) -> int:
        return 13 if j.is_spherical else (3 if j.kind == "revolute" else 1)

    def input_columns(self, name: str) -> NDArray[np.int64]:
        j = self.joint(name)
        return np.arange(self.idx_e[name], self.idx_e[name] + self.n_inputs_of(j))

    def inputs(self, F: Array, derivative: bool = False) -> tuple[Array, list[Array] | None]:
        """Network inputs (N, n_inputs) from features F, and per joint d inputs / d features.

        A spherical joint's inputs are its quaternion and the rotation matrix R(x) (Eq. A.23; positions of
        points on the child body are linear in R, so muscle paths are simple functions of it); a revolute
        joint's its angle, cos and sin.  The derivative list holds one (N, n_in_j, n_f_j) block per joint.
        """
        N = F.shape[0]
        E = np.empty((N, self.n_inputs))
        blocks: list[Array] = []
        for j in self.joints:
            e0, f0 = self.idx_e[j.name], j.idx_f
            if j.is_spherical:
                x = F[:, f0:f0 + 4]
                E[:, e0:e0 + 4] = x
                E[:, e0 + 4:e0 + 13] = _R_CONST + np.einsum("ni,kij,nj->nk", x, _R_QUAD, x)
                if derivative:
                    d = np.empty((N, 13, 4))
                    d[:, :4] = np.eye(4)
                    d[:, 4:] = 2.0 * np.einsum("kij,nj->nki", _R_QUAD, x)
                    blocks.append(d)
            elif j.kind == "revolute":
                q = F[:, f0]
                c, sn = np.cos(q), np.sin(q)
                E[:, e0] = q
                E[:, e0 + 1] = c
                E[:, e0 + 2] = sn
                if derivative:
                    blocks.append(np.stack([np.ones(N), -sn, c], axis=1)[:, :, None])
            else:
                E[:, e0] = F[:, f0]
                if derivative:
                    blocks.append(np.ones((N, 1, 1)))
        return E, (blocks if derivative else None)

    def input_grad_to_features(self, gE: Array, blocks: list[Array]) -> Array:
        """Chain rule: d out / d inputs (N, k, n_inputs) -> d out / d features (N, k, n_features)."""
        N, k = gE.shape[0], gE.shape[1]
        gF = np.zeros((N, k, self.n_features))
        for j, d in zip(self.joints, blocks, strict=True):
            e0 = self.idx_e[j.name]
            n_in = d.shape[1]
            gF[:, :, j.idx_f:j.idx_f + j.n_f] = np.matmul(gE[:, :, e0:e0 + n_in], d)
        return gF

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

    ``weights[0]`` (n_inputs, G, H1) acts on the network inputs (:meth:`FeatureMap.inputs`; input
    normalisation folded in; rows of inputs a network does not use are zero), ``weights[i]``
    (G, H_i, H_{i+1}), the last (G, H_last, o) maps to the ``o`` outputs of each network (output scaling
    folded in); ``biases`` match.  ``rows`` (G, o): the muscle each output adds to (several networks may add
    to one muscle: an ensemble, its 1/E folded into the last layer).  ``activation`` in :data:`ACTIVATIONS`.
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

    def aggregation(self, m: int) -> Array:
        """(G*o, m) matrix summing the outputs into the muscles they belong to."""
        agg = np.zeros((self.rows.size, m))
        agg[np.arange(self.rows.size), self.rows.reshape(-1)] = 1.0
        return agg

    def evaluate(self, F: Array, jacobian: bool) -> tuple[Array, Array | None]:
        """Outputs (G, N, o) and, if asked, d outputs / d inputs (G, o, N, n_inputs). ``F`` (N, n_inputs)."""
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
        self._inv_scale = 1.0 / self.poly_scale
        self._span_f = np.ascontiguousarray(self.span.astype(float))
        self._aggs = [st.aggregation(self.m) for st in self.mlps]
        self._warned = False
        self._prepare_single()

    # ---- public API ----------------------------------------------------------------------------------
    def lengths(self, alpha: ArrayLike) -> Array:
        """Muscle lengths l(alpha) [m], shape (m,), each up to its constant offset l0 (Eq. 4.44)."""
        return self._single(alpha, False)[0]

    def jacobian(self, alpha: ArrayLike) -> Array:
        """Muscle Jacobian L(alpha) = L_alpha A(alpha) (Eq. 4.58), shape (m, nv) [m/rad]: ldot = L v.

        The fast single-pose path of the control loop; it warns once (:class:`OutOfDomainWarning`) when
        ``alpha`` lies outside the padded bounding box of the samples.
        """
        return self._single(alpha, True, lengths=False)[1]

    def lengths_and_jacobian(self, alpha: ArrayLike) -> tuple[Array, Array]:
        """``(lengths(alpha), jacobian(alpha))`` from one evaluation."""
        return self._single(alpha, True)

    def lengths_batch(self, alphas: ArrayLike, check_domain: bool = True) -> Array:
        """Lengths at many configurations: (N, nq) -> (N, m) [m].  ``check_domain=False`` evaluates
        without the out-of-domain warning (for plots that show the extrapolation on purpose)."""
        return self._evaluate(self._alphas(alphas), jacobian=False, check=check_domain)[0]

    def jacobian_batch(self, alphas: ArrayLike, check_domain: bool = True) -> Array:
        """Jacobians at many configurations: (N, nq) -> (N, m, nv)."""
        return self._evaluate(self._alphas(alphas), jacobian=True, check=check_domain)[1]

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

    # ---- the single-pose path (few numpy calls; the control loop's) ---------------------------------
    def _prepare_single(self) -> None:
        """Precompute the fused structures of :meth:`_single` (same maths as :meth:`_evaluate`).

        :meth:`_single` differentiates in forward mode, directly in velocity space: every work array has
        ``1 + nv`` rows, the value and its derivatives along the ``nv`` velocity directions, so one pass
        gives the lengths and the Jacobian (with few inputs and many networks this needs fewer and larger
        numpy calls than back-propagating every network output).

        * Inputs.  The network inputs are kept in an internal order, the chart variables first (then the
          other inputs, then a constant 1 for the biases and a 0).  Their velocity derivatives are linear
          in the inputs themselves: for a spherical joint d(w,x,y,z)/dv = 1/2 U(x)^T and dR/dv_k = R S(e_k)
          (the moving-frame derivative of R(x)), whose entries are +-1/2 the quaternion's or +-R's entries;
          for a revolute joint d(q, cos q, sin q)/dq = (1, -sin q, cos q).  So the ``nv`` derivative rows
          are one constant matrix times the input row.
        * Polynomials.  The tensor Legendre basis is re-expanded at load time into monomials of the
          normalised chart variables z (the downward closure of the exponent table), and the chart
          derivatives are linear in the same monomials: one matrix product of the monomial vector gives
          every muscle's polynomial and its gradient (the normalisation ``1 / scale`` folded in).  The
          monomials come from a table of powers and one gather and product.
        * Networks.  Per stack: the first layer (input order permuted, bias folded in as a row) is one
          matrix product of all ``1 + nv`` rows for all G networks; hidden layers one batched product
          over the networks on views of preallocated buffers (no allocation per call); the activation and
          its chain rule a few in-place ufuncs on the value row and the derivative rows.
        * Output.  The output layers, the sum of the ensemble members into their muscles and the
          polynomial chart gradients times d chart / d v are one product ``L = right^T left^T`` with
          ``left`` = [last hidden layers | d chart / d v] and ``right`` = [block output weights (G H_last,
          m); polynomial gradients]; output biases and offsets are folded into the polynomials' constant.

        The buffers are per model: one model must not be evaluated from several threads at once.
        """
        nc, n_in, nv, m = self.n_chart, self.fmap.n_inputs, self.nv, self.m
        K = 1 + nv
        # -- internal input order: chart variables, other inputs, 1, 0 (perm: internal -> original index;
        #    original index n_in is the constant 1, n_in + 1 the constant 0)
        chart_in: list[int] = []
        other_in: list[int] = []
        for j in self.joints:
            e0 = self.fmap.idx_e[j.name]
            if j.is_spherical:
                chart_in += [e0 + 1, e0 + 2, e0 + 3]
                other_in += [e0] + list(range(e0 + 4, e0 + 13))
            elif j.kind == "revolute":
                chart_in.append(e0)
                other_in += [e0 + 1, e0 + 2]
            else:
                chart_in.append(e0)
        perm = np.array(chart_in + other_in + [n_in, n_in + 1], dtype=np.int64)
        pos = np.empty_like(perm)
        pos[perm] = np.arange(perm.size)
        self._s_sph_ref = [self.fmap.G[j.idx_q:j.idx_q + 4, j.idx_f:j.idx_f + 4].copy()
                           for j in self.joints if j.is_spherical]
        # velocity derivatives of the inputs (original order): d input_i / d v_k = Msgn[i, k] * E[Midx[i, k]]
        one, zero = n_in, n_in + 1
        Midx = np.full((n_in, nv), zero, dtype=np.int64)
        Msgn = np.zeros((n_in, nv))
        for j in self.joints:
            e0, v0 = self.fmap.idx_e[j.name], j.idx_v
            if j.is_spherical:
                W, X, Y, Z = e0, e0 + 1, e0 + 2, e0 + 3
                ut = [[(X, -1), (Y, -1), (Z, -1)], [(W, 1), (Z, -1), (Y, 1)],
                      [(Z, 1), (W, 1), (X, -1)], [(Y, -1), (X, 1), (W, 1)]]       # U(x)^T
                for r, row in enumerate(ut):
                    for c, (src, sg) in enumerate(row):
                        Midx[e0 + r, v0 + c], Msgn[e0 + r, v0 + c] = src, 0.5 * sg
                R = [[e0 + 4 + 3 * a + b for b in range(3)] for a in range(3)]      # R[a][b] input index
                for k in range(3):                                                  # d R / d v_k = R S(e_k)
                    for a in range(3):
                        for b in range(3):
                            # (R S(e_k))[a, b] = sum_c R[a, c] S(e_k)[c, b];  S(e_k)[c, b] = eps_{c k b}
                            for c in range(3):
                                eps = _levi_civita(c, k, b)
                                if eps != 0:
                                    Midx[R[a][b], v0 + k], Msgn[R[a][b], v0 + k] = R[a][c], float(eps)
            elif j.kind == "revolute":
                Midx[e0, v0], Msgn[e0, v0] = one, 1.0
                Midx[e0 + 1, v0], Msgn[e0 + 1, v0] = e0 + 2, -1.0
                Midx[e0 + 2, v0], Msgn[e0 + 2, v0] = e0 + 1, 1.0
            else:
                Midx[e0, v0], Msgn[e0, v0] = one, 1.0
        # the same as one matrix (nv (n_in+2), n_in+2) acting on the internal input row
        ne = n_in + 2
        Ptan = np.zeros((nv, ne, ne))
        for p in range(n_in):
            i = perm[p]
            for k in range(nv):
                if Msgn[i, k] != 0.0:
                    Ptan[k, p, pos[Midx[i, k]]] += Msgn[i, k]
        self._s_Ptan = Ptan.reshape(nv * ne, ne)
        # work rows: [inputs; d inputs / d v_k], the constants 1 and 0 at the end of the value row
        self._s_Eaug = np.zeros((K, ne))
        self._s_Eaug[0, n_in] = 1.0
        self._s_Etan = self._s_Eaug[1:].reshape(-1)                                 # a view
        self._s_McT = self._s_Eaug[1:, :nc]                                         # d chart / d v, (nv, nc)
        # -- polynomials in monomials of z = (chart - centre) / scale
        monos, Cm, Cgrad = monomial_form(self.poly_exponents, self.poly_coef, self._inv_scale)
        midx = {e: i for i, e in enumerate(monos)}
        nmono = len(monos)
        Cst = np.concatenate([Cgrad, np.zeros((1, m, nmono))])       # rows: d/dchart_0 .. , then the value
        dmax = max(max(e) for e in monos)
        self._s_powbuf = np.ones((nc, dmax + 1))                                # z_j^0 .. z_j^dmax
        self._s_pidx = np.array([[j * (dmax + 1) + e[j] for e in monos] for j in range(nc)],
                                dtype=np.int64).reshape(nc, nmono)
        self._s_center = self.poly_center.tolist()
        self._s_iscale = self._inv_scale.tolist()
        # -- the domain box, in the normalised chart variables z (one comparison per variable)
        lo = np.full(nc, -np.inf)
        hi = np.full(nc, np.inf)
        if self.domains:
            lo[:], hi[:] = np.inf, -np.inf
            for g in self.domains:
                lo[g.vars] = np.minimum(lo[g.vars], g.lower)
                hi[g.vars] = np.maximum(hi[g.vars], g.lower + g.shape * g.cell)
            lo = np.where(np.isfinite(lo), lo, -np.inf)
            hi = np.where(np.isfinite(hi), hi, np.inf)
        zc, zs = self.poly_center, self._inv_scale
        za, zb = (lo - zc) * zs, (hi - zc) * zs
        self._z_lo, self._z_hi = np.minimum(za, zb).tolist(), np.maximum(za, zb).tolist()
        # -- the output product L = right^T left[1:]^T: ``left`` (1 + nv, W) = [last layers of the stacks |
        #    d chart / d v], ``right`` (W + 1, m) = [block output weights; polynomial chart gradients;
        #    polynomial values (offsets and output biases folded in)]
        const = self.offset.copy()
        for st, agg in zip(self.mlps, self._aggs, strict=True):
            const += st._bout.reshape(-1) @ agg
        Cm[:, midx[(0,) * nc]] += const
        Cst[nc] = Cm
        self._s_Cst = Cst.reshape((nc + 1) * m, nmono)
        self._s_Cm = np.ascontiguousarray(Cm)
        offs = [0]
        for st in self.mlps:
            offs.append(offs[-1] + st._G * st.hidden_sizes[-1])
        gh = offs[-1]
        left = np.zeros((K, gh + nc))
        right = np.zeros((gh + nc + 1, m))
        self._s_left_chart = left[1:, gh:]
        self._s_leftT, self._s_rightT = left[1:].T, right[:gh + nc].T
        self._s_left0, self._s_right0 = left[0, :gh], right[:gh]
        self._s_PG = right[gh:].reshape(-1)                                       # a view
        self._s_P0 = right[gh + nc]
        # -- the networks
        self._s_nets = []
        for s, (st, off) in enumerate(zip(self.mlps, offs[:-1], strict=True)):
            G = st._G
            sizes = st.hidden_sizes
            tanh = st.activation == "tanh"
            W0 = np.zeros((ne, G * sizes[0]))
            W0[pos[np.arange(n_in)]] = st._W0
            W0[pos[one]] = st._b0
            # layer outputs: the last one a block of ``left``, the others own buffers.  The activation of
            # the last stack, if tanh, also runs over the chart columns of ``left``: their value row is 0
            # (tanh(0) = 0, derivative 1), so they pass unchanged and the rows stay contiguous
            end = gh + nc if (tanh and s == len(self.mlps) - 1) else off + G * sizes[-1]
            outs = [np.zeros((K, G * hs)) for hs in sizes[:-1]] + [left[:, off:off + G * sizes[-1]]]
            acts = [outs[i] for i in range(len(sizes) - 1)] + [left[:, off:end]]

            def act_views(buf: Array, xo: Array) -> tuple[Array, Array, Array, Array, Array]:
                """Activation views: value row, derivative rows, a derivative buffer; the layer output
                (value row only, all rows)."""
                return buf[0], buf[1:], np.empty(buf.shape[1]), xo[:1], xo
            layers = []
            for i, (Wh, bh) in enumerate(st._hidden):
                xi, xo = outs[i], outs[i + 1]
                gi, go = sizes[i], sizes[i + 1]
                vK = (xi.reshape(K, G, gi).transpose(1, 0, 2), xo.reshape(K, G, go).transpose(1, 0, 2))
                v1 = (xi[:1].reshape(1, G, gi).transpose(1, 0, 2), xo[:1].reshape(1, G, go).transpose(1, 0, 2))
                bias = np.zeros(acts[i + 1].shape[1])
                bias[:G * go] = bh.reshape(-1)
                layers.append((Wh, bias, v1, vK) + act_views(acts[i + 1], xo))
            self._s_nets.append((tanh, st, W0, act_views(acts[0], outs[0]), layers))
            right[off:off + G * sizes[-1]] = self._block_output(st, m)
        sph = iter(self._s_sph_ref)
        joints = [(0, j.idx_q, tuple(next(sph).ravel().tolist())) if j.is_spherical
                  else (1 if j.kind == "revolute" else 2, j.idx_q, ()) for j in self.joints]
        self._s_plan = (joints, self._s_center, self._s_iscale, self._z_lo, self._z_hi, self._s_Eaug, n_in,
                        self._s_Ptan, self._s_Etan, self._s_powbuf, self._s_pidx, self._s_nets, self._s_Cm,
                        self._s_P0, self._s_Cst, self._s_PG, self._s_left_chart, self._s_McT, self._s_rightT,
                        self._s_leftT, self._s_left0, self._s_right0)

    @staticmethod
    def _block_output(st: MLPStack, m: int) -> Array:
        """(G H_last, m): the output layer and the sum of the networks' outputs into their muscles."""
        hl = st.hidden_sizes[-1]
        Wblk = np.zeros((st._G * hl, m))
        for g in range(st._G):
            for o in range(st.n_outputs):
                Wblk[g * hl:(g + 1) * hl, st.rows[g, o]] += st._Wout[g, :, o]
        return Wblk

    def _single(self, alpha: ArrayLike, jacobian: bool, lengths: bool = True) -> tuple[Array, Array]:
        a = np.asarray(alpha, dtype=float)
        if a.shape != (self.nq,):
            raise InputError(f"configuration alpha must have nq = {self.nq} entries for {self.robot_name}, "
                             f"got shape {a.shape}")
        (joints, center, iscale, z_lo, z_hi, Eaug, n_in, Ptan, Etan, pw, pidx, nets, Cm, P0, Cst, PG,
         left_chart, McT, rightT, leftT, left0, right0) = self._s_plan
        # inputs, internal order: chart variables, then the other inputs
        al = a.tolist()
        chart: list[float] = []
        other: list[float] = []
        for kind, iq, g in joints:
            if kind == 0:                                                       # spherical: x = Qref~ o Q
                qx, qy, qz, qw = al[iq:iq + 4]
                g00, g01, g02, g03, g10, g11, g12, g13, g20, g21, g22, g23, g30, g31, g32, g33 = g
                w = qx * g00 + qy * g10 + qz * g20 + qw * g30
                x1 = qx * g01 + qy * g11 + qz * g21 + qw * g31
                y1 = qx * g02 + qy * g12 + qz * g22 + qw * g32
                z1 = qx * g03 + qy * g13 + qz * g23 + qw * g33
                n = math.sqrt(w * w + x1 * x1 + y1 * y1 + z1 * z1)
                if w < 0.0:
                    n = -n
                w, x1, y1, z1 = w / n, x1 / n, y1 / n, z1 / n
                chart += (x1, y1, z1)
                other += (w,
                          1 - 2 * (y1 * y1 + z1 * z1), 2 * (x1 * y1 - w * z1), 2 * (x1 * z1 + w * y1),
                          2 * (x1 * y1 + w * z1), 1 - 2 * (x1 * x1 + z1 * z1), 2 * (y1 * z1 - w * x1),
                          2 * (x1 * z1 - w * y1), 2 * (y1 * z1 + w * x1), 1 - 2 * (x1 * x1 + y1 * y1))
            else:
                q = al[iq]
                chart.append(q)
                if kind == 1:                                                   # revolute
                    other += (math.cos(q), math.sin(q))
        zl = [(v - c) * sc for v, c, sc in zip(chart, center, iscale, strict=True)]
        if not self._warned and self.domains:
            for z, lo, hi in zip(zl, z_lo, z_hi, strict=True):
                if z < lo or z > hi:
                    self._check_domain(np.array([chart]), force=True)
                    break
        Eaug[0, :n_in] = chart + other
        if jacobian:
            np.dot(Ptan, Eaug[0], out=Etan)                                     # d inputs / d v
        # monomials of z: a table of powers (cumulative products), one gather and one product
        pw[:, 1:] = np.array(zl)[:, None]
        np.multiply.accumulate(pw, axis=1, out=pw)
        mono = np.multiply.reduce(pw.ravel()[pidx], axis=0)
        # networks, forward mode: rows = value, d/dv_1 .. d/dv_nv
        for tanh, st, W0, (h, T, d, o1, oK), layers in nets:
            if jacobian:
                np.matmul(Eaug, W0, out=oK)
            else:
                np.matmul(Eaug[:1], W0, out=o1)
            self._activate(tanh, st, h, T, d, jacobian)
            for W, b, v1, vK, h, T, d, _, _ in layers:
                xin, xout = vK if jacobian else v1
                np.matmul(xin, W, out=xout)
                np.add(h, b, out=h)
                self._activate(tanh, st, h, T, d, jacobian)
        if not jacobian:
            np.dot(Cm, mono, out=P0)
            return np.dot(left0, right0) + P0, np.empty(0)
        np.dot(Cst, mono, out=PG)                                               # polynomial rows
        np.copyto(left_chart, McT)                                              # d chart / d v
        L = np.dot(rightT, leftT)                                               # (m, nv)
        if not lengths:
            return np.empty(0), L
        return np.dot(left0, right0) + P0, L

    @staticmethod
    def _activate(tanh: bool, st: MLPStack, h: Array, T: Array, d: Array, jacobian: bool) -> None:
        """In place: h <- act(h) and, with ``jacobian``, the tangents T <- T * act'(pre-activation)
        (tanh' = 1 - tanh^2, from the activated h)."""
        if tanh:
            np.tanh(h, out=h)
            if jacobian:
                np.square(h, out=d)
                np.subtract(1.0, d, out=d)
                np.multiply(T, d, out=T)
        else:
            MuscleModel._s_act(st, h, T, jacobian)

    @staticmethod
    def _s_act(st: MLPStack, h: Array, T: Array, jacobian: bool) -> None:
        """A non-tanh activation in place on the value row h, its chain rule on the derivative rows T."""
        hv, dv = st._act(h)
        if jacobian:
            T *= dv
        h[...] = hv

    def _check_domain(self, C: Array, force: bool = False) -> None:
        for d in self.domains:
            far = np.ones(len(C), bool) if force else ~d.contains(C, near=True)
            if far.any():
                self._warned = True
                warnings.warn(OutOfDomainWarning(
                    f"muscle model of {self.robot_name} evaluated far outside the sampled workspace of "
                    f"{d.name} (chart coordinates {np.round(C[int(np.argmax(far))], 3).tolist()}); the fitted "
                    "lengths and Jacobian extrapolate there. Record samples that cover this region. "
                    "(warned once per model)"), stacklevel=4)
                return

    def _evaluate(self, A: Array, jacobian: bool, check: bool = True) -> tuple[Array, Array | None]:
        N = A.shape[0]
        F = self._features(A)
        C = F[:, self._chart_from_f]
        if check and not self._warned and self.domains:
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
        if self.mlps:
            E, blocks = self.fmap.inputs(F, derivative=jacobian)
            gE = None
            for stack, agg in zip(self.mlps, self._aggs, strict=True):
                out, g = stack.evaluate(E, jacobian)                          # (G, N, o), (G, o, N, n_in)
                lengths += out.transpose(1, 0, 2).reshape(N, -1) @ agg
                if jacobian:
                    go = g.reshape(-1, N, E.shape[1])                          # (G*o, N, n_in)
                    contrib = np.tensordot(agg, go, axes=(0, 0)).transpose(1, 0, 2)   # (N, m, n_in)
                    gE = contrib if gE is None else gE + contrib
            if jacobian:
                gradF += self.fmap.input_grad_to_features(gE, blocks)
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

