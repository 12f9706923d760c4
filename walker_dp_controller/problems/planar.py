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

from walker_sim import perturbations, walkers
from walker_sim.models import planar
from ..closed_loop import Loop
from ..dp import costs
from ..dp.grid import Grid
from ..dp.solver import TransitionTable, build_table
from .base import (PAPER_VELOCITIES, STEP_COLUMN, TIME_SPEED_COLUMNS, TORQUE_COLUMN, V_COLUMNS, Problem,
                   TerrainDesign, format_rows, planar_row, step_json)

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
    """The planar compass gait of Section III with the cost of equation (3).

    ``terrain``: None (flat ground, the paper's deterministic table) or a
    :class:`TerrainDesign`: the table then holds the step on each of its
    height-change samples (``docs/planar_model.md``, "Terrain-aware design").
    """

    params: planar.PlanarParams = planar.PlanarParams()
    grid: PlanarGridSpec = PlanarGridSpec()
    weights: costs.CostWeights = costs.CostWeights()
    model: str = "planar"
    state_names: tuple = STATE_NAMES
    action_names: tuple = ACTION_NAMES
    terrain: TerrainDesign | None = None

    supports_terrain_design = True

    def step(self, states, actions):
        r = planar.step_map(states[..., 0], actions[..., 0], actions[..., 1], self.params)
        return r.next_pitch_rate[..., None], r.step_time, r.reason

    def terrain_step(self, states, actions, height_change):
        """The step onto a foothold ``height_change`` m above the stance foot; TOP on the new foot's level."""
        r = perturbations.perturbed_step_map(states[..., 0], actions[..., 0], actions[..., 1], self.params,
                                             height_change=height_change, with_time=True)
        return r.next_pitch_rate[..., None], r.step_time, r.reason

    def build_table(self) -> TransitionTable:
        grid, axes = self.grid.state_grid(self.params), self.grid.action_axes(self.params)
        if self.terrain is None:
            return build_table(self.step, grid, self.action_names, axes)
        return build_table(self.terrain_step, grid, self.action_names, axes,
                           disturbances=self.terrain.disturbances())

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


# --- walker_dp sweep ------------------------------------------------------------

def sweep_model(walker):
    """``walker_dp sweep --model planar``: eq. (3)'s weights, the hip mass, leg length, torque bound
    and the grid as settings; the common metrics plus ``push`` (:mod:`walker_dp_controller.sweep`)."""
    from .. import sweep as sw
    S = sw.Setting
    settings = sw.settings_table(
        *sw.weight_settings("eq. (3)"),
        S("mass", "params", "mass", "kg", 0.0, 1e3, lo_open=True, description="hip point mass (paper 1 kg)"),
        sw.leg_length_setting(),
        sw.limit_setting("torque_limit", "max_ankle_torque", 10.0, "ankle torque bound |tau| (paper 1 N m)"),
        S("n_states", "grid", "n_states", "", 5, 2001, integer=True,
          description="pitch-rate grid points over [0, 3] rad/s (shipped 301)"),
        S("step_angle_step", "grid", "step_angle_step", "rad", 0.0, 0.25, lo_open=True,
          description="step-angle resolution (shipped 0.01 rad)"),
        sw.torque_step_setting(0.05))
    push = sw.Metric("push", ("push_forward", "push_backward"), ("push_forward_min", "push_backward_min"),
                     _sweep_push)
    # settings the planar cost does not use (named so the error can say why)
    unused = {"torso": "the torso weight (eq. 5) does not enter the planar cost (eq. 3); sweep it with a torso model"}
    return sw.SweepModel(walker, settings=settings, metrics=sw.common_metrics(walker) + [push], check=_sweep_check,
                         unused=unused)


def _sweep_check(problem, where: str):
    """The planar grid's action steps must divide their ranges and leave 2 or more values each."""
    from ..sweep import check_divides, check_two_or_more
    p, grid = problem.params, problem.grid
    check_divides(where, (("step_angle_step", grid.step_angle_step, p.max_step_angle, "the step angles (0, 1) rad"),
                          ("torque_step", grid.torque_step, 2 * p.max_ankle_torque,
                           "the torques [-limit, limit] N m")))
    check_two_or_more(where, grid.action_axes(p), "step_angle_step / torque_step")


def _sweep_push(ctx):
    """Largest hip push recovered from each policy's equilibrium (analysis.robustness.planar.max_push).

    A horizontal impulse (N s) at mid-stance of the first step, forward and
    backward; recovered = no fall and back within 0.03 rad/s of x* after 30
    steps (the protocol of ``walker_dp robustness``).  Per cell: the weakest
    policy's value.
    """
    from ..analysis.robustness import planar as robustness
    rspec = robustness.RobustnessSpec()
    per_v = {}
    for v, pol in ctx.policies.items():
        x_star = pol.equilibrium["top_pitch_rate"]
        per_v[v] = {f"push_{way}": None if ctx.fell_from_standing[v] else
                    robustness.max_push(pol, x_star, sign, rspec, ctx.params)[0]
                    for way, sign in (("forward", +1), ("backward", -1))}
    return {f"{k}_min": min((d[k] for d in per_v.values() if d[k] is not None), default=None)
            for k in ("push_forward", "push_backward")}, per_v
