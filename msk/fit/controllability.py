"""Tendon controllability of a muscle Jacobian over a set of poses (Section 4.4).

A pose is *tendon controllable* when every joint torque tau (n = nv entries) can be produced by muscle
forces that all pull, ``tau = -L^T f`` with ``f > 0`` (Eq. 4.52).  That holds exactly when

1. ``rank(L^T) = n``, and
2. the null space of ``L^T`` holds an all-positive vector (the "all positive column" of the null-space
   matrix L0 of Eq. 4.55): some ``f0 > 0`` with ``L^T f0 = 0`` -- the co-contraction that lets every
   torque be reached with positive forces (Eq. 4.54).

Condition 2 is a feasibility problem, solved as the linear program

    maximise  t   subject to   L^T f = 0,   f_i >= t,   sum_i f_i = 1,

whose optimum ``t* > 0`` iff an all-positive null-space vector exists.  ``margin = m t*`` lies in [0, 1]:
1 means the uniform co-contraction ``f = 1/m`` already produces no torque, values near 0 mean some muscle
is barely needed.  Condition 1 is judged numerically: ``sigma_min(L) <= rank_tol * sigma_max(L)`` counts
as rank-deficient.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

# the one-pose test lives in the model layer (the controllers use it too); re-exported here
from msk.model.controllability import positive_nullspace_margin

__all__ = ["ControllabilityResult", "positive_nullspace_margin", "tendon_controllability"]

Array = NDArray[np.float64]


@dataclass
class ControllabilityResult:
    """Tendon controllability over ``n_poses`` poses.

    ``share_rank_deficient``, ``share_no_positive_nullspace`` and ``share_uncontrollable`` (either) are
    fractions of the poses; ``margin`` (n_poses,) the normalised LP optimum ``m t*`` (0 where infeasible);
    ``min_singular`` (n_poses,) sigma_min(L) [m/rad]; ``example`` the least controllable pose
    (``alpha``, ``reason``, ``margin``, ``min_singular``) or None if there are no poses.
    """

    n_poses: int
    share_rank_deficient: float
    share_no_positive_nullspace: float
    share_uncontrollable: float
    margin: Array
    min_singular: Array
    example: dict | None = None
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        out = {
            "n_poses": self.n_poses,
            "share_rank_deficient": self.share_rank_deficient,
            "share_no_positive_nullspace": self.share_no_positive_nullspace,
            "share_uncontrollable": self.share_uncontrollable,
            "margin_min": float(self.margin.min()) if self.n_poses else None,
            "margin_median": float(np.median(self.margin)) if self.n_poses else None,
            "min_singular_min": float(self.min_singular.min()) if self.n_poses else None,
            "example": self.example,
        }
        if self.notes:
            out["notes"] = list(self.notes)
        return out


def tendon_controllability(jacobians: Array, alphas: Array, rank_tol: float = 1e-3,
                           margin_tol: float = 1e-6) -> ControllabilityResult:
    """Check Section 4.4's two conditions at every pose.

    ``jacobians`` (N, m, n) muscle Jacobians L(alpha) at the configurations ``alphas`` (N, nq).
    """
    J = np.asarray(jacobians, dtype=float)
    A = np.asarray(alphas, dtype=float)
    N = J.shape[0]
    if N == 0:
        return ControllabilityResult(0, 0.0, 0.0, 0.0, np.zeros(0), np.zeros(0), None,
                                     ["no poses to check"])
    sv = np.linalg.svd(J, compute_uv=False)                 # (N, min(m, n))
    m, n = J.shape[1], J.shape[2]
    smin = sv[:, -1] if m >= n else np.zeros(N)
    smax = sv[:, 0]
    rank_def = smin <= rank_tol * np.maximum(smax, 1e-300)
    if m < n:
        rank_def[:] = True
    margin = np.array([positive_nullspace_margin(L) for L in J])
    no_pos = margin <= margin_tol
    unctrl = rank_def | no_pos
    # least controllable pose: a failing one with the smallest margin, else the overall smallest margin
    score = margin * (smin / np.maximum(smax, 1e-300))
    k = int(np.argmin(np.where(unctrl, -1.0, score))) if unctrl.any() else int(np.argmin(score))
    reasons = []
    if rank_def[k]:
        reasons.append(f"rank(L^T) < {n} (sigma_min/sigma_max = {smin[k] / max(smax[k], 1e-300):.2e})")
    if no_pos[k]:
        reasons.append("no all-positive force in the null space of L^T")
    example = {
        "alpha": A[k].tolist(),
        "controllable": bool(not unctrl[k]),
        "reason": "; ".join(reasons) if reasons else "controllable (least margin among the poses)",
        "margin": float(margin[k]),
        "min_singular": float(smin[k]),
    }
    return ControllabilityResult(N, float(rank_def.mean()), float(no_pos.mean()), float(unctrl.mean()),
                                 margin, smin, example)
