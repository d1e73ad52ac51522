"""The domain of a fitted muscle model: the coverage of its samples, per group of joints, on a grid."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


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
