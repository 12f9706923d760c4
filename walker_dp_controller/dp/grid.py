"""Regular N-dimensional grids with multilinear interpolation.

A value table on a grid is stored flat in C order (last axis fastest).  Points
outside the grid are clamped to its boundary, which is how the DP treats
states that leave the tabulated range (the solver forbids such transitions
separately where they are physical failures).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np


def tensor_product(axes) -> np.ndarray:
    """Every combination of the 1-D ``axes``: shape (product of sizes, len(axes)), C order (last fastest)."""
    return np.stack([m.ravel() for m in np.meshgrid(*axes, indexing="ij")], axis=-1)


@dataclass(frozen=True)
class Grid:
    """Tensor-product grid given by one strictly increasing 1-D axis per dimension."""

    axes: tuple

    def __init__(self, axes):
        axes = tuple(np.asarray(a, dtype=float) for a in axes)
        for i, a in enumerate(axes):
            if a.ndim != 1 or a.size < 2 or not np.all(np.diff(a) > 0):
                raise ValueError(f"grid axis {i} must be 1-D, strictly increasing, with >= 2 points")
        object.__setattr__(self, "axes", axes)

    @classmethod
    def uniform(cls, bounds, counts):
        """Grid with ``counts[i]`` evenly spaced points over ``bounds[i] = (lo, hi)``."""
        return cls([np.linspace(lo, hi, n) for (lo, hi), n in zip(bounds, counts)])

    @property
    def ndim(self) -> int:
        return len(self.axes)

    @property
    def shape(self) -> tuple:
        return tuple(a.size for a in self.axes)

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    def points(self) -> np.ndarray:
        """All grid points, shape (size, ndim), in the flat C order of value tables."""
        return tensor_product(self.axes)

    def weights(self, points):
        """Interpolation stencil of ``points`` (shape (..., ndim)).

        Returns ``(index, weight)``, each of shape (..., 2**ndim): flat indices
        into a value table and the multilinear weights (non-negative, summing
        to 1).  Coordinates are clamped to the grid.
        """
        points = np.asarray(points, dtype=float)
        if points.shape[-1] != self.ndim:
            raise ValueError(f"points must have last dimension {self.ndim}, got {points.shape}")
        lead = points.shape[:-1]
        lows, fracs = [], []
        for d, axis in enumerate(self.axes):
            x = np.clip(points[..., d], axis[0], axis[-1])
            i = np.clip(np.searchsorted(axis, x, side="right") - 1, 0, axis.size - 2)
            f = (x - axis[i]) / (axis[i + 1] - axis[i])
            lows.append(i)
            fracs.append(f)
        strides = np.array([int(np.prod(self.shape[d + 1:])) for d in range(self.ndim)])
        corners = list(itertools.product((0, 1), repeat=self.ndim))
        index = np.empty(lead + (len(corners),), dtype=np.int64)
        weight = np.empty(lead + (len(corners),), dtype=float)
        for k, corner in enumerate(corners):
            idx = np.zeros(lead, dtype=np.int64)
            w = np.ones(lead, dtype=float)
            for d, bit in enumerate(corner):
                idx = idx + (lows[d] + bit) * strides[d]
                w = w * (fracs[d] if bit else 1.0 - fracs[d])
            index[..., k] = idx
            weight[..., k] = w
        return index, weight

    def interpolate(self, values, points):
        """Multilinear interpolation of a table (shape ``self.shape`` or flat) at ``points``."""
        values = np.asarray(values, dtype=float).reshape(-1)
        if values.size != self.size:
            raise ValueError(f"table has {values.size} values, grid has {self.size} points")
        index, weight = self.weights(points)
        return np.sum(values[index] * weight, axis=-1)
