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
        # per-call constants of weights(): the flat strides and each corner's offset, low-corner
        # first, last axis fastest
        shape = tuple(a.size for a in axes)
        strides = [int(np.prod(shape[d + 1:])) for d in range(len(axes))]
        corners = tuple(itertools.product((0, 1), repeat=len(axes)))
        object.__setattr__(self, "_strides", strides)
        object.__setattr__(self, "_corners", corners)
        object.__setattr__(self, "_offsets", np.array([sum(b * st for b, st in zip(c, strides))
                                                       for c in corners], dtype=np.int64))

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
        base, fracs = 0, []
        for d, axis in enumerate(self.axes):
            x = np.minimum(np.maximum(points[..., d], axis[0]), axis[-1])
            i = np.minimum(np.maximum(np.searchsorted(axis, x, side="right") - 1, 0), axis.size - 2)
            fracs.append((x - axis[i]) / (axis[i + 1] - axis[i]))
            base = base + i * self._strides[d]
        index = np.asarray(base)[..., None] + self._offsets
        weight = np.empty(index.shape, dtype=float)
        for k, corner in enumerate(self._corners):
            w = fracs[0] if corner[0] else 1.0 - fracs[0]
            for d in range(1, len(corner)):
                w = w * (fracs[d] if corner[d] else 1.0 - fracs[d])
            weight[..., k] = w
        return index, weight

    def interpolate(self, values, points):
        """Multilinear interpolation of a table (shape ``self.shape`` or flat) at ``points``."""
        values = np.asarray(values, dtype=float).reshape(-1)
        if values.size != self.size:
            raise ValueError(f"table has {values.size} values, grid has {self.size} points")
        index, weight = self.weights(points)
        return np.sum(values[index] * weight, axis=-1)
