"""Simple control laws that rival the DP tables (paper Sections III and VI).

* **Gain-scheduled linear laws**: around each policy's equilibrium
  ``(x*, u*)`` the DP actions are fitted by ``u = u* + K (x - x*)`` over a
  window of TOP pitch rates; the law for a speed command uses the policy the
  library selects (or blends the two neighbours' gains).
* **Discrete LQR on the return map**: the step map is linearised at each
  equilibrium, ``dx' = A dx + B du``, and the stage cost of equation (3) is
  expanded to second order (Q, R and the cross term N, made positive
  definite where the expansion is not), giving ``du = -K dx`` from the
  discounted discrete algebraic Riccati equation.

Both saturate to the action limits.  Pure numpy/scipy: no ROS.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_are

from walker_sim.models import planar
from .dp import costs

ACTION_LIMITS = {"step_angle": (0.01, 0.99), "ankle_torque": (-1.0, 1.0)}


@dataclass
class LinearLaw:
    """u = u_star + K (x - x_star), saturated; 1-D state (TOP pitch rate)."""

    v: float
    x_star: float
    u_star: np.ndarray     # (step_angle, ankle_torque)
    K: np.ndarray          # (2,) gains, d u / d x
    equilibrium: dict
    action_names: tuple = ("step_angle", "ankle_torque")

    def action(self, x) -> tuple:
        u = self.u_star + self.K * (float(x) - self.x_star)
        return tuple(float(np.clip(u[i], *ACTION_LIMITS[n])) for i, n in enumerate(self.action_names))

    def lookup(self, state) -> dict:
        x = np.asarray(state, dtype=float)[..., 0]
        u = self.u_star[None, :] + self.K[None, :] * (x.reshape(-1, 1) - self.x_star)
        return {n: np.clip(u[:, i], *ACTION_LIMITS[n]).reshape(x.shape)
                for i, n in enumerate(self.action_names)}


def fit_gain_scheduled(policy, window: float = 0.15) -> LinearLaw:
    """Least-squares linear fit of the DP actions within ``window`` rad/s of the equilibrium."""
    e = policy.equilibrium
    x_star = e["top_pitch_rate"]
    axis = policy.state_axes[0]
    sel = np.abs(axis - x_star) <= window
    if sel.sum() < 3:
        sel = np.argsort(np.abs(axis - x_star))[:3]
    dx = axis[sel] - x_star
    u_star = np.array([e["step_angle"], e["ankle_torque"]])
    K = np.array([np.dot(dx, policy.actions[name][sel] - u) / np.dot(dx, dx)
                  for name, u in zip(("step_angle", "ankle_torque"), u_star)])
    return LinearLaw(policy.v, x_star, u_star, K, dict(e))


def _psd(M, floor):
    w, V = np.linalg.eigh(0.5 * (M + M.T))
    return (V * np.maximum(w, floor)) @ V.T


def lqr_law(policy, params=planar.PlanarParams(), weights=costs.CostWeights(),
            discount: float = 0.99, h: float = 1e-4) -> LinearLaw:
    """Discounted discrete LQR on the linearised return map at the policy's equilibrium."""
    e = policy.equilibrium
    x0 = e["top_pitch_rate"]
    u0 = np.array([e["step_angle"], e["ankle_torque"]])
    # Interior linearisation point: a saturated torque is nudged inside so the
    # central differences stay in the admissible set.
    u_lin = u0.copy()
    u_lin[1] = np.clip(u_lin[1], -1 + 2 * h, 1 - 2 * h)
    z0 = np.concatenate([[x0], u_lin])

    def f(z):
        return planar.step_map(z[..., 0], z[..., 1], z[..., 2], params).next_pitch_rate

    def c(z):
        r = planar.step_map(z[..., 0], z[..., 1], z[..., 2], params)
        return costs.planar_cost(z[..., 1], z[..., 2], r.step_time, policy.v, weights, params.leg_length)

    n = 3
    E = np.eye(n) * h
    J = np.array([(f(z0 + E[i]) - f(z0 - E[i])) / (2 * h) for i in range(n)])
    H = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            H[i, j] = (c(z0 + E[i] + E[j]) - c(z0 + E[i] - E[j])
                       - c(z0 - E[i] + E[j]) + c(z0 - E[i] - E[j])) / (4 * h * h)
    A = np.array([[J[0]]])
    B = J[None, 1:]
    Hp = _psd(H, 1e-6)
    Q, R, N = Hp[:1, :1], Hp[1:, 1:], Hp[:1, 1:]
    g = np.sqrt(discount)
    P = solve_discrete_are(g * A, g * B, Q, R, s=N)
    K = np.linalg.solve(R + discount * B.T @ P @ B, discount * B.T @ P @ A + N.T)  # (2, 1)
    return LinearLaw(policy.v, x0, u0, -K[:, 0], dict(e))


class LinearLibrary:
    """Linear laws for every policy of a library, selected like the tables (nearest speed)."""

    def __init__(self, library, kind: str = "gain_scheduled"):
        make = {"gain_scheduled": fit_gain_scheduled, "lqr": lqr_law}.get(kind)
        if make is None:
            raise ValueError(f"unknown linear law {kind!r}; use 'gain_scheduled' or 'lqr'")
        self.kind = kind
        self.library = library
        self.laws = [make(p) for p in library.policies]

    def by_v(self, v: float) -> LinearLaw:
        for law in self.laws:
            if abs(law.v - v) < 1e-9:
                return law
        raise KeyError(f"no law with v = {v}")

    def select(self, speed: float):
        i, _ = self.library.select(speed)
        return i, self.laws[i]
