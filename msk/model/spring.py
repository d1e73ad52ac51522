"""Elastic elements of the muscles: f = g(dx) (Eq. 4.29-4.32) and the local stiffness K = dg/d(dx) (Eq. 4.34).

``dx = R_S theta + l - l0`` is the expansion of the elastic element [m] (Eq. 4.30).
A tendon with ``dx <= 0`` is slack and pulls nothing.

Two kinds:

* ``linear``: g(dx) = K dx for dx > 0.
* ``progressive``: g(dx) = K0 / b (exp(b dx) - 1) for dx > 0, a hardening spring
  (rubber O-rings and kite line stiffen as they stretch).  Its local stiffness is
  linear in the force, K(f) = K0 + b f, so a controller that knows the force knows
  the stiffness (the K(x1) of Eq. 6.27).  ``b`` [1/m] is the ``hardening`` field of
  ``[muscles.spring]``; b -> 0 is the linear spring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Spring:
    """A muscle's elastic element: ``stiffness`` K0 [N/m] at zero force and ``hardening`` b [1/m] (0: linear)."""

    stiffness: float
    hardening: float = 0.0

    @property
    def kind(self) -> str:
        return "linear" if self.hardening == 0.0 else "progressive"

    def force(self, dx: ArrayLike) -> Array:
        """f = g(dx) [N] (Eq. 4.29); zero for a slack tendon (dx <= 0)."""
        d = np.maximum(np.asarray(dx, dtype=float), 0.0)
        if self.hardening == 0.0:
            return self.stiffness * d
        return self.stiffness / self.hardening * np.expm1(self.hardening * d)

    def stiffness_at(self, dx: ArrayLike) -> Array:
        """K(dx) = dg/d(dx) [N/m] (Eq. 4.34); zero for a slack tendon."""
        d = np.asarray(dx, dtype=float)
        k = self.stiffness * np.exp(self.hardening * np.maximum(d, 0.0))
        return np.where(d > 0.0, k, 0.0)

    def stiffness_at_force(self, f: ArrayLike) -> Array:
        """K(f) [N/m] (Eq. 6.27): K0 + b f; for f = 0 the stiffness of a just-taut tendon, K0."""
        return self.stiffness + self.hardening * np.maximum(np.asarray(f, dtype=float), 0.0)

    def expansion(self, f: ArrayLike) -> Array:
        """dx = g^-1(f) [m], the inverse of :meth:`force` for f >= 0."""
        ff = np.maximum(np.asarray(f, dtype=float), 0.0)
        if self.hardening == 0.0:
            return ff / self.stiffness
        return np.log1p(self.hardening * ff / self.stiffness) / self.hardening


@njit(cache=True)
def spring_force(k0: float, hardening: float, dx: float) -> float:
    """Scalar, compiled :meth:`Spring.force` for the simulator and the step responses: f = g(dx) [N]
    (Eq. 4.29), K0 dx or K0/b (exp(b dx) - 1) for dx > 0, 0 when slack."""
    if dx <= 0.0:
        return 0.0
    if hardening == 0.0:
        return k0 * dx
    return k0 / hardening * math.expm1(hardening * dx)


@njit(cache=True, inline="always")
def series_spring_force(k0: float, hardening: float, compliance: float, dx: float) -> float:
    """Force [N] of the elastic element g (Eq. 4.29) in series with a linear cable compliance c [m/N]: the
    f with g^-1(f) + c f = dx, dx = R_S theta + l - l0 the total expansion of Eq. 4.30 [m].

    c = 0 is :func:`spring_force` exactly.  Linear spring: f = dx / (1/K + c), the series stiffness
    1 / (1/K + 1/K_c).  Progressive spring: Newton's method on h(f) = log1p(b f / K0) / b + c f - dx from the
    linear lower bound dx / (1/K0 + c); h is increasing and concave, so the iterates rise monotonically to the
    root (to 1e-12 relative).  Slack (dx <= 0): 0.
    """
    if compliance == 0.0:
        return spring_force(k0, hardening, dx)
    if dx <= 0.0:
        return 0.0
    f = dx / (1.0 / k0 + compliance)
    if hardening == 0.0:
        return f
    for _ in range(50):
        h = math.log1p(hardening * f / k0) / hardening + compliance * f - dx
        step = h / (1.0 / (k0 + hardening * f) + compliance)
        f -= step
        if abs(step) <= 1e-12 * max(f, 1e-12):
            break
    return f
