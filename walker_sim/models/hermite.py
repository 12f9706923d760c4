"""Cubic Hermite interpolation inside one integration step (pure numpy).

The vectorised step maps of the torso and roll walkers integrate on the 1 ms
grid and locate guard crossings (touchdown, TOP) inside a step from the
values and slopes at its two ends: ``x0, v0`` at the start, ``x1, v1`` at
the end, ``h`` the step length in s, ``s`` the fraction of the step in [0, 1].
"""
from __future__ import annotations

import numpy as np


def _hermite_cross(x0, v0, x1, v1, target, h):
    """Fraction s in [0, 1] of a step where the cubic Hermite of x (slopes v) reaches target."""
    dx = x1 - x0
    s = np.clip(np.where(dx != 0, (target - x0) / np.where(dx != 0, dx, 1.0), 1.0), 0.0, 1.0)
    m0, m1 = h * v0, h * v1
    for _ in range(4):
        s2 = s * s
        s3 = s2 * s
        f = ((2 * s3 - 3 * s2 + 1) * x0 + (s3 - 2 * s2 + s) * m0
             + (-2 * s3 + 3 * s2) * x1 + (s3 - s2) * m1 - target)
        df = (6 * s2 - 6 * s) * x0 + (3 * s2 - 4 * s + 1) * m0 + (-6 * s2 + 6 * s) * x1 + (3 * s2 - 2 * s) * m1
        s = np.clip(s - f / np.where(df != 0, df, 1.0), 0.0, 1.0)
    return s


def _hermite(x0, v0, x1, v1, s, h):
    s2 = s * s
    s3 = s2 * s
    return ((2 * s3 - 3 * s2 + 1) * x0 + (s3 - 2 * s2 + s) * h * v0
            + (-2 * s3 + 3 * s2) * x1 + (s3 - s2) * h * v1)
