"""Simple control laws that rival the DP tables (paper Sections III and VI), for every walker.

* **Gain-scheduled linear laws**: around each policy's equilibrium
  ``(x*, u*)`` the DP actions are fitted by ``u = u* + K (x - x*)`` over the
  table's grid nodes near it (within a window of TOP pitch rates, and the
  nearest node and its two neighbours in every other state); the law for a
  speed command uses the policy the library selects.
* **Discrete LQR on the return map**: the walker's step map is linearised at
  each equilibrium, ``dx' = A dx + B du``, and the walker's stage cost
  (equations (3)-(5), :meth:`~.problems.base.Problem.cost_from_actions`) is
  expanded to second order (Q, R and the cross term N, made positive
  definite where the expansion is not), giving ``du = -K dx`` from the
  discounted discrete algebraic Riccati equation.

``K`` is (actions x states): 2 x 1 for the planar walker, 3 x 2 for the
torso, 3 x 3 for the walker with roll.  Everything walker-specific comes from
the problem (:mod:`.problems.base`): the state and action names, the model's
step map (``Problem.return_step``), the cost, the equilibrium's (x*, u*)
(``Problem.fixed_point``) and the action ranges the laws saturate to
(``Problem.action_ranges``: the DP's action grid).  An action whose range is
one value (the torso-vertical walker's torso target) is held at it.
Pure numpy/scipy: no ROS.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_are

from .problems import get_problem

#: The planar walker's action ranges (its DP action grid): step angle 0.01..0.99 rad, torque +-1 N m.
ACTION_LIMITS = {"step_angle": (0.01, 0.99), "ankle_torque": (-1.0, 1.0)}


@dataclass
class LinearLaw:
    """u = u_star + K (x - x_star), each action saturated to its ``limits``."""

    v: float
    x_star: np.ndarray     # (states,) equilibrium TOP state, table order
    u_star: np.ndarray     # (actions,) equilibrium actions, table order
    K: np.ndarray          # (actions, states) gains, d u / d x
    equilibrium: dict
    action_names: tuple = ("step_angle", "ankle_torque")
    limits: tuple = tuple(ACTION_LIMITS.values())   # (lo, hi) per action
    model: str = "planar"

    def action(self, *state) -> tuple:
        """Actions (in ``action_names`` order) at one state (its coordinates in table order)."""
        out = self.lookup(np.asarray(state, dtype=float))
        return tuple(float(out[n]) for n in self.action_names)

    def lookup(self, state) -> dict:
        """Actions at ``state`` (array-like, last axis = the state's coordinates), like PolicyTable.lookup."""
        x = np.asarray(state, dtype=float)
        if x.ndim == 0:
            x = x[None]
        u = self.u_star + (x - self.x_star) @ self.K.T
        return {n: np.clip(u[..., i], *lim) for i, (n, lim) in enumerate(zip(self.action_names, self.limits))}


def _law(policy, problem, x_star, u_star, K) -> LinearLaw:
    return LinearLaw(policy.v, x_star, u_star, K, dict(policy.equilibrium), tuple(problem.action_names),
                     problem.action_ranges(), problem.model)


def fit_gain_scheduled(policy, window: float = 0.15, problem=None) -> LinearLaw:
    """Least-squares linear fit of the DP actions at the grid nodes near the equilibrium.

    The nodes: TOP pitch rates within ``window`` rad/s of the equilibrium's
    (at least the 3 nearest) times, in every other state coordinate, the
    node nearest the equilibrium and its two neighbours.  The fit passes
    through the equilibrium's actions.
    """
    problem = problem or get_problem(policy.model)
    x_star, u_star = problem.fixed_point(policy.equilibrium)
    axes = policy.state_axes
    sel = np.nonzero(np.abs(axes[0] - x_star[0]) <= window)[0]
    if sel.size < 3:
        sel = np.argsort(np.abs(axes[0] - x_star[0]))[:3]
    near = [sel] + [np.sort(np.argsort(np.abs(a - x))[:3]) for a, x in zip(axes[1:], x_star[1:])]
    idx = np.ix_(*near)
    dx = np.stack(np.meshgrid(*(a[i] - x for a, i, x in zip(axes, near, x_star)), indexing="ij"),
                  axis=-1).reshape(-1, len(axes))
    du = np.stack([policy.actions[n][idx].reshape(-1) - u for n, u in zip(problem.action_names, u_star)], axis=1)
    if dx.shape[1] == 1:      # one state: the planar fit, du.dx / dx.dx
        d = dx[:, 0]
        K = (np.array([np.dot(d, np.ascontiguousarray(c)) for c in du.T]) / np.dot(d, d))[:, None]
    else:
        K = np.linalg.lstsq(dx, du, rcond=None)[0].T
    return _law(policy, problem, x_star, u_star, K)


def _psd(M, floor):
    w, V = np.linalg.eigh(0.5 * (M + M.T))
    return (V * np.maximum(w, floor)) @ V.T


def linearise(problem, x0, u0, v: float, free, h: float = 1e-4):
    """Central differences of the step map and the stage cost at (x0, u0), in one step-map call.

    ``free``: the indices of the actions that vary.  Returns (A (n, n),
    B (n, k), H (n + k, n + k) the cost's Hessian in z = (x, u_free)).
    """
    n, k = len(x0), len(free)
    z0 = np.concatenate([x0, u0[free]])
    E = np.eye(n + k) * h
    pts = [z0 + E[i] for i in range(n + k)] + [z0 - E[i] for i in range(n + k)]
    pts += [z0 + si * E[i] + sj * E[j] for i in range(n + k) for j in range(n + k)
            for si, sj in ((1, 1), (1, -1), (-1, 1), (-1, -1))]
    Z = np.array(pts)
    U = np.tile(u0, (Z.shape[0], 1))
    U[:, free] = Z[:, n:]
    nxt, T, _ = problem.return_step(Z[:, :n], U)
    c = problem.cost_from_actions(dict(zip(problem.action_names, U.T)), T, v)
    m = n + k
    J = (nxt[:m] - nxt[m:2 * m]) / (2 * h)          # (n + k, n): row i = d next / d z_i
    q = c[2 * m:].reshape(m, m, 4)
    H = (q[..., 0] - q[..., 1] - q[..., 2] + q[..., 3]) / (4 * h * h)
    return J[:n].T, J[n:].T, H


def lqr_law(policy, problem=None, discount: float = 0.99, h: float = 1e-4) -> LinearLaw:
    """Discounted discrete LQR on the linearised return map at the policy's equilibrium."""
    problem = problem or get_problem(policy.model)
    x0, u0 = problem.fixed_point(policy.equilibrium)
    limits = problem.action_ranges()
    free = [i for i, (lo, hi) in enumerate(limits) if hi > lo]
    # Interior linearisation point: a saturated action is nudged inside so the
    # central differences stay in the admissible set.
    u_lin = u0.copy()
    for i in free:
        u_lin[i] = np.clip(u_lin[i], limits[i][0] + 2 * h, limits[i][1] - 2 * h)
    A, B, H = linearise(problem, x0, u_lin, policy.v, free, h)
    n = len(x0)
    Hp = _psd(H, 1e-6)
    Q, R, N = Hp[:n, :n], Hp[n:, n:], Hp[:n, n:]
    g = np.sqrt(discount)
    P = solve_discrete_are(g * A, g * B, Q, R, s=N)
    K = np.zeros((len(u0), n))
    K[free] = -np.linalg.solve(R + discount * B.T @ P @ B, discount * B.T @ P @ A + N.T)
    return _law(policy, problem, x0, u0, K)


LAWS = {"gain_scheduled": fit_gain_scheduled, "lqr": lqr_law}


class LinearLibrary:
    """Linear laws for every policy of a library, selected like the tables (nearest speed)."""

    def __init__(self, library, kind: str = "gain_scheduled", problem=None):
        make = LAWS.get(kind)
        if make is None:
            raise ValueError(f"unknown linear law {kind!r}; use 'gain_scheduled' or 'lqr'")
        self.kind = kind
        self.library = library
        self.model = library.model
        problem = problem or get_problem(library.model)
        self.laws = [make(p, problem=problem) for p in library.policies]

    def by_v(self, v: float) -> LinearLaw:
        for law in self.laws:
            if abs(law.v - v) < 1e-9:
                return law
        raise KeyError(f"no law with v = {v}")

    def select(self, speed: float):
        i, _ = self.library.select(speed)
        return i, self.laws[i]
