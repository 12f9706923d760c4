"""DP problem and equilibrium of the planar compass gait (paper Section III).

State at TOP: (pitch_rate,), rad/s.  Actions: (step_angle, ankle_torque),
rad, N m.  Cost: equation (3),

    c = 10 tau^2 + (phi / T^2)^2 + 10 (2 l sin(phi/2) / T - v)^2.

The closed-loop return map of a policy is x_{k+1} = f(x_k, pi(x_k)) with the
policy's actions interpolated between grid points, exactly as the controller
applies them.  Its equilibrium is where the map crosses the diagonal; we find
the one the walker reaches from standing by iterating the map, then refine it
with a root finder.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.optimize import brentq

from walker_sim import walkers
from walker_sim.models import planar
from ..closed_loop import Loop
from ..dp import costs
from ..dp.grid import Grid
from ..dp.solver import TransitionTable, build_table
from .base import (PAPER_VELOCITIES, STEP_COLUMN, TIME_SPEED_COLUMNS, TORQUE_COLUMN, V_COLUMNS, Problem,
                   format_rows, planar_row, step_json)

# Paper Section III: equilibrium TOP pitch rate (rad/s) for each v of PAPER_VELOCITIES.
PAPER_PLANAR_EQUILIBRIA = (0.29, 0.43, 0.55, 0.75, 0.91, 1.05, 1.17, 1.27,
                           1.37, 1.51, 1.59, 1.65, 1.70, 1.74, 1.78)
VELOCITIES = PAPER_VELOCITIES
STATE_NAMES = walkers.get("planar").state_names      # the step-map contract, from the registry
ACTION_NAMES = walkers.get("planar").action_names
ANALYSIS = "walker_dp_controller.analysis.planar"


@dataclass(frozen=True)
class PlanarGridSpec:
    """Resolution of the planar DP (defaults: the shipped policies)."""

    n_states: int = 301            # pitch-rate grid over [0, 3] rad/s
    step_angle_step: float = 0.01  # rad, step angles step..1-step
    torque_step: float = 0.05      # N m, torques -1..1

    #: state/action name -> the field setting its resolution (``walker_dp solve --refine``)
    axis_fields = {"pitch_rate": "n_states", "step_angle": "step_angle_step", "ankle_torque": "torque_step"}

    def state_grid(self, p: planar.PlanarParams) -> Grid:
        return Grid([np.linspace(0.0, p.max_pitch_rate, self.n_states)])

    def action_axes(self, p: planar.PlanarParams):
        n_phi = int(round(p.max_step_angle / self.step_angle_step))
        phi = np.round(np.arange(1, n_phi) * self.step_angle_step, 10)
        n_tau = int(round(2 * p.max_ankle_torque / self.torque_step))
        tau = np.round(np.linspace(-p.max_ankle_torque, p.max_ankle_torque, n_tau + 1), 10)
        return phi, tau

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class PlanarProblem(Problem):
    """The planar compass gait of Section III with the cost of equation (3)."""

    params: planar.PlanarParams = planar.PlanarParams()
    grid: PlanarGridSpec = PlanarGridSpec()
    weights: costs.CostWeights = costs.CostWeights()
    model: str = "planar"
    state_names: tuple = STATE_NAMES
    action_names: tuple = ACTION_NAMES

    def step(self, states, actions):
        r = planar.step_map(states[..., 0], actions[..., 0], actions[..., 1], self.params)
        return r.next_pitch_rate[..., None], r.step_time, r.reason

    def build_table(self) -> TransitionTable:
        return build_table(self.step, self.grid.state_grid(self.params), self.action_names,
                           self.grid.action_axes(self.params))

    def equilibrium(self, policy) -> dict:
        return planar_equilibrium(policy, self.params)


def problem(name: str = "planar", **kwargs) -> PlanarProblem:
    """The planar problem (``name`` is the registry name, ``planar``)."""
    if name != "planar":
        raise ValueError(f"unknown planar model {name!r}")
    return PlanarProblem(**kwargs)


def grid_from_args(args) -> PlanarGridSpec:
    """The grid of ``walker_dp solve --states N --step-angle-step RAD --torque-step NM``."""
    if args.states < 2 or not (0 < args.step_angle_step < 0.5) or not (0 < args.torque_step <= 1):
        raise ValueError("grid options out of range: --states >= 2, 0 < --step-angle-step < 0.5 rad, "
                         "0 < --torque-step <= 1 N m")
    return PlanarGridSpec(n_states=args.states, step_angle_step=args.step_angle_step,
                          torque_step=args.torque_step)


# --- closed-loop return map and equilibrium -----------------------------------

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
            "forward_speed": float(costs.step_speed(phi, T, params.leg_length)),
            "slope": float(slope), "stable": bool(abs(slope) < 1.0),
            "limit_cycle_amplitude": float(hi - lo)}


# --- walker_dp hooks -----------------------------------------------------------

def stepmap_json(state: dict, action: dict, params=None) -> dict:
    """One TOP-to-TOP step from ``state`` {pitch_rate}: ``{"next_state": {pitch_rate}, ...}``."""
    return step_json(planar, (STATE_NAMES, ACTION_NAMES), state, action, params or planar.PlanarParams())


equilibrium_row = planar_row


def format_equilibria(rows, model: str = "planar") -> str:
    """Plain-text table of the equilibria rows, with the paper's Section III column."""
    paper = dict(zip(PAPER_VELOCITIES, PAPER_PLANAR_EQUILIBRIA))
    columns = V_COLUMNS + (("paper", "paper", 6, 2), STEP_COLUMN, TORQUE_COLUMN) + TIME_SPEED_COLUMNS
    return format_rows([dict(r, paper=paper.get(r["v"], float("nan"))) for r in rows], columns)


CLOSED_LOOP = Loop("planar", observe=lambda sim, x: (x,), act=lambda pol, obs, p: pol.action(*obs))


def standing_spec():
    """The planar walker stands: its 1 ms standing law's spec (:mod:`walker_dp_controller.standing`)."""
    from ..standing import StandingSpec
    return StandingSpec
