"""The joint torques the muscles produced, from the skeleton's momentum: a second source of samples for the
online re-fitting (``msk run --adapt-model``, docs/adaptation.md).

The lengths along one trajectory pin the correction of ``l(q)`` well but its derivative ``L(q)`` poorly in
the directions the trajectory does not move along, and ``L`` is what maps the muscle forces to joint torques.
The skeleton's equation of motion measures ``L^T f`` directly.  With the rigid-body model (Eq. 4.14, A.53)

    H(q) a + C(q, v) v + tau_G(q) = tau,     tau = -L(q)^T f + tau_friction          (Eq. 4.52)

and the generalised momentum ``p = H v`` (``dH/dt = C + C^T``, Pinocchio's C), ``dp/dt = tau + C^T v - tau_G``:
no acceleration is needed.  Both sides go through the same first-order low pass ``F`` (time constant ``T``)
so that the difference of the momentum is filtered, not differentiated twice:

    y = F[dp/dt - (C^T v - tau_G - L_model^T f)] = F[-(L - L_model)^T f + tau_friction]

With the correction's Jacobian ``L - L_model = d delta / d v``, ``d delta_i / d v = w_i^T B_i d phi / d v``
(:mod:`msk.control.adaptation`), the right side is linear in the correction's parameters ``w`` and in a joint
friction model (viscous and a smoothed Coulomb term per velocity component, Eq. A.61 without its Stribeck
hump): ``y = F[Y] w + F[Phi_f] c``.  :class:`TorqueBalance` computes ``y`` and the filtered regressor
``F[X]``, ``X = [Y, Phi_f]``, every host period.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


class TorqueBalance:
    """The filtered momentum balance of the skeleton (see the module docstring), one host period at a time.

    ``n_params`` is the number of the correction's parameters (the columns of the regressor the caller
    passes); ``2 nv`` friction parameters follow them (viscous [Nm s/rad], Coulomb [Nm], per velocity
    component, Coulomb smoothed as ``tanh(v / smooth)``).  Samples are ready after ``5 T`` (the filter has
    forgotten its start)."""

    def __init__(self, skeleton: Any, n_params: int, host_period: float, time_constant: float = 0.05,
                 smooth: float = 0.01) -> None:
        self.sk = skeleton
        self.nv = int(skeleton.nv)
        self.n_params = int(n_params)
        self.nx = self.n_params + 2 * self.nv
        self.dt = float(host_period)
        self.a = min(1.0, self.dt / float(time_constant))
        self.settle = int(np.ceil(5.0 * time_constant / self.dt))
        self.smooth = float(smooth)
        self._p = np.zeros(self.nv)
        self.y = np.zeros(self.nv)
        self.X = np.zeros((self.nv, self.nx))
        self._x = np.zeros((self.nv, self.nx))
        self._diag = np.arange(self.nv)
        self.k = 0

    def observe(self, alpha: Array, v: Array, force: Array, L_model: Array, Y: Array) -> bool:
        """One period: the pose [rad / quaternion], velocity [rad/s], the measured forces [N], the model's
        Jacobian (m, nv) [m/rad] and the correction's regressor ``Y`` (nv, n_params) [Nm per parameter unit]
        at this pose.  Updates ``y`` [Nm] and ``X``; returns whether they are ready (settled)."""
        sk = self.sk
        H = sk.mass_matrix(alpha)
        C = sk.coriolis_matrix(alpha, v)
        p = H @ v
        u = C.T @ v - sk.gravity(alpha) - L_model.T @ force        # Nm: the model's side without the correction
        dp = (p - self._p) / self.dt if self.k > 0 else np.zeros(self.nv)
        self._p = p
        a = self.a
        self.y += a * ((dp - u) - self.y)
        x = self._x
        x[:, :self.n_params] = Y
        x[self._diag, self.n_params + self._diag] = v
        x[self._diag, self.n_params + self.nv + self._diag] = np.tanh(v / self.smooth)
        self.X += a * (x - self.X)
        self.k += 1
        return self.k > self.settle


__all__ = ["TorqueBalance"]
