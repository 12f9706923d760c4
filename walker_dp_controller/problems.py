"""DP problems: a walker model, its Poincare state grid, action set and cost.

Each problem binds one walker model of :mod:`walker_sim.models` (the same code
the simulator runs) to the DP machinery.  The grid resolutions shipped with
the package are the defaults here.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from walker_sim.models import planar
from .dp import costs
from .dp.grid import Grid
from .dp.solver import TransitionTable, build_table

PAPER_VELOCITIES = (0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0)
# Paper Section III: equilibrium TOP pitch rate (rad/s) for each v above.
PAPER_PLANAR_EQUILIBRIA = (0.29, 0.43, 0.55, 0.75, 0.91, 1.05, 1.17, 1.27,
                           1.37, 1.51, 1.59, 1.65, 1.70, 1.74, 1.78)


@dataclass(frozen=True)
class PlanarGridSpec:
    """Resolution of the planar DP (defaults: the shipped policies)."""

    n_states: int = 301            # pitch-rate grid over [0, 3] rad/s
    step_angle_step: float = 0.01  # rad, step angles step..1-step
    torque_step: float = 0.05      # N m, torques -1..1

    def state_grid(self, p: planar.PlanarParams) -> Grid:
        return Grid([np.linspace(0.0, p.max_pitch_rate, self.n_states)])

    def action_axes(self, p: planar.PlanarParams):
        n_phi = int(round(p.max_step_angle / self.step_angle_step))
        phi = np.round(np.arange(1, n_phi) * self.step_angle_step, 10)
        n_tau = int(round(2 * p.max_ankle_torque / self.torque_step))
        tau = np.round(np.linspace(-p.max_ankle_torque, p.max_ankle_torque, n_tau + 1), 10)
        return phi, tau

    def to_dict(self) -> dict:
        return {"n_states": self.n_states, "step_angle_step": self.step_angle_step,
                "torque_step": self.torque_step}


@dataclass(frozen=True)
class PlanarProblem:
    """The planar compass gait of Section III with the cost of equation (3)."""

    params: planar.PlanarParams = planar.PlanarParams()
    grid: PlanarGridSpec = PlanarGridSpec()
    weights: costs.CostWeights = costs.CostWeights()
    model: str = "planar"
    state_names: tuple = ("pitch_rate",)
    action_names: tuple = ("step_angle", "ankle_torque")

    def step(self, states, actions):
        r = planar.step_map(states[..., 0], actions[..., 0], actions[..., 1], self.params)
        return r.next_pitch_rate[..., None], r.step_time, r.reason

    def build_table(self) -> TransitionTable:
        return build_table(self.step, self.grid.state_grid(self.params), self.action_names,
                           self.grid.action_axes(self.params))

    def cost_terms(self, table: TransitionTable) -> dict:
        """Named, unweighted terms of eq. (3) for every (state, action)."""
        phi = table.actions[None, :, 0]
        tau = table.actions[None, :, 1]
        t = table.step_time
        with np.errstate(invalid="ignore", divide="ignore"):
            return {"torque": np.broadcast_to(costs.torque_term(tau), t.shape),
                    "swing": costs.swing_term(phi, t),
                    "speed": costs.step_speed(phi, t, self.params.leg_length)}

    def weights_dict(self) -> dict:
        """The weights of equation (3) (the torso weight does not enter it)."""
        w = self.weights
        return {"torque": w.torque, "swing": w.swing, "velocity": w.velocity}

    def cost(self, terms: dict, v: float):
        w = self.weights
        return (w.torque * terms["torque"] + w.swing * terms["swing"]
                + w.velocity * np.square(terms["speed"] - v))


def get_problem(model: str, **kwargs):
    if model == "planar":
        return PlanarProblem(**kwargs)
    raise ValueError(f"unknown model {model!r}; this build supports: planar")
