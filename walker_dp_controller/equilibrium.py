"""Closed-loop return maps and their equilibria (pure numpy).

The return map of a policy is x_{k+1} = f(x_k, pi(x_k)) with the policy's
actions interpolated between grid points, exactly as the controller applies
them.  Its equilibrium is where the map crosses the diagonal; we find the one
the walker reaches from standing by iterating the map, then refine it with a
root finder.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from walker_sim.models import planar
from .dp.costs import step_speed


def planar_return_map(policy, x, params=planar.PlanarParams()):
    """Next TOP pitch rate, step time and reason for each pitch rate in ``x``."""
    x = np.asarray(x, dtype=float)
    acts = policy.lookup(x[..., None])
    r = planar.step_map(x, acts["step_angle"], acts["ankle_torque"], params)
    return r, acts


def planar_equilibrium(policy, params=planar.PlanarParams(), n_iter: int = 400) -> dict:
    """Equilibrium of the closed loop reached from standing (x0 = 0).

    Returns a dict with ``top_pitch_rate`` (rad/s), ``step_angle`` (rad),
    ``ankle_torque`` (N m), ``step_time`` (s), ``forward_speed`` (m/s),
    ``slope`` (d x_{k+1} / d x_k at the fixed point) and ``stable``.
    """
    def g(x):
        r, _ = planar_return_map(policy, np.array([x]), params)
        return float(r.next_pitch_rate[0]) - x

    x = 0.0
    trail = []
    for _ in range(n_iter):
        r, _ = planar_return_map(policy, np.array([x]), params)
        if r.fell[0]:
            raise RuntimeError(f"policy v={policy.v} falls from pitch rate {x:.4f} rad/s "
                               f"({planar.REASONS[r.reason[0]]})")
        x = float(r.next_pitch_rate[0])
        trail.append(x)
    lo, hi = min(trail[-20:]), max(trail[-20:])
    x_star = x
    if hi - lo > 1e-12:
        try:
            x_star = brentq(g, lo - 1e-9, hi + 1e-9, xtol=1e-12)
        except ValueError:
            x_star = float(np.mean(trail[-20:]))  # a tiny limit cycle: report its mean
    else:
        # refine within a small bracket where the map crosses the diagonal
        a, b = max(0.0, x - 1e-3), min(params.max_pitch_rate, x + 1e-3)
        if g(a) * g(b) < 0:
            x_star = brentq(g, a, b, xtol=1e-12)
    h = 1e-5
    slope = (g(x_star + h) - g(x_star - h)) / (2 * h) + 1.0
    r, acts = planar_return_map(policy, np.array([x_star]), params)
    phi = float(acts["step_angle"][0])
    T = float(r.step_time[0])
    return {"top_pitch_rate": x_star, "step_angle": phi,
            "ankle_torque": float(acts["ankle_torque"][0]), "step_time": T,
            "forward_speed": float(step_speed(phi, T, params.leg_length)),
            "slope": float(slope), "stable": bool(abs(slope) < 1.0),
            "limit_cycle_amplitude": float(hi - lo)}
