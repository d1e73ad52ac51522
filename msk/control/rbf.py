"""One-input Gaussian RBF networks for adaptive friction compensation (Section 2.3.3, Eq. 7.10-7.13, 7.31).

Section 7.3.2 neglects the cross coupling of the friction terms, so each joint velocity component and each
muscle gets its own network with a single input: ``n`` (= nv) networks of joint friction tau_F(q_dot)
and ``m`` networks of muscle friction f_F(f).  :class:`RbfBank` holds ``n`` such networks with a shared
layout of centres and widths on the normalised input -1..+1 and evaluates and adapts them all at once
(vectorised numpy, for the 200 Hz host loop).

    bank = RbfBank.from_params(params.joint_friction)     # 15 log-spaced centres per joint axis
    tau_F_hat = bank.evaluate(v)                         # (nv,) [Nm], Eq. 7.11
    bank.update(v, r, dt)                                # Eq. 7.13 with Eq. 7.31, explicit Euler

Signs: the update is ``dTheta/dt = -Gamma Phi e`` for the error signal ``e`` the caller passes (``r`` for
joint friction, Eq. 7.14; ``-L r`` for muscle friction, Eq. 7.15).  Tables B.4/B.6/B.8 give a negative
Gamma for joint friction and a positive one for muscle friction; the sign is the caller's convention and
is used as given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from msk.core.errors import FaultError, InputError

if TYPE_CHECKING:
    from msk.io.control_toml import AdaptiveFrictionParams

Array = NDArray[np.float64]

#: Smallest positive log-spaced centre on the normalised input (Stribeck region near zero velocity).
DEFAULT_SMALLEST_CENTRE = 0.01


def log_spaced_centres(n: int = 15, smallest: float = DEFAULT_SMALLEST_CENTRE) -> Array:
    """``n`` centres on -1..+1, symmetric about 0 and logarithmically denser towards 0 (Section 7.3.2).

    The positive half is ``geomspace(smallest, 1, n // 2)``, mirrored; an odd ``n`` adds a centre at 0.
    For the joint-friction networks, where the Stribeck curve changes fastest around zero velocity.
    """
    if n < 2:
        raise InputError(f"an RBF network needs at least 2 centres, got {n}")
    if not 0.0 < smallest < 1.0:
        raise InputError(f"the smallest log-spaced centre must lie in (0, 1), got {smallest}")
    half = n // 2
    pos = np.geomspace(smallest, 1.0, half) if half > 1 else np.array([1.0])
    mid = np.zeros(1) if n % 2 else np.zeros(0)
    return np.concatenate([-pos[::-1], mid, pos])


def equidistant_centres(n: int = 11) -> Array:
    """``n`` equally spaced centres on -1..+1 (the muscle-friction networks of Section 7.3.2)."""
    if n < 2:
        raise InputError(f"an RBF network needs at least 2 centres, got {n}")
    return np.linspace(-1.0, 1.0, n)


def widths_from_spacing(centres: ArrayLike, overlap: float = 1.0) -> Array:
    """Width sigma_k of each Gaussian of Eq. 7.10: ``overlap`` times the larger gap to its neighbours.

    With ``overlap = 1`` every point between two neighbouring centres activates both of them by at least
    exp(-1/4) ~ 0.78 at the midpoint, so the input range is covered without holes.
    """
    c = np.asarray(centres, dtype=float)
    if c.ndim != 1 or c.size < 2 or np.any(np.diff(c) <= 0):
        raise InputError("RBF centres must be a strictly increasing list of at least 2 values")
    if overlap <= 0:
        raise InputError(f"the RBF width overlap must be positive, got {overlap}")
    gaps = np.diff(c)
    left = np.concatenate([gaps[:1], gaps])
    right = np.concatenate([gaps, gaps[-1:]])
    return overlap * np.maximum(left, right)


def _per_net(x: ArrayLike, n: int, name: str) -> Array:
    a = np.asarray(x, dtype=float)
    if a.ndim == 0:
        return np.full(n, float(a))
    if a.shape != (n,):
        raise InputError(f"{name}: expected a scalar or {n} values, got shape {a.shape}")
    return a.copy()


#: the columns of a bank's per-network parameters (:attr:`RbfBank._par`)
_P_MID, _P_INV_HALF, _P_GAMMA, _P_SIGMA, _P_LOWER, _P_UPPER = range(6)


@njit(cache=True, error_model="numpy")
def _update_kernel(x: Array, e: Array, dt: float, par: Array, lay: Array, theta: Array, y: Array) -> bool:
    """:meth:`RbfBank.update` in one compiled pass (Eq. 7.10-7.13, 7.31): y = Theta Phi(x) before the step,
    then Theta += dt (-Gamma Phi e - sigma Theta [y outside its bounds]).  ``par`` (n, 6): per network the
    input's mid-point and inverse half range, Gamma, sigma, the output bounds; ``lay`` (2, l): the centres and
    the inverse squared widths on the normalised input.  Returns False (Theta untouched) when an input, an error
    or an output is not finite."""
    n, nl = theta.shape
    phi = np.empty((n, nl))
    finite = True
    for j in range(n):
        if math.isnan(x[j]):
            finite = False
        u = (x[j] - par[j, 0]) * par[j, 1]
        u = min(max(u, -1.0), 1.0)
        s = 0.0
        for k in range(nl):
            d = u - lay[0, k]
            p = math.exp(-(d * d) * lay[1, k])
            phi[j, k] = p
            s += theta[j, k] * p
        y[j] = s
        if not (math.isfinite(s) and math.isfinite(e[j])):
            finite = False
    if not finite:
        return False
    for j in range(n):
        ge = -(par[j, 2] * e[j])
        out = y[j] < par[j, 4] or y[j] > par[j, 5]
        for k in range(nl):
            g = ge * phi[j, k]
            if out:
                g -= par[j, 3] * theta[j, k]
            theta[j, k] += dt * g
    return True


@dataclass(frozen=True, eq=False)
class RbfLayout:
    """Centres and widths of the Gaussians on the normalised input -1..+1 (Eq. 7.10), shared by a bank."""

    centres: Array
    widths: Array

    @classmethod
    def log(cls, n: int = 15, smallest: float = DEFAULT_SMALLEST_CENTRE, overlap: float = 1.0) -> RbfLayout:
        c = log_spaced_centres(n, smallest)
        return cls(c, widths_from_spacing(c, overlap))

    @classmethod
    def linear(cls, n: int = 11, overlap: float = 1.0) -> RbfLayout:
        c = equidistant_centres(n)
        return cls(c, widths_from_spacing(c, overlap))

    @property
    def size(self) -> int:
        return int(self.centres.shape[0])


class RbfBank:
    """``n`` independent one-input Gaussian RBF networks, evaluated and adapted together.

    Network ``j`` maps its input ``x_j`` (velocity [rad/s] or force [N]) to
    ``F_hat_j = Theta_j^T Phi(u_j)`` (Eq. 7.11/7.12) with the normalised input
    ``u_j = clip(2 (x_j - lo_j) / (hi_j - lo_j) - 1, -1, 1)`` and the Gaussians
    ``Phi_k(u) = exp(-(u - c_k)^2 / sigma_k^2)`` (Eq. 7.10).  Inputs outside ``[lo_j, hi_j]`` are clipped,
    so the network holds its edge value there.

    ``gamma`` (n,) learning factors Gamma (signed), ``sigma`` (n,) sigma-modification constants [1/s],
    ``lower``/``upper`` (n,) the physically consistent output bounds F_min/F_max of Eq. 7.31.
    """

    def __init__(self, layout: RbfLayout, input_lower: ArrayLike, input_upper: ArrayLike,
                 gamma: ArrayLike, sigma: ArrayLike, lower: ArrayLike, upper: ArrayLike,
                 weights: ArrayLike | None = None) -> None:
        lo = np.atleast_1d(np.asarray(input_lower, dtype=float))
        n = lo.shape[0]
        hi = _per_net(input_upper, n, "input_upper")
        if np.any(hi <= lo):
            raise InputError("RBF input ranges need input_lower < input_upper for every network")
        self.layout = layout
        self.n = n
        self._mid = 0.5 * (lo + hi)
        self._inv_half = 2.0 / (hi - lo)
        self.input_lower, self.input_upper = lo.copy(), hi
        # the per-network parameters, packed for the compiled update (columns _P_*); gamma, sigma, lower and
        # upper are views of their columns (properties)
        self._par = np.zeros((n, 6))
        self._par[:, _P_MID], self._par[:, _P_INV_HALF] = self._mid, self._inv_half
        self.gamma = gamma
        self.sigma = sigma
        if np.any(self.sigma < 0):
            raise InputError("the sigma-modification constant must not be negative")
        self.lower = lower
        self.upper = upper
        if np.any(self.upper < self.lower):
            raise InputError("RBF output bounds need lower <= upper for every network")
        self._c = layout.centres[None, :]
        self._inv_w2 = 1.0 / layout.widths[None, :] ** 2
        self._lay = np.ascontiguousarray(np.vstack([layout.centres, self._inv_w2[0]]), dtype=float)
        l = layout.size
        if weights is None:
            self._theta = np.zeros((n, l))
        else:
            w = np.asarray(weights, dtype=float)
            if w.shape != (n, l):
                raise InputError(f"RBF weights: expected shape {(n, l)}, got {w.shape}")
            self._theta = w.copy()

    @classmethod
    def from_params(cls, p: AdaptiveFrictionParams, layout: RbfLayout | None = None) -> RbfBank:
        """The bank of one friction compensator of control.toml
        (:class:`~msk.io.control_toml.ControlParams` ``joint_friction`` or ``muscle_friction``): its centres,
        spacing, input range, Gamma, sigma and bounds."""
        if layout is None:
            layout = RbfLayout.log(p.centres) if p.spacing == "log" else RbfLayout.linear(p.centres)
        return cls(layout, p.input_lower, p.input_upper, p.gamma, p.sigma, p.lower, p.upper)

    # ---- parameters (views of the packed columns) ----------------------------------------------------
    @property
    def gamma(self) -> Array:
        """Learning factors Gamma (n,) (signed), Eq. 7.13."""
        return self._par[:, _P_GAMMA]

    @gamma.setter
    def gamma(self, value: ArrayLike) -> None:
        self._par[:, _P_GAMMA] = _per_net(value, self.n, "gamma")

    @property
    def sigma(self) -> Array:
        """sigma-modification constants (n,) [1/s], Eq. 7.31."""
        return self._par[:, _P_SIGMA]

    @sigma.setter
    def sigma(self, value: ArrayLike) -> None:
        self._par[:, _P_SIGMA] = _per_net(value, self.n, "sigma")

    @property
    def lower(self) -> Array:
        """The lower output bounds F_min (n,) of Eq. 7.31."""
        return self._par[:, _P_LOWER]

    @lower.setter
    def lower(self, value: ArrayLike) -> None:
        self._par[:, _P_LOWER] = _per_net(value, self.n, "lower")

    @property
    def upper(self) -> Array:
        """The upper output bounds F_max (n,) of Eq. 7.31."""
        return self._par[:, _P_UPPER]

    @upper.setter
    def upper(self, value: ArrayLike) -> None:
        self._par[:, _P_UPPER] = _per_net(value, self.n, "upper")

    # ---- evaluation -----------------------------------------------------------------------------------
    @property
    def weights(self) -> Array:
        """Copy of the weights Theta, shape (n, l)."""
        return self._theta.copy()

    @weights.setter
    def weights(self, w: ArrayLike) -> None:
        a = np.asarray(w, dtype=float)
        if a.shape != self._theta.shape:
            raise InputError(f"RBF weights: expected shape {self._theta.shape}, got {a.shape}")
        self._theta = a.copy()

    def reset(self) -> None:
        """All weights to zero (no friction compensated)."""
        self._theta[:] = 0.0

    def normalise(self, x: ArrayLike) -> Array:
        """Inputs mapped to -1..+1 (Section 7.3.2), clipped outside the configured range, (n,)."""
        u = (np.asarray(x, dtype=float) - self._mid) * self._inv_half
        return np.clip(u, -1.0, 1.0)

    def features(self, x: ArrayLike) -> Array:
        """Phi of Eq. 7.10 for every network, shape (n, l)."""
        d = self.normalise(x)[:, None] - self._c
        return np.exp(-(d * d) * self._inv_w2)

    def evaluate(self, x: ArrayLike) -> Array:
        """F_hat_j = Theta_j^T Phi_j(x_j) (Eq. 7.11/7.12), (n,) [Nm or N]."""
        return np.einsum("nl,nl->n", self._theta, self.features(x))

    # ---- adaptation -----------------------------------------------------------------------------------
    def update(self, x: ArrayLike, e: ArrayLike, dt: float) -> Array:
        """One explicit Euler step of length ``dt`` [s] of the learning rule; returns F_hat before the step.

        Eq. 7.13 with the sigma-modification of Eq. 7.31 applied only where the network's output leaves
        its bounds: ``dTheta_j/dt = -Gamma_j Phi_j e_j - sigma_j Theta_j [F_hat_j < F_min_j or
        F_hat_j > F_max_j]``.  ``e`` (n,) is the error signal (``r`` or ``-L r``, Eq. 7.14-7.15).
        """
        xx = np.asarray(x, dtype=float)
        ee = np.asarray(e, dtype=float)
        if ee.shape != (self.n,):
            raise InputError(f"RBF error signal: expected {self.n} values, got shape {ee.shape}")
        if xx.shape != (self.n,):
            xx = np.ascontiguousarray(np.broadcast_to(xx, (self.n,)))
        y = np.empty(self.n)
        if not _update_kernel(xx, ee, float(dt), self._par, self._lay, self._theta, y):
            raise FaultError("nonfinite", "RBF adaptation: the input or the error signal is not finite",
                             source="rbf")
        return y
