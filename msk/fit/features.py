"""Model inputs of the fitted muscle model: where the joints sit, and alpha -> features, chart, network inputs.

For every joint of the skeleton, in skeleton order:

* a spherical joint contributes the four components ``(w, x, y, z)`` (thesis order) of the unit quaternion
  ``x = hemisphere(Qref~ o Q)``: the joint's orientation relative to a reference orientation ``Qref`` (the
  mean orientation of the samples), on the hemisphere ``w >= 0`` (Section 5.2);
* a revolute (or prismatic) joint contributes its angle [rad] (position [m]).

The chart ``c`` (the polynomials' variables) is the vector part ``(x, y, z)`` of each relative quaternion
and the angles.  The networks' first, fixed layer (:meth:`FeatureMap.inputs`) expands each quaternion with
its rotation matrix R(x) (Eq. A.23) and each revolute angle with its cosine and sine.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from msk.core.errors import InputError
from msk.model import quaternion as quat

Array = NDArray[np.float64]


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


def levi_civita(i: int, j: int, k: int) -> int:
    """The Levi-Civita symbol eps_ijk of indices in {0, 1, 2} (S(e_k)[i, j] = eps_ikj, Eq. A.22)."""
    return int((i - j) * (j - k) * (k - i) / 2)


class FeatureMap:
    """alpha (N, nq) -> model features (N, n_features) and chart coordinates (N, n_chart).

    ``joints`` the layout, ``ref_quats`` (n_spherical, 4) the reference orientations Qref (thesis order),
    one per spherical joint in skeleton order.  See the module docstring.
    """

    def __init__(self, joints: list[JointLayout], nq: int, nv: int, ref_quats: Array) -> None:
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
