"""The standing law's 1 ms lookup: an ankle torque table on (stance pitch, pitch rate).

The table is designed by the controller package's standing DP and reaches the
simulator either as a policy file (``walker_dp_controller.standing``) or on the
``stand_law`` topic; either way the simulator runs this lookup every 1 ms, so
it lives here, below both packages.
"""
from __future__ import annotations

import numpy as np


class TorqueTable:
    """Ankle torque (N m) by bilinear interpolation on a uniform (theta, omega) grid.

    ``theta_axis`` (rad) and ``omega_axis`` (rad/s) are the uniform grid axes,
    ``table`` the n x m torques; a state outside the grid takes the nearest
    edge, and the result saturates at ``max_torque`` (N m).  Calling it is
    scalar Python (no numpy) because it runs every 1 ms.
    """

    def __init__(self, theta_axis, omega_axis, table, max_torque: float):
        th, om = np.asarray(theta_axis, float), np.asarray(omega_axis, float)
        tau = np.asarray(table, float).reshape(th.size, om.size)
        if th.size < 2 or om.size < 2:
            raise ValueError("the standing law needs at least 2 x 2 grid points")
        if not (np.allclose(np.diff(th), th[1] - th[0]) and np.allclose(np.diff(om), om[1] - om[0])):
            raise ValueError("the standing law needs uniform grid axes")
        self.max_torque = float(max_torque)
        self._th0, self._dth, self._nth = float(th[0]), float(th[1] - th[0]), th.size
        self._om0, self._dom, self._nom = float(om[0]), float(om[1] - om[0]), om.size
        self._rows = tau.tolist()

    @property
    def shape(self) -> tuple:
        """(n theta, n omega) grid points."""
        return self._nth, self._nom

    def __call__(self, theta: float, omega: float) -> float:
        u = min(max((theta - self._th0) / self._dth, 0.0), self._nth - 1.000001)
        v = min(max((omega - self._om0) / self._dom, 0.0), self._nom - 1.000001)
        i, j = int(u), int(v)
        fu, fv = u - i, v - j
        r0, r1 = self._rows[i], self._rows[i + 1]
        tau = ((1 - fu) * ((1 - fv) * r0[j] + fv * r0[j + 1])
               + fu * ((1 - fv) * r1[j] + fv * r1[j + 1]))
        lim = self.max_torque
        return max(-lim, min(lim, tau))
