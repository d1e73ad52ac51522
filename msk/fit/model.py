"""The fitted muscle model, evaluated with numpy only: lengths l(alpha) and the muscle Jacobian L(alpha).

``MuscleModel`` is what ``msk fit-jacobian`` writes and ``load_muscle_model(DIR)`` returns
(docs/contracts.md, "Fitted muscle model").  It never imports torch: the MLP weights were exported to
numpy arrays and the Jacobian is the exact derivative of the fitted functions (analytic differentiation of the MLPs --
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

The pieces, one per module: the Legendre basis and its monomials :mod:`msk.fit.basis`, the inputs
:mod:`msk.fit.features` (:class:`~msk.fit.features.FeatureMap`), the networks :mod:`msk.fit.mlp_stack`,
the sampled domain :mod:`msk.fit.domain`; this module combines them and holds the two evaluators (the
batch path :meth:`MuscleModel._evaluate` and the single-pose path :meth:`MuscleModel._single`).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from msk.core.errors import InputError
from msk.fit import compiled
from msk.fit.basis import legendre_to_monomial, monomial_form
from msk.fit.domain import DomainGrid
from msk.fit.features import FeatureMap, JointLayout, levi_civita
from msk.fit.mlp_stack import MLPStack

Array = NDArray[np.float64]

#: the Jacobian argument of the kernel (and the second result of ``_single``) when none is asked for
_NO_JACOBIAN = np.empty((0, 0))
_F64 = np.dtype(np.float64)     # the native float64 dtype (a singleton: an identity test)
_evaluate = compiled.evaluate

#: Rows per block of the batch evaluator (:meth:`MuscleModel._batches`).  Measured on 60 000 Anthrob poses
#: (docs/fit-jacobian.md): one block of all rows spent most of its time faulting in fresh pages for its
#: work arrays (19 networks x 32 neurons x 8 bytes per row).
BATCH_ROWS = 512


class OutOfDomainWarning(UserWarning):
    """A muscle model was evaluated far outside the region its samples covered (extrapolation)."""


class _Activation(NamedTuple):
    """Views of one layer's work rows for the in-place activation of :meth:`MuscleModel._single`."""

    h: Array        # the value row (pre-activation in, activation out)
    T: Array        # the derivative rows d/dv_1 .. d/dv_nv
    d: Array        # a buffer for act'(value row)
    out1: Array     # the layer output, value row only (as a matrix product's ``out``)
    outK: Array     # the layer output, all rows


class _Layer(NamedTuple):
    """A hidden layer of a stack in the single-pose path: weights (G, H_i, H_i+1), bias, batched views."""

    W: Array
    bias: Array
    v1: tuple[Array, Array]      # (input, output) value row, (G, 1, H) views
    vK: tuple[Array, Array]      # (input, output) all rows, (G, K, H) views
    act: _Activation


class _Net(NamedTuple):
    """One MLP stack in the single-pose path: the first layer (internal input order, bias as a row)."""

    tanh: bool
    stack: MLPStack
    W0: Array
    act: _Activation
    layers: list[_Layer]


@dataclass(slots=True)
class _SinglePosePlan:
    """Everything :meth:`MuscleModel._single` reads, built once by :meth:`MuscleModel._prepare_single`.

    The arrays are preallocated work buffers and views into them (no allocation per call); their
    meaning is described in :meth:`MuscleModel._prepare_single`.  Reading them as slot attributes instead
    of unpacking a tuple costs nothing measurable: ``jacobian(alpha)`` of robots/anthrob/model took a
    minimum of 30.5 us per call with either (old and new evaluator interleaved in one process, 500 x 100
    session poses, on the 2-core development machine).
    """

    joints: list[tuple[int, int, tuple[float, ...]]]   # (kind: 0 spherical 1 revolute 2 prismatic, idx_q, Qref~ G)
    center: list[float]          # polynomial chart centre
    iscale: list[float]          # 1 / polynomial chart scale
    z_lo: list[float]            # the domain box in z (warning test)
    z_hi: list[float]
    Eaug: Array                  # (1 + nv, n_in + 2) inputs and their velocity derivatives, internal order
    n_in: int
    Ptan: Array                  # (nv (n_in + 2), n_in + 2) d inputs / d v as a matrix on the input row
    Etan: Array                  # view of Eaug[1:] flattened
    powbuf: Array                # (n_chart, dmax + 1) powers of z
    pidx: NDArray[np.int64]      # (n_chart, n_mono) gather indices of the monomials
    nets: list[_Net]
    Cm: Array                    # (m, n_mono) polynomial values (offsets, output biases folded in)
    P0: Array                    # (m,) polynomial values (a view of the output product's right matrix)
    Cst: Array                   # ((n_chart + 1) m, n_mono) polynomial chart gradients and values
    PG: Array                    # view receiving Cst @ monomials
    left_chart: Array            # the d chart / d v block of ``left``
    McT: Array                   # d chart / d v (a view of Eaug)
    rightT: Array                # right[:W]^T (m, W)
    leftT: Array                 # left[1:]^T (W, nv)
    left0: Array                 # value row of the last hidden layers
    right0: Array                # block output weights


@dataclass
class MuscleModel:
    """Fitted muscle lengths and muscle Jacobian of a robot (docs/contracts.md; Eq. 4.44, 4.56-4.58, 4.61-4.62).

    Build it with :func:`msk.fit.fitting.fit_muscle_model` or load it with :func:`load_muscle_model`.
    ``lengths(alpha)`` (m,) [m] up to each muscle's constant offset, ``jacobian(alpha)`` (m, nv) [m/rad]
    with ``ldot = L v``, rows in robot.toml order; ``in_domain(alpha)``.  numpy only.
    """

    #: ``lengths_and_jacobian`` returns new arrays at every call (a caller may keep them, e.g. read-only)
    returns_new_arrays = True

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
        """``(lengths(alpha), jacobian(alpha))`` from one evaluation (new arrays at every call)."""
        a = alpha if type(alpha) is np.ndarray and alpha.dtype is _F64 else np.asarray(alpha, dtype=float)
        if a.shape != self._shape_q:
            self._bad_alpha(a)
        l = np.empty(self.m)
        L = np.empty(self._shape_L)
        if _evaluate(a, self._ints, self._flts, l, L, True) and not self._warned and self.domains:
            self._check_domain(self.chart(a), force=True)
        return l, L

    def lengths_batch(self, alphas: ArrayLike, check_domain: bool = True) -> Array:
        """Lengths at many configurations: (N, nq) -> (N, m) [m].  ``check_domain=False`` evaluates
        without the out-of-domain warning (for plots that show the extrapolation on purpose)."""
        return self._batches(self._alphas(alphas), jacobian=False, check=check_domain)[0]

    def jacobian_batch(self, alphas: ArrayLike, check_domain: bool = True) -> Array:
        """Jacobians at many configurations: (N, nq) -> (N, m, nv)."""
        L = self._batches(self._alphas(alphas), jacobian=True, check=check_domain)[1]
        assert L is not None
        return L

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
        s_sph_ref = [self.fmap.G[j.idx_q:j.idx_q + 4, j.idx_f:j.idx_f + 4].copy()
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
                                eps = levi_civita(c, k, b)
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
        s_Ptan = Ptan.reshape(nv * ne, ne)
        # work rows: [inputs; d inputs / d v_k], the constants 1 and 0 at the end of the value row
        s_Eaug = np.zeros((K, ne))
        s_Eaug[0, n_in] = 1.0
        s_Etan = s_Eaug[1:].reshape(-1)                                 # a view
        s_McT = s_Eaug[1:, :nc]                                         # d chart / d v, (nv, nc)
        # -- polynomials in monomials of z = (chart - centre) / scale
        monos, Cm, Cgrad = monomial_form(self.poly_exponents, self.poly_coef, self._inv_scale)
        midx = {e: i for i, e in enumerate(monos)}
        nmono = len(monos)
        Cst = np.concatenate([Cgrad, np.zeros((1, m, nmono))])       # rows: d/dchart_0 .. , then the value
        dmax = max(max(e) for e in monos)
        s_powbuf = np.ones((nc, dmax + 1))                                # z_j^0 .. z_j^dmax
        s_pidx = np.array([[j * (dmax + 1) + e[j] for e in monos] for j in range(nc)],
                                dtype=np.int64).reshape(nc, nmono)
        s_center = self.poly_center.tolist()
        s_iscale = self._inv_scale.tolist()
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
        z_lo, z_hi = np.minimum(za, zb).tolist(), np.maximum(za, zb).tolist()
        # -- the output product L = right^T left[1:]^T: ``left`` (1 + nv, W) = [last layers of the stacks |
        #    d chart / d v], ``right`` (W + 1, m) = [block output weights; polynomial chart gradients;
        #    polynomial values (offsets and output biases folded in)]
        const = self.offset.copy()
        for st, agg in zip(self.mlps, self._aggs, strict=True):
            const += st._bout.reshape(-1) @ agg
        Cm[:, midx[(0,) * nc]] += const
        Cst[nc] = Cm
        s_Cst = Cst.reshape((nc + 1) * m, nmono)
        s_Cm = np.ascontiguousarray(Cm)
        offs = [0]
        for st in self.mlps:
            offs.append(offs[-1] + st._G * st.hidden_sizes[-1])
        gh = offs[-1]
        left = np.zeros((K, gh + nc))
        right = np.zeros((gh + nc + 1, m))
        s_left_chart = left[1:, gh:]
        s_leftT, s_rightT = left[1:].T, right[:gh + nc].T
        s_left0, s_right0 = left[0, :gh], right[:gh]
        s_PG = right[gh:].reshape(-1)                                       # a view
        s_P0 = right[gh + nc]
        # -- the networks
        s_nets = []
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

            def act_views(buf: Array, xo: Array) -> _Activation:
                return _Activation(buf[0], buf[1:], np.empty(buf.shape[1]), xo[:1], xo)
            layers = []
            for i, (Wh, bh) in enumerate(st._hidden):
                xi, xo = outs[i], outs[i + 1]
                gi, go = sizes[i], sizes[i + 1]
                vK = (xi.reshape(K, G, gi).transpose(1, 0, 2), xo.reshape(K, G, go).transpose(1, 0, 2))
                v1 = (xi[:1].reshape(1, G, gi).transpose(1, 0, 2), xo[:1].reshape(1, G, go).transpose(1, 0, 2))
                bias = np.zeros(acts[i + 1].shape[1])
                bias[:G * go] = bh.reshape(-1)
                layers.append(_Layer(Wh, bias, v1, vK, act_views(acts[i + 1], xo)))
            s_nets.append(_Net(tanh, st, W0, act_views(acts[0], outs[0]), layers))
            right[off:off + G * sizes[-1]] = self._block_output(st, m)
        sph = iter(s_sph_ref)
        joints = [(0, j.idx_q, tuple(next(sph).ravel().tolist())) if j.is_spherical
                  else (1 if j.kind == "revolute" else 2, j.idx_q, ()) for j in self.joints]
        stacks = [(st.activation, net.W0, [(w, b.reshape(st._G, -1)) for w, b in st._hidden], st._Wout, st.rows)
                  for st, net in zip(self.mlps, s_nets, strict=True)]
        self._packed = compiled.pack(joints, s_Ptan, s_center, s_iscale, z_lo, z_hi, s_pidx, dmax,
                                     Cst.reshape(nc + 1, m, nmono), stacks, n_in, nv)
        # what :meth:`_single` reads: the kernel's tables and the shapes (attributes, not lookups per call)
        self._ints, self._flts = self._packed.ints, self._packed.flts
        self._shape_q, self._shape_L = (self.nq,), (m, nv)
        self._plan = _SinglePosePlan(
            joints=joints, center=s_center, iscale=s_iscale, z_lo=z_lo, z_hi=z_hi, Eaug=s_Eaug, n_in=n_in,
            Ptan=s_Ptan, Etan=s_Etan, powbuf=s_powbuf, pidx=s_pidx, nets=s_nets, Cm=s_Cm, P0=s_P0, Cst=s_Cst,
            PG=s_PG, left_chart=s_left_chart, McT=s_McT, rightT=s_rightT, leftT=s_leftT, left0=s_left0,
            right0=s_right0)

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
        """Lengths and Jacobian at one pose: one call of the compiled kernel :func:`msk.fit.compiled.evaluate`
        (``lengths`` is ignored: both come from the one pass; without ``jacobian`` the second result is an
        empty array).  The results are new arrays at every call, never the kernel's buffers: callers keep
        them (the adaptation monitor caches them per pose)."""
        a = alpha if type(alpha) is np.ndarray and alpha.dtype is _F64 else np.asarray(alpha, dtype=float)
        if a.shape != self._shape_q:
            self._bad_alpha(a)
        l = np.empty(self.m)
        L = np.empty(self._shape_L) if jacobian else _NO_JACOBIAN
        if _evaluate(a, self._ints, self._flts, l, L, jacobian) and not self._warned and self.domains:
            self._check_domain(self.chart(a), force=True)
        return l, L

    def _bad_alpha(self, a: Array) -> None:
        raise InputError(f"configuration alpha must have nq = {self.nq} entries for {self.robot_name}, "
                         f"got shape {a.shape}")

    def _single_numpy(self, alpha: ArrayLike, jacobian: bool, lengths: bool = True) -> tuple[Array, Array]:
        """The same as :meth:`_single` with numpy calls (forward mode over the velocity directions): the
        reference the compiled kernel is tested and benchmarked against."""
        a = np.asarray(alpha, dtype=float)
        if a.shape != (self.nq,):
            raise InputError(f"configuration alpha must have nq = {self.nq} entries for {self.robot_name}, "
                             f"got shape {a.shape}")
        p = self._plan
        joints, center, iscale, z_lo, z_hi = p.joints, p.center, p.iscale, p.z_lo, p.z_hi
        Eaug, n_in, Ptan, Etan, pw, pidx, nets = p.Eaug, p.n_in, p.Ptan, p.Etan, p.powbuf, p.pidx, p.nets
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
            for W, b, v1, vK, (h, T, d, _, _) in layers:
                xin, xout = vK if jacobian else v1
                np.matmul(xin, W, out=xout)
                np.add(h, b, out=h)
                self._activate(tanh, st, h, T, d, jacobian)
        if not jacobian:
            np.dot(p.Cm, mono, out=p.P0)
            return np.dot(p.left0, p.right0) + p.P0, np.empty(0)
        np.dot(p.Cst, mono, out=p.PG)                                               # polynomial rows
        np.copyto(p.left_chart, p.McT)                                              # d chart / d v
        L = np.dot(p.rightT, p.leftT)                                               # (m, nv)
        if not lengths:
            return np.empty(0), L
        return np.dot(p.left0, p.right0) + p.P0, L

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

    def _batches(self, A: Array, jacobian: bool, check: bool = True) -> tuple[Array, Array | None]:
        """:meth:`_evaluate` in blocks of :data:`BATCH_ROWS` rows: the work arrays stay small (reused memory
        instead of fresh pages for every array; the rows are independent, so the result is the same)."""
        N = A.shape[0]
        if N <= BATCH_ROWS:
            return self._evaluate(A, jacobian, check)
        lengths = np.empty((N, self.m))
        L = np.empty((N, self.m, self.nv)) if jacobian else None
        for k in range(0, N, BATCH_ROWS):
            lk, Lk = self._evaluate(A[k:k + BATCH_ROWS], jacobian, check)
            lengths[k:k + BATCH_ROWS] = lk
            if L is not None:
                L[k:k + BATCH_ROWS] = Lk
        return lengths, L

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

