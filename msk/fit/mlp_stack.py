"""Multilayer perceptrons of the fitted muscle model (Eq. 2.17-2.23), exported from torch to numpy.

:class:`MLPStack` evaluates G networks of identical shape together (batched matrix products), with the
exact derivative of their outputs by back-propagation.  numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from msk.core.errors import InputError

Array = NDArray[np.float64]

#: Activation functions the evaluator knows (name -> (f, f' from (pre-activation, activation))).
ACTIVATIONS = ("tanh", "silu", "softplus")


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

    def _act(self, a: Array, derivative: bool = True) -> tuple[Array, Array | None]:
        """Activation and (if asked) its derivative; ``a`` may be overwritten."""
        if self.activation == "tanh":
            h = np.tanh(a, out=a)
            return h, (1.0 - h * h) if derivative else None
        s = 1.0 / (1.0 + np.exp(-a))
        if self.activation == "silu":
            return a * s, (s * (1.0 + a * (1.0 - s))) if derivative else None
        return np.logaddexp(0.0, a), s

    def aggregation(self, m: int) -> Array:
        """(G*o, m) matrix summing the outputs into the muscles they belong to."""
        agg = np.zeros((self.rows.size, m))
        agg[np.arange(self.rows.size), self.rows.reshape(-1)] = 1.0
        return agg

    def evaluate(self, F: Array, jacobian: bool) -> tuple[Array, Array | None]:
        """Outputs (G, N, o) and, if asked, d outputs / d inputs (G, o, N, n_inputs). ``F`` (N, n_inputs)."""
        N = F.shape[0]
        a = F @ self._W0
        a += self._b0                                                # (N, G*H)
        h, d = self._act(a, jacobian)
        h = h.reshape(N, self._G, self._H).transpose(1, 0, 2)        # (G, N, H)
        derivs = [d.reshape(N, self._G, self._H).transpose(1, 0, 2)] if d is not None else []
        for W, b in self._hidden:
            a = np.matmul(h, W)
            a += b
            h, d = self._act(a, jacobian)
            if d is not None:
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
