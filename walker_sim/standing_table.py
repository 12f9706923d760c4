"""The standing law's 1 ms lookup: action tables on a uniform grid of the time-resolved state.

The tables are designed by the controller package's standing DP and reach the
simulator either as a policy file (``walker_dp_controller.standing``) or on the
``stand_law`` topic; either way the simulator runs this lookup every 1 ms, so
it lives here, below both packages.

One lookup for every walker that stands: :class:`StandTable` interpolates
``k`` action tables multilinearly on a uniform grid over ``d`` coordinates
``z = T x`` of the walker's time-resolved state ``x`` (``T`` = identity when
no transform is given).  The planar walker's law is the 2-D, one-action case
:class:`TorqueTable` on ``x = (theta, omega)``; the walker with a torso's is
4-D over linear coordinates of ``(theta, omega, psi, nu)`` with two actions
(ankle torque, torso target).
"""
from __future__ import annotations

import itertools

import numpy as np


class StandTable:
    """Actions by multilinear interpolation on a uniform grid over ``z = T x``.

    ``axes``: one uniform 1-D axis per grid coordinate; ``tables``: one array
    per action, shaped like the grid (C order); ``limits``: each action's bound
    (the result saturates at +-limit); ``transform``: the d x d matrix ``T``
    (None: the grid is on ``x`` itself).  A state outside the grid takes the
    nearest edge.  Calling it is scalar Python (no numpy) because it runs
    every 1 ms: ``law(*x) -> tuple`` of the actions.
    """

    def __init__(self, axes, tables, limits, transform=None):
        axes = [np.asarray(a, float) for a in axes]
        d = len(axes)
        if d < 1 or any(a.ndim != 1 or a.size < 2 for a in axes):
            raise ValueError("the standing law needs at least 2 grid points on every axis")
        if not all(np.allclose(np.diff(a), a[1] - a[0]) and a[1] > a[0] for a in axes):
            raise ValueError("the standing law needs uniform grid axes")
        shape = tuple(a.size for a in axes)
        tables = [np.asarray(t, float).reshape(shape) for t in tables]
        if len(tables) < 1 or len(limits) != len(tables):
            raise ValueError("the standing law needs one limit per action table")
        self.limits = tuple(float(x) for x in limits)
        self.max_torque = self.limits[0]
        self._lo = [float(a[0]) for a in axes]
        self._step = [float(a[1] - a[0]) for a in axes]
        self._n = list(shape)
        self._stride = [int(np.prod(shape[i + 1:])) for i in range(d)]
        self._flat = [t.reshape(-1).tolist() for t in tables]
        self._corners = list(itertools.product((0, 1), repeat=d))
        if transform is None:
            self.transform = None
        else:
            T = np.asarray(transform, float)
            if T.shape != (d, d) or not np.all(np.isfinite(T)):
                raise ValueError(f"the standing law's transform must be a finite {d} x {d} matrix")
            self.transform = T
        self._T = None if transform is None else self.transform.tolist()

    @property
    def shape(self) -> tuple:
        """Grid points per axis."""
        return tuple(self._n)

    def __call__(self, *x) -> tuple:
        if self._T is not None:
            x = [sum(r * v for r, v in zip(row, x)) for row in self._T]
        base, frac = 0, []
        for z, lo, h, n, s in zip(x, self._lo, self._step, self._n, self._stride):
            u = min(max((z - lo) / h, 0.0), n - 1.000001)
            i = int(u)
            base += i * s
            frac.append(u - i)
        out = [0.0] * len(self._flat)
        for corner in self._corners:
            w, k = 1.0, base
            for bit, f, s in zip(corner, frac, self._stride):
                if bit:
                    w *= f
                    k += s
                else:
                    w *= 1.0 - f
            if w:
                for j, t in enumerate(self._flat):
                    out[j] += w * t[k]
        return tuple(max(-lim, min(lim, a)) for a, lim in zip(out, self.limits))


class TorqueTable(StandTable):
    """Ankle torque (N m) by bilinear interpolation on a uniform (theta, omega) grid.

    ``theta_axis`` (rad) and ``omega_axis`` (rad/s) are the uniform grid axes,
    ``table`` the n x m torques; a state outside the grid takes the nearest
    edge, and the result saturates at ``max_torque`` (N m).  The planar
    walker's standing law: :class:`StandTable` with one action, returning a float.
    """

    def __init__(self, theta_axis, omega_axis, table, max_torque: float):
        th, om = np.asarray(theta_axis, float), np.asarray(omega_axis, float)
        if th.size < 2 or om.size < 2:
            raise ValueError("the standing law needs at least 2 x 2 grid points")
        super().__init__([th, om], [np.asarray(table, float).reshape(th.size, om.size)], [max_torque])

    def __call__(self, theta: float, omega: float) -> float:
        return super().__call__(theta, omega)[0]
