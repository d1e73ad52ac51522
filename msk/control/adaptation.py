"""Online re-fitting of the muscle model (``msk run --adapt-model``) and the length monitor that flags tendon
slip.

Every high-level period gives a fresh sample of every muscle's length: from the force sensor and the spindle
angle, inverting the elastic element of Eq. 4.30, ``l = g^-1(f) - R_S theta + l0`` (the formula the fit uses,
:func:`msk.fit.dataset.measured_lengths`; ``l0`` is the fitted model's own offset, so the measured length and
the model's ``l(q)`` are directly comparable).  The joint sensors give the pose ``q`` the sample belongs to.

The adaptation is a wrapper around the model's ``l(q)``, ``L(q)``: an additive correction per muscle, linear
in its parameters,

    delta_i(q) = phi(q)^T w_i,      l_adapted = l_model + delta,      L_adapted = L_model + d delta / d v,

``phi`` the monomials of total degree <= ``degree`` of the normalised chart ``z = (c(q) - centre) / scale``
(:class:`ChartBasis`; the fitted model's own chart, so that the correction folds exactly into the model's
polynomial when it is saved), restricted to the joints the muscle spans.  The Jacobian of ``phi`` is exact
(``dz/dv``: 1/2 (w I + [x]_x) / scale for a spherical joint, Eq. A.43, 1 / scale for a revolute one), so
``L_adapted`` is the exact derivative of ``l_adapted``.

The weights are learned by exponentially weighted, regularised least squares in information form
(:class:`ForgettingLeastSquares`): recursive least squares with forgetting whose prior (a ridge towards the
fitted model, ``rho I``) is not forgotten, so that directions the trajectory does not excite stay at the
fitted model instead of winding up.  A trust region bounds the correction (the shape by ``max_shape`` over the
sampled box ``|z| <= 1``, the constant by ``max_offset``).  A sample updates a muscle only when the pose is in
the model's domain, the tendon is taut (``f_min <= f <= f_max``), the muscle is not in fault, and the sample is
consistent (its residual within ``gate`` of the prediction: residual gating).

Slip (:class:`LengthMonitor`): a tendon that slips on its spindle makes its measured length jump by the slip at
once (Eq. 4.30: the spindle angle stays, the force drops).  The monitor compares, per muscle, the median
innovation of the newest samples with that of a window before them; a step larger than ``slip_threshold``
that holds over the whole recent window is a ``slip`` event.  The monitor runs with or without adaptation;
with it the offset is re-learned at once (the accumulated data shifted by the jump: action ``relearned``),
without it the event is only reported (action ``flagged``: the frozen model and the controllers do not use
the length offset, the force loop re-tensions the tendon).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from msk.control.length_watch import residuals, slip_windows
from msk.model.robot import Robot

Array = NDArray[np.float64]


def measured_lengths(robot: Robot, theta: ArrayLike, force: ArrayLike) -> Array:
    """Muscle lengths up to l0 [m] (m,) or (N, m) from the spindle angles theta [rad] and forces f [N]:
    ``l = g^-1(f) - R_S theta`` (Eq. 4.30 solved for l; the spring of robot.toml, Eq. 4.29), the formula of
    the fit (:func:`msk.fit.dataset.measured_lengths`, spring ``model``)."""
    th, f = np.asarray(theta, dtype=float), np.asarray(force, dtype=float)
    out = np.empty(np.broadcast_shapes(th.shape, f.shape))
    for i, mu in enumerate(robot.muscles):
        out[..., i] = mu.spring.expansion(f[..., i]) - mu.spindle_radius * th[..., i]
    return out


class _LengthSensor:
    """:func:`measured_lengths` for the control loop, one period at a time, compiled
    (:func:`msk.control.length_watch.residuals`)."""

    def __init__(self, robot: Robot) -> None:
        self.rs = np.array([mu.spindle_radius for mu in robot.muscles])
        self.k0 = np.array([mu.spring.stiffness for mu in robot.muscles])
        b = np.array([mu.spring.hardening for mu in robot.muscles])
        self.lin = b == 0.0
        self.b = np.where(self.lin, 1.0, b)
        self.zero = np.zeros(len(robot.muscles))

    def measure(self, theta: Array, force: Array, l_model: Array, f_min: Array, f_max: Array, r_out: Array,
                ok_out: NDArray[np.bool_]) -> None:
        """``r_out`` = l - l_model [m] with l = g^-1(f) - R_S theta (Eq. 4.30), ``ok_out`` = f_min <= f <= f_max."""
        residuals(np.ascontiguousarray(theta, dtype=float), np.ascontiguousarray(force, dtype=float),
                  np.ascontiguousarray(l_model, dtype=float), self.rs, self.k0, self.lin, self.b, f_min, f_max,
                  r_out, ok_out)

    def __call__(self, theta: Array, force: Array) -> Array:
        """l = g^-1(f) - R_S theta [m] (Eq. 4.30), f clipped at 0 (a slack tendon has no expansion)."""
        out = np.empty(len(self.rs))
        self.measure(theta, force, self.zero, self.zero, self.zero, out, np.empty(len(self.rs), dtype=np.bool_))
        return out


@dataclass(frozen=True)
class ChartJoint:
    """A joint in the chart: ``kind`` (spherical, revolute, prismatic), its offsets in alpha, v and the chart,
    and for a spherical joint the reference orientation Qref (thesis order w, x, y, z)."""

    name: str
    kind: str
    idx_q: int
    idx_v: int
    idx_c: int
    ref: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)


class ChartBasis:
    """phi(q): the monomials of total degree <= ``degree`` of the normalised chart z = (c(q) - centre) / scale,
    and their exact derivative along the velocity d phi / d v (p, nv).

    The chart c (Section 5.2, as in the fitted model): per spherical joint the vector part of
    ``x = hemisphere(Qref~ o Q)``, per revolute or prismatic joint its angle [rad] or position [m].  Its
    derivative (Eq. A.43): ``dx/dt = 1/2 U(x)^T omega'``, the vector part ``1/2 (w I + [x]_x) omega'``.
    ``exponents`` (p, n_chart); ``mask(vars)`` the monomials that only use the chart variables ``vars``.
    """

    def __init__(self, joints: Sequence[ChartJoint], nv: int, center: ArrayLike, scale: ArrayLike,
                 degree: int = 2) -> None:
        self.joints = list(joints)
        self.nv = int(nv)
        self.nc = sum(3 if j.kind == "spherical" else 1 for j in self.joints)
        self.center = np.asarray(center, dtype=float).reshape(self.nc)
        self.scale = np.asarray(scale, dtype=float).reshape(self.nc)
        self.iscale = 1.0 / self.scale
        self.degree = int(degree)
        ex = [e for d in range(self.degree + 1) for e in _exponents(self.nc, d)]
        self.exponents = np.array(ex, dtype=np.int64).reshape(len(ex), self.nc)
        self.p = len(ex)
        d1 = self.degree + 1
        self._gather = (np.arange(self.nc)[None, :] * d1 + self.exponents).astype(np.int64)   # (p, nc)
        self._pw = np.ones((self.nc, d1))
        self._dpw = np.zeros((self.nc, d1))
        self._k = np.arange(d1, dtype=float)
        self._dcdv = np.zeros((self.nc, self.nv))
        for j in self.joints:
            if j.kind != "spherical":
                self._dcdv[j.idx_c, j.idx_v] = 1.0
        self._others = [np.array([k for k in range(self.nc) if k != c], dtype=np.int64) for c in range(self.nc)]
        self.last_chart = np.zeros(self.nc)

    @classmethod
    def for_skeleton(cls, skeleton: Any, degree: int = 2, ref_quats: ArrayLike | None = None,
                     center: ArrayLike | None = None, scale: ArrayLike | None = None) -> ChartBasis:
        """The chart of a skeleton's joints in skeleton order (the fitted model's layout); ``ref_quats``
        (n_spherical, 4) thesis order (default identity), ``center`` 0 and ``scale`` 1 by default."""
        joints, c = [], 0
        refs = None if ref_quats is None else np.asarray(ref_quats, dtype=float).reshape(-1, 4)
        s = 0
        for j in skeleton.joints:
            if j.is_spherical:
                ref = (1.0, 0.0, 0.0, 0.0) if refs is None else tuple(float(x) for x in refs[s])
                joints.append(ChartJoint(j.name, "spherical", j.idx_q, j.idx_v, c, ref))  # type: ignore[arg-type]
                c, s = c + 3, s + 1
            else:
                joints.append(ChartJoint(j.name, j.kind, j.idx_q, j.idx_v, c))
                c += 1
        return cls(joints, skeleton.nv, np.zeros(c) if center is None else center,
                   np.ones(c) if scale is None else scale, degree)

    def joint_vars(self, names: Sequence[str]) -> list[int]:
        """The chart variables of the named joints."""
        out: list[int] = []
        for j in self.joints:
            if j.name in names:
                out += list(range(j.idx_c, j.idx_c + (3 if j.kind == "spherical" else 1)))
        return out

    def mask(self, vars: Sequence[int]) -> NDArray[np.bool_]:
        """(p,) the monomials that use no chart variable outside ``vars`` (the constant is always in)."""
        other = np.ones(self.nc, dtype=bool)
        other[list(vars)] = False
        return ~np.any(self.exponents[:, other] > 0, axis=1)

    def chart(self, alpha: ArrayLike) -> tuple[Array, Array]:
        """(c (n_chart,), dc/dv (n_chart, nv)) at the configuration alpha (Pinocchio order x, y, z, w)."""
        a = np.asarray(alpha, dtype=float)
        c = np.empty(self.nc)
        dc = self._dcdv
        for j in self.joints:
            if j.kind == "spherical":
                qx, qy, qz, qw = a[j.idx_q:j.idx_q + 4].tolist()
                rw, rx, ry, rz = j.ref
                # x = Qref~ o Q (Hamilton product, Eq. A.20, with Qref~ = (rw, -rx, -ry, -rz))
                w = rw * qw + rx * qx + ry * qy + rz * qz
                x = rw * qx - qw * rx - ry * qz + rz * qy
                y = rw * qy - qw * ry - rz * qx + rx * qz
                z = rw * qz - qw * rz - rx * qy + ry * qx
                n = math.sqrt(w * w + x * x + y * y + z * z)
                if w < 0.0:
                    n = -n
                w, x, y, z = w / n, x / n, y / n, z / n
                i, v = j.idx_c, j.idx_v
                c[i:i + 3] = (x, y, z)
                hw = 0.5 * w
                dc[i:i + 3, v:v + 3] = ((hw, -0.5 * z, 0.5 * y), (0.5 * z, hw, -0.5 * x), (-0.5 * y, 0.5 * x, hw))
            else:
                c[j.idx_c] = a[j.idx_q]
        return c, dc

    def features(self, alpha: ArrayLike, jacobian: bool = True) -> tuple[Array, Array | None]:
        """(phi (p,), d phi / d v (p, nv) or None): the monomials of z and their exact velocity derivative."""
        c, dc = self.chart(alpha)
        self.last_chart = c
        z = (c - self.center) * self.iscale
        pw = self._pw
        pw[:, 1:] = z[:, None]
        np.multiply.accumulate(pw, axis=1, out=pw)
        G = pw.ravel()[self._gather]                                        # (p, nc): z_j^e_j
        phi = G.prod(axis=1)
        if not jacobian:
            return phi, None
        dpw = self._dpw
        dpw[:, 1:] = pw[:, :-1] * self._k[1:]                               # d z^k / dz = k z^(k-1)
        dG = dpw.ravel()[self._gather]
        dz = np.empty((self.p, self.nc))
        for j in range(self.nc):
            dz[:, j] = dG[:, j] * G[:, self._others[j]].prod(axis=1)
        return phi, (dz * self.iscale) @ dc


def _exponents(n: int, d: int) -> list[tuple[int, ...]]:
    """Exponent tuples of the monomials of total degree exactly d in n variables (graded order)."""
    out = []
    for combo in itertools.combinations_with_replacement(range(n), d):
        e = [0] * n
        for k in combo:
            e[k] += 1
        out.append(tuple(e))
    return sorted(set(out), reverse=True)


def domain_poses(basis: ChartBasis, n: int, rng: np.random.Generator,
                 in_domain: Callable[[Array], bool] | None = None, nq: int | None = None) -> Array:
    """``n`` configurations (n, nq) drawn uniformly in the chart box ``|z| <= 1`` (centre +- scale) and, with
    ``in_domain``, inside the model's domain (rejection; at most 200 n draws)."""
    nq = nq if nq is not None else max(j.idx_q + (4 if j.kind == "spherical" else 1) for j in basis.joints)
    out: list[Array] = []
    for _ in range(200 * n):
        if len(out) >= n:
            break
        c = basis.center + basis.scale * rng.uniform(-1.0, 1.0, basis.nc)
        a = np.zeros(nq)
        good = True
        for j in basis.joints:
            if j.kind == "spherical":
                v = c[j.idx_c:j.idx_c + 3]
                s2 = float(v @ v)
                if s2 >= 1.0:
                    good = False
                    break
                x = np.array([math.sqrt(1.0 - s2), *v])
                rw, rx, ry, rz = j.ref
                w, x1, y1, z1 = x
                q = (rw * w - rx * x1 - ry * y1 - rz * z1, rw * x1 + w * rx + ry * z1 - rz * y1,
                     rw * y1 + w * ry + rz * x1 - rx * z1, rw * z1 + w * rz + rx * y1 - ry * x1)   # Qref o x
                a[j.idx_q:j.idx_q + 4] = (q[1], q[2], q[3], q[0])
            else:
                a[j.idx_q] = c[j.idx_c]
        if good and (in_domain is None or bool(in_domain(a))):
            out.append(a)
    return np.array(out).reshape(len(out), nq)


def anchor_subspace(robot: Robot, basis: ChartBasis, poses: Array, step: float = 0.002) -> Array:
    """The correction subspace of moved anchors, (m, 7, p): per muscle the constant and the sensitivities
    ``s_k(q) = d l / d p_k`` of its length to the six coordinates ``p_k`` of its origin and insertion points
    (body frames), each as a polynomial in the basis ``phi`` (least squares over ``poses``).

    The sensitivities are secants of the exact path model of robot.toml (:class:`msk.model.path.MusclePaths`,
    with wrapping), ``(l(q; p + step e_k) - l(q; p)) / step`` [m/m].  A correction ``delta_i = c_i + sum_k
    s_k(q) dp_k`` is then what moving muscle i's anchors by ``dp`` does to first order: learned from the
    lengths along a trajectory, it fixes the Jacobian in the directions the trajectory does not excite too.
    """
    import dataclasses

    from msk.model.path import MusclePaths
    from msk.model.robot import Anchor

    m = len(robot.muscles)
    ref = MusclePaths(robot)
    L0 = np.array([ref.lengths(a) for a in poses])                       # (N, m)
    S = np.zeros((6, len(poses), m))
    for k in range(6):
        mus = []
        for mu in robot.muscles:
            o, ins = np.array(mu.origin.point, dtype=float), np.array(mu.insertion.point, dtype=float)
            (o if k < 3 else ins)[k % 3] += step
            mus.append(dataclasses.replace(mu, origin=Anchor(mu.origin.body, tuple(o.tolist())),
                                           insertion=Anchor(mu.insertion.body, tuple(ins.tolist()))))
        moved = MusclePaths(dataclasses.replace(robot, muscles=tuple(mus)))
        S[k] = (np.array([moved.lengths(a) for a in poses]) - L0) / step
    Phi = np.array([basis.features(a, jacobian=False)[0] for a in poses])  # (N, p)
    B = np.zeros((m, 7, basis.p))
    B[:, 0, 0] = 1.0
    for i, mu in enumerate(robot.muscles):
        cols = np.flatnonzero(basis.mask(basis.joint_vars(mu.joints)))
        coef, *_ = np.linalg.lstsq(Phi[:, cols], S[:, :, i].T, rcond=None)   # (n_cols, 6)
        B[i][1:, cols] = coef.T
    return B


class ForgettingLeastSquares:
    """Per-muscle recursive least squares with forgetting, in information form, with a ridge prior that is
    not forgotten.

    After the samples (phi_j, r_j), j = 1..k, the weights of muscle i minimise

        sum_j lam^(k-j) (r_j - phi_j^T w)^2 + (w - 0)^T diag(rho) (w - 0)

    i.e. ``w = (A + diag(rho))^-1 b`` with ``A_k = lam A_(k-1) + phi phi^T``, ``b_k = lam b_(k-1) + phi r``
    (the normal equations of weighted least squares, updated by one rank-one term per sample).  A muscle's
    masked-out features stay 0.  ``solve()`` recomputes the weights (a batched p x p solve).
    """

    def __init__(self, masks: NDArray[np.bool_], lam: float, rho: ArrayLike) -> None:
        self.masks = np.asarray(masks, dtype=bool)
        self.m, self.p = self.masks.shape
        self.lam = float(lam)
        self.mf = self.masks.astype(float)
        self.A = np.zeros((self.m, self.p, self.p))
        self.b = np.zeros((self.m, self.p))
        self.R = np.zeros((self.m, self.p, self.p))
        idx = np.arange(self.p)
        self.R[:, idx, idx] = np.broadcast_to(np.asarray(rho, dtype=float), (self.p,))
        # masked-out features: a unit diagonal keeps the system regular, b = 0 keeps them at 0
        self.R[:, idx, idx] += (~self.masks).astype(float)
        self.W = np.zeros((self.m, self.p))
        self.n = np.zeros(self.m, dtype=np.int64)

    def update(self, phi: Array, r: Array, use: NDArray[np.bool_]) -> None:
        """One sample per muscle: features ``phi`` (p,) (shared) or (m, p), residuals ``r`` (m,); only the
        muscles in ``use`` learn (the others keep A and b, not even forgotten)."""
        P = np.broadcast_to(phi, (self.m, self.p)) * self.mf
        u = np.asarray(use, dtype=bool)
        lam = np.where(u, self.lam, 1.0)
        Pu = P * u[:, None]
        self.A *= lam[:, None, None]
        self.A += Pu[:, :, None] * Pu[:, None, :]
        self.b *= lam[:, None]
        self.b += Pu * np.where(u, r, 0.0)[:, None]
        self.n += u

    def update_batch(self, Phi: Array, R: Array, U: NDArray[np.bool_]) -> None:
        """The samples of several periods at once, oldest first: features (N, m, p), residuals (N, m), use
        (N, m); the same result as N calls of :meth:`update` (sample j of muscle i weighs lam to the number
        of muscle i's samples used after it)."""
        U = np.asarray(U, dtype=bool)
        if not U.any():
            return
        Uf = U.astype(float)
        after = np.cumsum(Uf[::-1], axis=0)[::-1] - Uf                      # used samples after j
        wgt = np.where(U, self.lam ** after, 0.0)                            # (N, m)
        P = Phi * self.mf[None]
        self.A *= (self.lam ** Uf.sum(axis=0))[:, None, None]
        self.b *= (self.lam ** Uf.sum(axis=0))[:, None]
        self.A += np.einsum("nm,nmp,nmq->mpq", wgt, P, P)
        self.b += np.einsum("nm,nmp,nm->mp", wgt, P, np.where(U, R, 0.0))
        self.n += U.sum(axis=0)

    def solve(self) -> Array:
        """w = (A + diag(rho))^-1 b for every muscle, (m, p)."""
        self.W = np.linalg.solve(self.A + self.R, self.b[:, :, None])[:, :, 0] * self.mf
        return self.W

    def solve_within(self, bound: float, steps: int = 8, factor: float = 10.0) -> Array:
        """:meth:`solve` in a trust region (Levenberg-Marquardt style): a muscle whose weights 1.. leave
        ``[-bound, bound]`` is solved again with its ridge on them ``factor`` times larger, up to ``steps``
        times, then clipped.  A larger ridge keeps the fit consistent where clipping one coordinate of
        correlated weights would not."""
        W = self.solve().copy()
        out = np.flatnonzero(np.any(np.abs(W[:, 1:]) > bound, axis=1))
        scale = 1.0
        for _ in range(steps):
            if out.size == 0:
                break
            scale *= factor
            R = self.R[out].copy()
            idx = np.arange(1, self.p)
            R[:, idx, idx] *= scale
            W[out] = np.linalg.solve(self.A[out] + R, self.b[out][:, :, None])[:, :, 0] * self.mf[out]
            out = out[np.any(np.abs(W[out, 1:]) > bound, axis=1)]
        W[:, 1:] = np.clip(W[:, 1:], -bound, bound)
        self.W = W
        return W

    def shift(self, i: int, delta: float, const: int = 0) -> None:
        """Every past sample of muscle ``i`` had a residual ``delta`` larger (an offset that jumped): b gains
        ``delta`` times the constant feature's column of A."""
        self.b[i] += delta * self.A[i, :, const]


@dataclass
class AdaptationSettings:
    """The knobs of :class:`LengthMonitor` (units: m, s)."""

    degree: int = 2                 # total degree of the correction polynomial
    memory: float = 60.0            # forgetting time constant [s]: lam = 1 - host_period / memory
    rho: float = 1e-3               # ridge towards the fitted model (shape terms; A sums ~ memory / period samples)
    rho_offset: float = 1e-3        # ridge on the constant term
    solve_every: int = 10           # periods between two solves of the weights
    max_shape: float = 0.060        # trust region: sum |W_shape| <= max_shape [m] (|delta - w0| on |z| <= 1)
    max_offset: float = 0.050       # trust region: |w0| <= max_offset [m]
    max_anchor: float = 0.008       # trust region of the anchor subspace: each coordinate within +-max_anchor [m]
    gate: float = 0.004             # residual gate: |innovation| <= max(gate, gate_sigmas * sigma) [m]
    gate_sigmas: float = 6.0
    warmup: int = 20                # first samples of a muscle: no gate (its offset is unknown); at least
    #                                 solve_every, the gate is updated with the weights
    taut: float = 0.5               # a sample counts when f >= taut * f_min (the tendon is taut) and f <= f_max
    slip_threshold: float = 0.004   # a step of the innovation larger than this is a slip [m]
    slip_recent: int = 8            # samples in the recent window (40 ms at 5 ms)
    slip_gap: int = 4               # samples between the two windows
    slip_before: int = 24           # samples in the window before
    refractory: float = 0.5         # no second slip of the same muscle within this time [s]
    slip_every: int = 4             # periods between two scans of the windows
    regate: int = 200               # a muscle refused this many valid samples in a row: the gate reopens
    significant: float = 3.0        # the shape is learned only while the frozen model's residual spread exceeds
    significant_min: float = 0.25e-3  # max(significant_min, significant x the fit's RMSE) [m]; else the offset
    torque: bool = True             # the anchor subspace also learns from the momentum balance (torque_balance)
    torque_time_constant: float = 0.05  # its low pass [s]
    length_sigma: float = 1e-4      # the weights of the two kinds of sample: 1 / sigma^2 (length [m],
    torque_sigma: float = 0.02      # torque [Nm])
    torque_gate: float = 0.1        # a torque sample counts when its innovation is within max(this, 6 sigma) [Nm]
    rho_friction: float = 1e-6      # ridge on the joint friction's coefficients (length-sample units)
    torque_min: int = 200           # torque samples before they take part in the solve


@dataclass
class _RepStats:
    n: Array
    sr: Array       # sum of frozen residuals
    srr: Array      # sum of squared frozen residuals
    see: Array      # sum of squared a-priori innovations of the adapted model


@dataclass
class SlipDetection:
    """A slip the monitor saw: the muscle index, the host time [s], the jump of the length residual [m]."""

    muscle: int
    t: float
    jump: float


class LengthMonitor:
    """The measured lengths against the model: learns the correction (:class:`ForgettingLeastSquares`) and
    flags slips (see the module docstring).

    ``base`` is the model (``lengths``/``jacobian``, optionally ``lengths_and_jacobian``); ``subspace``
    (m, q, p) the correction's parametrisation per muscle, ``delta_i = w_i^T B_i phi`` (default: every
    monomial of the muscle's joints, q = p; :func:`anchor_subspace`: its moved anchors); ``domain(chart)``
    the model's domain guard on the chart; ``delays`` (per muscle, in periods) pair each pose with the length
    sample taken that many periods later (the joint readings are older than the spindle and force readings:
    the fit's pose delays).  With ``applied`` the controller uses the correction (:class:`AdaptedKinematics`).
    """

    def __init__(self, robot: Robot, base: Any, basis: ChartBasis, host_period: float,
                 settings: AdaptationSettings | None = None, delays: Sequence[int] | None = None,
                 domain: Callable[[Array], bool] | None = None, applied: bool = False,
                 subspace: Array | None = None, model_rmse: ArrayLike | None = None,
                 torque: Any = None) -> None:
        self.robot = robot
        self.applied = bool(applied)
        self.base = base
        self.basis = basis
        self.s = settings or AdaptationSettings()
        self.dt = float(host_period)
        self.m = len(robot.muscles)
        self.names = robot.muscle_names
        self.sensor = _LengthSensor(robot)
        masks = np.array([basis.mask(basis.joint_vars(mu.joints)) for mu in robot.muscles])
        if subspace is None:
            subspace = np.zeros((self.m, basis.p, basis.p))
            for i in range(self.m):
                subspace[i][np.diag_indices(basis.p)] = masks[i]
            self.kind = "polynomial"
        else:
            self.kind = "anchors"
        self.B = np.asarray(subspace, dtype=float)
        self.q = self.B.shape[1]
        self._B2 = np.ascontiguousarray(self.B.reshape(self.m * self.q, basis.p))
        lam = 1.0 - self.dt / self.s.memory
        rho = np.full(self.q, self.s.rho)
        rho[0] = self.s.rho_offset
        self.ls = ForgettingLeastSquares(np.any(self.B != 0.0, axis=2), lam, rho)
        self.W = np.zeros((self.m, basis.p))          # the correction in the monomials: W_i = B_i^T w_i
        self.w = np.zeros((self.m, self.q))
        self.f_min = self.s.taut * np.array([mu.force_min for mu in robot.muscles])
        self.f_max = np.array([mu.force_max for mu in robot.muscles])
        self.delays = np.zeros(self.m, dtype=np.int64) if delays is None else np.asarray(delays, dtype=np.int64)
        self.domain = domain
        D = int(self.delays.max(initial=0)) + 1
        self._lbuf = np.full((D, self.m), np.nan)       # measured lengths of the last D periods
        self._vbuf = np.zeros((D, self.m), dtype=bool)  # taut then
        self._rows = np.arange(self.m)
        self._k = 0
        self.sigma = np.full(self.m, self.s.gate / self.s.gate_sigmas)
        N = self.s.solve_every
        self._Pb = np.zeros((N, self.m, self.q))
        self._Rb = np.zeros((N, self.m))
        self._Ub = np.zeros((N, self.m), dtype=bool)
        self._Ob = np.zeros((N, self.m), dtype=bool)
        self._Eb = np.zeros((N, self.m))
        self._repb = np.zeros(N, dtype=np.int64)
        self._nb = 0
        self._gate = np.full(self.m, np.inf)            # open until a muscle has its warm-up samples
        self._refused = np.zeros(self.m, dtype=np.int64)
        rm = np.zeros(self.m) if model_rmse is None else np.nan_to_num(np.asarray(model_rmse, dtype=float))
        self.shape_on = np.maximum(self.s.significant_min, self.s.significant * rm)
        self.shaped = np.zeros(self.m, dtype=bool)    # the shape is significant (hysteresis: off below 0.7x)
        self._r1 = np.zeros(self.m)                   # forgetting mean and mean square of the used residuals
        self._r2 = np.zeros(self.m)
        self._rw = np.zeros(self.m)
        self.spread = np.zeros(self.m)
        self.reopened = np.zeros(self.m, dtype=np.int64)
        W = self.s.slip_recent + self.s.slip_gap + self.s.slip_before
        self._ebuf = np.zeros((self.m, W))              # innovations of the valid samples, newest last
        self._en = np.zeros(self.m, dtype=np.int64)
        self._hit = np.zeros(self.m, dtype=np.bool_)
        self._jump = np.zeros(self.m)
        self._r = np.zeros(self.m)
        self._ok = np.zeros(self.m, dtype=np.bool_)
        self._last_slip = np.full(self.m, -np.inf)
        self._dk = 0
        self.stats: dict[int, _RepStats] = {}
        self.detections: list[SlipDetection] = []
        self.gated = np.zeros(self.m, dtype=np.int64)
        self.outside = 0
        self._cache_key: list[float] | None = None
        self._cache: tuple[Array, Array] | None = None
        self._phi: tuple[Array, Array] | None = None
        # the momentum balance (msk.control.torque_balance.TorqueBalance, anchor subspace only): its samples
        # y = X x, x = (w (m q), friction (2 nv)), in information form with the same forgetting
        self.torque = torque if self.kind == "anchors" else None
        if self.torque is not None:
            nv, nx = self.torque.nv, self.torque.nx
            self._At = np.zeros((nx, nx))
            self._bt = np.zeros(nx)
            self._xt = np.zeros(nx)
            self._Yb = np.zeros((N, nv))
            self._Xb = np.zeros((N, nv, nx))
            self._Tb = np.zeros(N, dtype=bool)
            self.t_used = 0
            self.t_refused = 0
            self.t_reopened = 0
            self._t_run = 0                   # torque samples refused in a row
            self.t_sigma = self.s.torque_gate / 6.0
            self._t_rms = np.zeros(3)         # forgetting sums: weight, frozen y^2, adapted innovation^2

        self._warm()

    # ---- the correction (used by AdaptedKinematics) ----------------------------------------------------
    def base_lengths_and_jacobian(self, alpha: Array) -> tuple[Array, Array]:
        """The model's (l, L) at alpha, evaluated once per pose (the loop asks twice: monitor, controller)."""
        key = np.asarray(alpha).tolist()    # a few floats: compared as a list, cheaper than np.array_equal
        if self._cache is not None and key == self._cache_key:
            return self._cache
        f = getattr(self.base, "lengths_and_jacobian", None)
        lj = f(alpha) if f is not None else (self.base.lengths(alpha), self.base.jacobian(alpha))
        self._cache_key = key
        # read-only: the monitor and the controller share them (AdaptedKinematics hands them out uncopied);
        # copied first unless the model says they are new arrays of this call
        new = f is not None and getattr(self.base, "returns_new_arrays", False)
        l, L = (np.asarray(lj[0]), np.asarray(lj[1])) if new else (np.array(lj[0]), np.array(lj[1]))
        l.setflags(write=False)
        L.setflags(write=False)
        self._cache = (l, L)
        self._phi = None
        return self._cache

    def features(self, alpha: Array) -> tuple[Array, Array]:
        """(phi, d phi / d v) at alpha (computed once per pose)."""
        self.base_lengths_and_jacobian(alpha)
        if self._phi is None:
            phi, dphi = self.basis.features(alpha, jacobian=True)
            assert dphi is not None
            self._phi = (phi, dphi)
        return self._phi

    def correction(self, alpha: Array) -> tuple[Array, Array]:
        """(delta (m,) [m], d delta / d v (m, nv) [m/rad]) at alpha: ``W phi``, ``W dphi/dv``."""
        phi, dphi = self.features(alpha)
        return self.W @ phi, self.W @ dphi

    # ---- the samples -------------------------------------------------------------------------------------
    def observe(self, t: float, alpha: Array, theta: Array, force: Array, rep: int = 0,
                active: NDArray[np.bool_] | None = None, v: Array | None = None) -> list[SlipDetection]:
        """One period: the pose alpha, the spindle angles and forces as the ECUs report them; ``active``
        the muscles not in fault (default all); ``v`` the joint velocity estimate [rad/s] (the momentum
        balance's samples, when it is on).  Returns the slips detected in this period.

        Per period only the residuals, the gate and the slip windows are computed; the samples are added to
        the least squares, the figures and the residual spread every ``solve_every`` periods (:meth:`_flush`).
        When the monitor only watches (``applied`` False: every run without ``--adapt-model``), nothing is
        learned and only the slip windows see the frozen residual.
        """
        l_base, L_base = self.base_lengths_and_jacobian(alpha)
        D = self._lbuf.shape[0]
        # the frozen model's residual l_meas - l_model and the taut muscles (with pose delays: the lengths
        # themselves, paired with their pose below)
        self.sensor.measure(theta, force, l_base if D == 1 else self.sensor.zero, self.f_min, self.f_max, self._r,
                            self._ok)
        if not self.applied and D == 1:
            return self._watch(t, self._r, self._ok, active)
        phi, dphi = self.features(alpha)
        if D > 1:   # the pose is delays[i] periods old: pair it with the length sample of delays[i] periods ago
            slot = self._k % D
            self._lbuf[slot], self._vbuf[slot] = self._r, self._ok
            self._k += 1
            if self._k < D:
                return []
            src = (slot - self.delays) % D
            r, ok = self._lbuf[src, self._rows] - l_base, self._vbuf[src, self._rows]
        else:
            self._k += 1
            r, ok = self._r, self._ok
        if active is not None:
            ok = ok & active
        e = r - self.W @ phi                                   # the adapted model's a-priori innovation
        found = self._detect(t, r, ok)
        use = ok & (np.abs(e) <= self._gate)
        inside = self.domain is None or self.domain(self.basis.last_chart)
        if not inside:
            self.outside += 1
            use = np.zeros(self.m, dtype=bool)
        for d in found:
            use[d.muscle] = False
        nb = self._nb
        if self.torque is not None:
            tuse = False
            if v is not None:
                # the regressor of the correction's torque: -(B_i dphi/dv)^T f_i per muscle, (nv, m q)
                BD = self.B @ dphi
                Y = (BD * -force[:, None, None]).transpose(2, 0, 1).reshape(self.torque.nv, -1)
                ready = self.torque.observe(alpha, np.asarray(v, dtype=float), force, L_base, Y)
                tuse = ready and inside and not found and (active is None or bool(np.all(active)))
                self._Yb[nb], self._Xb[nb] = self.torque.y, self.torque.X
            self._Tb[nb] = tuse
        np.dot(self._B2, phi, out=self._Pb[nb].reshape(-1))
        self._Rb[nb], self._Eb[nb], self._Ub[nb], self._Ob[nb], self._repb[nb] = r, e, use, ok, rep
        self._nb = nb + 1
        if self._nb == self.s.solve_every:
            self._flush()
            self._solve()
        return found

    def _warm(self) -> None:
        """The compiled kernels loaded (numba's cache, or compiled once) before the first period, on copies of
        the buffers: a first call inside the loop would take a whole period or more."""
        s = self.s
        self.sensor.measure(np.zeros(self.m), np.zeros(self.m), np.zeros(self.m), self.f_min, self.f_max,
                            self._r.copy(), self._ok.copy())
        slip_windows(self._r.copy(), self._ok.copy(), self._ebuf.copy(), self._en.copy(), self._last_slip.copy(),
                     0.0, True, s.slip_before, s.slip_recent, s.slip_threshold, s.refractory, self._hit.copy(),
                     self._jump.copy())

    def _watch(self, t: float, r: Array, ok: NDArray[np.bool_], active: NDArray[np.bool_] | None
               ) -> list[SlipDetection]:
        """The watching monitor's period: the slip windows on the frozen residual ``r`` [m] of the taut,
        active muscles (no pose delays: the host's estimate is paired with the same period's lengths)."""
        if active is not None:
            ok = ok & active
        self._k += 1
        found = self._detect(t, r, ok)
        return found

    def _flush(self) -> None:
        """Add the buffered periods: the least squares, the per-repetition figures, the residual spread of
        the updates and the gate (``max(gate, gate_sigmas * sigma)``, open while a muscle is warming up)."""
        n = self._nb
        if n == 0:
            return
        s = self.s
        U, O, R, E = self._Ub[:n], self._Ob[:n], self._Rb[:n], self._Eb[:n]
        self.gated += (O & ~U).sum(axis=0)
        warm = self.ls.n < s.warmup
        self.ls.update_batch(self._Pb[:n], R, U)
        upd = U & ~warm[None, :]
        cnt = upd.sum(axis=0)
        if cnt.any():
            msq = np.where(upd, E * E, 0.0).sum(axis=0) / np.maximum(cnt, 1)
            keep = 0.999 ** cnt
            self.sigma = np.sqrt(keep * self.sigma ** 2 + (1.0 - keep) * msq)
        Uf = U.astype(float)
        keep = self.ls.lam ** Uf.sum(axis=0)
        self._rw = keep * self._rw + Uf.sum(axis=0)
        self._r1 = keep * self._r1 + (Uf * R).sum(axis=0)
        self._r2 = keep * self._r2 + (Uf * R * R).sum(axis=0)
        nw = np.maximum(self._rw, 1e-12)
        spread = np.sqrt(np.maximum(self._r2 / nw - (self._r1 / nw) ** 2, 0.0))
        self.spread = spread
        self.shaped = np.where(self.shaped, spread > 0.7 * self.shape_on, spread > self.shape_on)
        if self.torque is not None:
            self._flush_torque(n)
        reps = self._repb[:n]
        for rep in np.unique(reps).tolist():
            rows = reps == rep
            st = self.stats.get(rep)
            if st is None:
                st = self.stats[rep] = _RepStats(*(np.zeros(self.m) for _ in range(4)))
            Ok = O[rows]
            rz, ez = np.where(Ok, R[rows], 0.0), np.where(Ok, E[rows], 0.0)
            st.n += Ok.sum(axis=0)
            st.sr += rz.sum(axis=0)
            st.srr += (rz * rz).sum(axis=0)
            st.see += (ez * ez).sum(axis=0)
        # a muscle refused for regate periods in a row: the prediction is wrong, not the samples (a change the
        # slip detector did not see): the gate opens until it learns again
        used = U.any(axis=0)
        refused = (O & ~U).sum(axis=0)
        self._refused = np.where(used, 0, self._refused + refused)
        reopen = self._refused >= s.regate
        self.reopened += reopen
        self._refused[reopen] = 0
        self._gate = np.where((self.ls.n < s.warmup) | reopen, np.inf,
                              np.maximum(s.gate, s.gate_sigmas * self.sigma))
        self._nb = 0

    def _flush_torque(self, n: int) -> None:
        """Add the buffered momentum-balance samples that pass the gate (their innovation within
        ``max(torque_gate, 6 sigma)`` of the current solution, no gate before ``torque_min`` samples)."""
        s = self.s
        T, Y, X = self._Tb[:n], self._Yb[:n], self._Xb[:n]
        if not T.any():
            return
        E = Y - X @ self._xt                                           # (n, nv) a-priori innovations
        big = np.abs(E).max(axis=1)
        # no gate while warming up, nor after regate samples refused in a row: then the prediction is wrong,
        # not the samples (as for the lengths), and sigma restarts from these innovations
        reopen = self._t_run >= s.regate
        gate = np.inf if self.t_used < s.torque_min or reopen else max(s.torque_gate, 6.0 * self.t_sigma)
        use = T & (big <= gate)
        refused = int((T & ~use).sum())
        self.t_refused += refused
        k = int(use.sum())
        self._t_run = self._t_run + refused if k == 0 else 0
        if k == 0:
            return
        e2 = E[use] ** 2
        if reopen:
            self.t_reopened += 1
            self.t_sigma = max(self.t_sigma, math.sqrt(float(e2.mean())))
        lam = self.ls.lam
        after = np.cumsum(use[::-1])[::-1] - use                       # used samples after j
        wgt = np.where(use, lam ** after, 0.0)
        keep = lam ** k
        self._At *= keep
        self._bt *= keep
        sw = np.sqrt(wgt)[:, None, None]
        Xw = (X * sw).reshape(-1, X.shape[2])                          # (n nv, nx), rows weighted by sqrt(wgt)
        self._At += Xw.T @ Xw
        self._bt += Xw.T @ (Y * sw[:, :, 0]).reshape(-1)
        if self.t_used >= s.torque_min:
            kk = 0.999 ** k
            self.t_sigma = math.sqrt(kk * self.t_sigma ** 2 + (1.0 - kk) * float(e2.mean()))
        self._t_rms = keep * self._t_rms + np.array([k, float((Y[use] ** 2).sum()) / self.torque.nv,
                                                     float(e2.sum()) / self.torque.nv])
        self.t_used += k

    def _solve_joint(self, free: NDArray[np.bool_]) -> Array:
        """The anchor weights from the length samples and the momentum balance together: the normal equations
        ``(blockdiag(A_i + R_i) / sl^2 + At / st^2) x = b / sl^2 + bt / st^2`` (sl, st: ``length_sigma``,
        ``torque_sigma``) over x = (w, friction), with the trust region of
        :meth:`ForgettingLeastSquares.solve_within` (a muscle whose anchor coordinates leave ``max_anchor`` is
        solved again with its ridge 10x larger, up to 8 times, then clipped).  ``free`` (m,): the muscles
        whose shape is learned; the others keep theirs at 0.  Returns w (m, q); the whole solution goes to
        ``self._xt``."""
        s, ls = self.s, self.ls
        m, q = self.m, self.q
        nw = m * q
        nx = self._At.shape[0]
        kappa = (s.length_sigma / s.torque_sigma) ** 2
        G0 = kappa * self._At
        g = kappa * self._bt
        g[:nw] += ls.b.ravel()
        fix = ~ls.masks
        fix[~free, 1:] = True
        keep = np.flatnonzero(~np.concatenate([fix.ravel(), np.zeros(nx - nw, dtype=bool)]))
        blk = np.arange(nw).reshape(m, q)
        G0[blk[:, :, None], blk[:, None, :]] += ls.A + ls.R               # the length samples: block diagonal
        dfr = np.arange(nw, nx)
        G0[dfr, dfr] += s.rho_friction
        idx = np.arange(1, q)
        shape_ridge = ls.R[:, idx, idx]                                   # (m, q - 1)
        ridge = np.ones(m)
        x = np.zeros(nx)
        for _ in range(9):
            G = G0
            if (ridge > 1.0).any():                                       # the trust region's larger ridges
                G = G0.copy()
                G[blk[:, 1:], blk[:, 1:]] += (ridge[:, None] - 1.0) * shape_ridge
            x[:] = 0.0
            x[keep] = np.linalg.solve(G[np.ix_(keep, keep)], g[keep])
            w = x[:nw].reshape(m, q).copy()
            out = np.any(np.abs(w[:, 1:]) > s.max_anchor, axis=1)
            if not out.any():
                break
            ridge[out] *= 10.0
        w[:, 1:] = np.clip(w[:, 1:], -s.max_anchor, s.max_anchor)
        x[:nw] = w.ravel()
        self._xt = x
        return w

    def _solve(self) -> None:
        """The weights (:meth:`ForgettingLeastSquares.solve`) in the trust region: the constant within
        ``max_offset``, each anchor coordinate within ``max_anchor``, the shape (sum of |W| over the
        non-constant monomials, its bound on |z| <= 1) within ``max_shape``."""
        flat = ~self.shaped
        if self.torque is not None and self.t_used >= self.s.torque_min:
            w = self._solve_joint(~flat)
        else:
            w = (self.ls.solve_within(self.s.max_anchor) if self.kind == "anchors" else self.ls.solve()).copy()
        # a muscle whose frozen residual is within the fit's own accuracy keeps the model's shape: only its
        # offset (the residual's forgetting mean) is learned
        if flat.any():
            w[flat, 1:] = 0.0
            w[flat, 0] = self._r1[flat] / np.maximum(self._rw[flat], 1e-12)
        w[:, 0] = np.clip(w[:, 0], -self.s.max_offset, self.s.max_offset)
        W = np.einsum("mqp,mq->mp", self.B, w)
        shape = np.abs(W[:, 1:]).sum(axis=1)
        over = shape > self.s.max_shape
        if over.any():
            f = np.where(over, self.s.max_shape / np.maximum(shape, 1e-300), 1.0)
            w[:, 1:] *= f[:, None]
            W = np.einsum("mqp,mq->mp", self.B, w)
        self.w, self.W = w, W

    def _detect(self, t: float, e: Array, ok: NDArray[np.bool_]) -> list[SlipDetection]:
        """Slips in the frozen model's residual ``e`` = l_meas - l_model (independent of the learned weights,
        which may move between two windows; the residual's own variation with the pose is slow)."""
        s = self.s
        # the windows are scanned every slip_every periods (the recent window still holds every new sample)
        self._dk += 1
        scan = self._dk >= s.slip_every
        if scan:
            self._dk = 0
        if not slip_windows(e, ok, self._ebuf, self._en, self._last_slip, float(t), scan, s.slip_before,
                            s.slip_recent, s.slip_threshold, s.refractory, self._hit, self._jump):
            return []
        hit, jump = self._hit, self._jump
        out = []
        for i in np.flatnonzero(hit).tolist():
            out.append(SlipDetection(i, float(t), float(jump[i])))
            self._last_slip[i] = t
            self._en[i] = 0
            self._flush()
            self.ls.shift(i, float(jump[i]))
            d = float(jump[i])
            self._r2[i] += 2.0 * d * self._r1[i] + d * d * self._rw[i]
            self._r1[i] += d * self._rw[i]
        if out:
            self._solve()
            self.detections += out
        return out

    # ---- figures -------------------------------------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        """Per muscle: the residual RMS [mm] of the frozen model (best constant per repetition) and of the
        adapted model (its a-priori prediction) on the first and the last repetition, the updates."""
        reps = sorted(self.stats)
        out: dict[str, Any] = {"kind": self.kind,
                               "settings": {k: getattr(self.s, k) for k in self.s.__dataclass_fields__},
                               "basis": {"degree": self.basis.degree, "monomials": self.basis.p,
                                         "parameters": self.q},
                               "periods_outside_domain": int(self.outside), "muscles": []}
        if not reps:
            return out
        first, last = self.stats[reps[0]], self.stats[reps[-1]]

        def frozen(st: _RepStats) -> Array:
            n = np.maximum(st.n, 1)
            return np.sqrt(np.maximum(st.srr / n - (st.sr / n) ** 2, 0.0)) * 1e3

        def adapted(st: _RepStats) -> Array:
            return np.sqrt(st.see / np.maximum(st.n, 1)) * 1e3

        f0, f1, a0, a1 = frozen(first), frozen(last), adapted(first), adapted(last)
        for i, name in enumerate(self.names):
            mu: dict[str, Any] = {
                "name": name, "updates": int(self.ls.n[i]), "gated": int(self.gated[i]),
                "gate_reopened": int(self.reopened[i]), "shape_learned": bool(self.shaped[i]),
                "residual_spread_mm": float(self.spread[i] * 1e3),
                "rms_frozen_first_mm": float(f0[i]), "rms_frozen_last_mm": float(f1[i]),
                "rms_adapted_first_mm": float(a0[i]), "rms_adapted_last_mm": float(a1[i]),
                "offset_mm": float(self.W[i, 0] * 1e3), "shape_mm": float(np.abs(self.W[i, 1:]).sum() * 1e3)}
            if self.kind == "anchors":
                mu["origin_offset_mm"] = [float(x * 1e3) for x in self.w[i, 1:4]]
                mu["insertion_offset_mm"] = [float(x * 1e3) for x in self.w[i, 4:7]]
            out["muscles"].append(mu)
        out["repetitions"] = {"first": reps[0], "last": reps[-1]}
        if self.torque is not None:
            wt = max(float(self._t_rms[0]), 1e-12)
            nw = self.m * self.q
            fr = self._xt[nw:]
            nv = self.torque.nv
            out["torque"] = {"samples": int(self.t_used), "refused": int(self.t_refused),
                             "gate_reopened": int(self.t_reopened),
                             "rms_frozen_nm": math.sqrt(self._t_rms[1] / wt),
                             "rms_adapted_nm": math.sqrt(self._t_rms[2] / wt),
                             "friction_viscous_nms": [float(x) for x in fr[:nv]],
                             "friction_coulomb_nm": [float(x) for x in fr[nv:]]}
        return out


class AdaptedKinematics:
    """The muscle kinematics the controller uses under ``--adapt-model``: ``l = l_model + delta``,
    ``L = L_model + d delta / d v`` (exactly the derivative), the monitor's current correction.  Everything
    else (``in_domain``, ``muscle_names`` ...) is the model's.  When the monitor only watches (``applied``
    False) it is the model itself, sharing the monitor's one evaluation per pose."""

    def __init__(self, monitor: LengthMonitor) -> None:
        self.monitor = monitor
        self.base = monitor.base

    def lengths_and_jacobian(self, alpha: ArrayLike) -> tuple[Array, Array]:
        a = np.asarray(alpha, dtype=float)
        l, L = self.monitor.base_lengths_and_jacobian(a)
        if not self.monitor.applied:       # the monitor only watches: the model itself, evaluated once (read-only)
            return l, L
        d, dL = self.monitor.correction(a)
        return l + d, L + dL

    def lengths(self, alpha: ArrayLike) -> Array:
        return self.lengths_and_jacobian(alpha)[0]

    def jacobian(self, alpha: ArrayLike) -> Array:
        return self.lengths_and_jacobian(alpha)[1]

    def __getattr__(self, name: str) -> Any:
        return getattr(self.base, name)


__all__ = ["AdaptationSettings", "AdaptedKinematics", "ChartBasis", "ChartJoint", "ForgettingLeastSquares",
           "LengthMonitor", "SlipDetection", "measured_lengths"]
