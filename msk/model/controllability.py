"""Tendon controllability of one pose (Section 4.4): the pure test on a muscle Jacobian, with no fitting in
it, so that the controllers' layer (a ruptured tendon, msk.control.rupture) and msk fit-jacobian
(:mod:`msk.fit.controllability`, over a set of poses) share it.

A pose is *tendon controllable* when every joint torque tau (n = nv entries) can be produced by muscle
forces that all pull, ``tau = -L^T f`` with ``f > 0`` (Eq. 4.52).  That holds exactly when

1. ``rank(L^T) = n``, and
2. the null space of ``L^T`` holds an all-positive vector (the "all positive column" of the null-space
   matrix L0 of Eq. 4.55): some ``f0 > 0`` with ``L^T f0 = 0`` (Eq. 4.54).

Condition 2 is the linear program of :func:`positive_nullspace_margin`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: sigma_min(L) <= RANK_TOL sigma_max(L) counts as rank-deficient
RANK_TOL = 1e-3
#: a positive-null-space margin m t* at or below this counts as none
MARGIN_TOL = 1e-6


def positive_nullspace_margin(L: Array) -> float:
    """Normalised optimum ``m t*`` of the LP above for one Jacobian ``L`` (m, n); 0 if infeasible."""
    from scipy.optimize import linprog

    m, n = L.shape
    # variables [f_1..f_m, t]; minimise -t
    c = np.zeros(m + 1)
    c[-1] = -1.0
    scale = np.abs(L).max() or 1.0
    A_eq = np.zeros((n + 1, m + 1))
    A_eq[:n, :m] = (L / scale).T
    A_eq[n, :m] = 1.0
    b_eq = np.zeros(n + 1)
    b_eq[n] = 1.0
    A_ub = np.hstack([-np.eye(m), np.ones((m, 1))])      # t - f_i <= 0
    b_ub = np.zeros(m)
    bounds = [(0.0, None)] * m + [(None, 1.0)]
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=bounds, method="highs")
    if res.status != 0:
        return 0.0
    return float(max(res.x[-1], 0.0) * m)


def pose_controllable(L: Array, rank_tol: float = RANK_TOL, margin_tol: float = MARGIN_TOL) -> tuple[bool, str]:
    """Section 4.4's two conditions for one muscle Jacobian ``L`` (m, n) [m] (tau = -L^T f with f > 0, Eq.
    4.52-4.55): (controllable, the reason when not: rank deficiency and/or no all-positive force in the null
    space of L^T)."""
    LL = np.asarray(L, dtype=float)
    m, n = LL.shape
    reasons = []
    if m < n:
        reasons.append(f"{m} muscles for {n} joint velocity components")
    else:
        sv = np.linalg.svd(LL, compute_uv=False)
        if sv[-1] <= rank_tol * max(float(sv[0]), 1e-300):
            reasons.append(f"rank(L^T) < {n} (sigma_min/sigma_max = {sv[-1] / max(float(sv[0]), 1e-300):.2e})")
    if m == 0 or positive_nullspace_margin(LL) <= margin_tol:
        reasons.append("no all-positive force in the null space of L^T")
    return not reasons, "; ".join(reasons)
