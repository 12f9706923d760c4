"""DP problem, equilibria and closed loop of the compass gait with leg mass.

State at TOP: (pitch_rate, swing_angle, swing_rate), rad/s, rad, rad/s: the
stance pitch rate and the swing leg's hip angle and rate, which the leg
dynamics add (the servo has not always settled by TOP).  Actions:
(step_angle, ankle_torque), rad, N m, the paper's.  Cost: equation (3) with
the paper's weights, unchanged,

    c = 10 tau^2 + (phi / T^2)^2 + 10 (2 l sin(phi/2) / T - v)^2,

so the comparison with the massless walker is fair; the hip servo's work
(``hip_work``, J per step, and per metre in the equilibria) is reported beside
it, not priced.

The transition table integrates every (state, action) pair with the model's
vectorised 1 ms step map (:func:`walker_sim.models.leg_mass.step_map`) in
float32, split over worker processes (2 on the project machine); the servo's
target is the step angle, so nothing is shared between actions.  Next states
off the grid are clamped to it (:mod:`walker_dp_controller.dp.grid`), as for
the planar walker.
"""
from __future__ import annotations

import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from walker_sim import walkers
from walker_sim.models import leg_mass
from walker_sim.models.leg_mass import LegMassParams
from ..closed_loop import Loop
from ..dp import costs
from ..dp.grid import Grid, tensor_product
from ..dp.parallel import default_workers
from ..dp.solver import TransitionTable
from .base import (PAPER_VELOCITIES, STEP_COLUMN, TIME_SPEED_COLUMNS, TORQUE_COLUMN, V_COLUMNS, Problem,
                   check_limits, clip_actions, format_rows, planar_row, step_json)
from .base import axis as _axis
from .planar import PAPER_PLANAR_EQUILIBRIA

MODEL = "leg_mass"
STATE_NAMES = walkers.get(MODEL).state_names      # the step-map contract, from the registry
ACTION_NAMES = walkers.get(MODEL).action_names
VELOCITIES = tuple(PAPER_VELOCITIES)
ANALYSIS = "walker_dp_controller.analysis.equilibria"   # walker_dp plot: the generic equilibria and schedule figures
ROBUSTNESS = "walker_dp_controller.analysis.robustness.stepmap"   # walker_dp robustness: the generic metrics
#: The parameters a model mismatch scales together (walker_dp robustness): all masses, all lengths.
MISMATCH = {"mass": ("hip_mass", "leg_mass"), "leg_length": ("leg_length", "leg_mass_distance")}


@dataclass(frozen=True)
class LegMassGridSpec:
    """Resolution of the DP (defaults: the shipped policies).

    States: ``n_pitch_rates`` over [0, 3] rad/s x swing angles
    ``swing_angle_min..max`` (``swing_angle_step``) x swing rates
    ``swing_rate_min..max`` (``swing_rate_step``).  Actions: step angles
    ``step_angle_min..max`` (``step_angle_step``) x torques -1..1 N m
    (``torque_step``).  At TOP the swing leg is near the previous step angle
    and still swinging forward (rates 0..3 rad/s under the default servo).
    """

    n_pitch_rates: int = 31
    swing_angle_min: float = 0.0
    swing_angle_max: float = 0.9
    swing_angle_step: float = 0.1
    swing_rate_min: float = 0.0
    swing_rate_max: float = 3.0
    swing_rate_step: float = 0.75
    step_angle_min: float = 0.15
    step_angle_max: float = 0.85
    step_angle_step: float = 0.025
    torque_step: float = 0.125

    #: state/action name -> the field setting its resolution (``walker_dp solve --refine``)
    axis_fields = {"pitch_rate": "n_pitch_rates", "swing_angle": "swing_angle_step",
                   "swing_rate": "swing_rate_step", "step_angle": "step_angle_step", "ankle_torque": "torque_step"}

    def state_grid(self, p: LegMassParams) -> Grid:
        return Grid([np.linspace(0.0, p.max_pitch_rate, self.n_pitch_rates),
                     _axis(self.swing_angle_min, self.swing_angle_max, self.swing_angle_step),
                     _axis(self.swing_rate_min, self.swing_rate_max, self.swing_rate_step)])

    def action_axes(self, p: LegMassParams):
        n_tau = int(round(2 * p.max_ankle_torque / self.torque_step))
        return (_axis(self.step_angle_min, self.step_angle_max, self.step_angle_step),
                np.round(np.linspace(-p.max_ankle_torque, p.max_ankle_torque, n_tau + 1), 10))

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


_TABLE_CTX: dict = {}   # states, actions and params, inherited by the forked table workers


def _table_job(bounds):
    lo, hi = bounds
    states, actions, p, dtype = _TABLE_CTX["args"]
    A = actions.shape[0]
    k = np.arange(lo, hi)
    x, u = states[k // A], actions[k % A]
    t = time.perf_counter()
    r = leg_mass.step_map(x[:, 0], x[:, 1], x[:, 2], u[:, 0], u[:, 1], p, dtype=dtype)
    return (r.next_pitch_rate, r.next_swing_angle, r.next_swing_rate, r.step_time, r.hip_work, r.reason,
            time.perf_counter() - t)




def build_leg_mass_table(params: LegMassParams = LegMassParams(), grid: LegMassGridSpec = LegMassGridSpec(),
                         dtype=np.float32, workers: int | None = None) -> TransitionTable:
    """Transition table over the state grid x the action tensor product (C order), every pair integrated.

    The table carries ``hip_work`` (S, A), J per step, and ``profile``
    (``wall_s``, ``worker_s``: the workers' step-map seconds summed, ``pairs``).
    """
    sg = grid.state_grid(params)
    axes = grid.action_axes(params)
    if not (axes[0][0] > 0 and axes[0][-1] < params.max_step_angle
            and np.all(np.abs(axes[1]) <= params.max_ankle_torque + 1e-12)):
        raise ValueError(f"action grid outside the model's ranges: step angles in (0, {params.max_step_angle}), "
                         f"|torque| <= {params.max_ankle_torque}")
    actions = tensor_product(axes)
    states = sg.points()
    S, A = states.shape[0], actions.shape[0]
    workers = default_workers() if workers is None else workers
    n_jobs = max(1, 4 * workers)
    cuts = np.linspace(0, S * A, n_jobs + 1).astype(int)
    jobs = list(zip(cuts[:-1], cuts[1:]))
    t0 = time.perf_counter()
    _TABLE_CTX["args"] = (states, actions, params, dtype)
    try:
        if workers <= 1:
            parts = [_table_job(j) for j in jobs]
        else:
            import multiprocessing as mp
            with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("fork")) as ex:
                parts = list(ex.map(_table_job, jobs))
    finally:
        _TABLE_CTX.clear()
    cols = [np.concatenate([pt[i] for pt in parts]).reshape(S, A) for i in range(6)]
    next_state = np.stack(cols[:3], axis=-1)
    reason = cols[5].astype(np.int8)
    table = TransitionTable(sg, ACTION_NAMES, axes, actions, next_state, cols[3], reason != 0, reason)
    table.weight = table.weight.astype(np.float32)
    table.hip_work = cols[4]
    table.profile = {"wall_s": time.perf_counter() - t0, "worker_s": float(sum(pt[6] for pt in parts)),
                     "pairs": int(S * A)}
    return table


@dataclass(frozen=True)
class LegMassProblem(Problem):
    """The compass gait with leg mass and the cost of equation (3)."""

    params: LegMassParams = LegMassParams()
    grid: LegMassGridSpec = LegMassGridSpec()
    weights: costs.CostWeights = costs.CostWeights()
    model: str = MODEL
    state_names: tuple = STATE_NAMES
    action_names: tuple = ACTION_NAMES

    notes = {"cost": "eq. (3) unchanged: 10 tau^2 + (phi/T^2)^2 + 10 (2 l sin(phi/2)/T - v)^2; "
                     "hip servo work reported, not priced"}

    def build_table(self, dtype=np.float32, workers: int | None = None) -> TransitionTable:
        return build_leg_mass_table(self.params, self.grid, dtype=dtype, workers=workers)

    def solve_workers(self) -> int:
        return default_workers()

    def equilibrium(self, policy) -> dict:
        return equilibria([policy], self.params)[0]

    def equilibria(self, policies, table, solved) -> list:
        return equilibria(policies, self.params)

    def equilibrium_near(self, policy, guess: dict) -> dict:
        """The fixed point from ``guess``'s TOP state (two closed-loop steps, then Newton)."""
        return equilibria([policy], self.params, guesses=[self.fixed_point(guess)[0]], n_iter=2)[0]

    def fixed_point(self, eq: dict) -> tuple:
        """(x*, u*): the equilibrium's TOP state is (``top_pitch_rate``, ``swing_angle``, ``swing_rate``)."""
        return (np.array([eq["top_pitch_rate"], eq["swing_angle"], eq["swing_rate"]], dtype=float),
                np.array([eq[n] for n in self.action_names], dtype=float))


def problem(name: str = MODEL, **kwargs) -> LegMassProblem:
    """The leg-mass problem (``name`` is the registry name, ``leg_mass``)."""
    if name != MODEL:
        raise ValueError(f"unknown leg-mass model {name!r}")
    return LegMassProblem(**kwargs)


# --- closed loop and equilibria ---------------------------------------------------

def policy_actions(policy, x, p: LegMassParams = LegMassParams()):
    """(step_angle, ankle_torque) arrays at TOP states x (n, 3), clipped to the simulator's limits."""
    a = policy.lookup(np.atleast_2d(x))
    return clip_actions(ACTION_NAMES, [a[n] for n in ACTION_NAMES], p)


def return_map(policies, x, p: LegMassParams = LegMassParams()):
    """One closed-loop step of ``policies[i]`` from TOP state ``x[i]`` (n, 3): (next (n, 3), actions, result)."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    xs = np.column_stack([np.clip(x[:, 0], 0.0, p.max_pitch_rate), np.clip(x[:, 1], -p.max_swing_angle,
                          p.max_swing_angle), np.clip(x[:, 2], -p.max_swing_rate, p.max_swing_rate)])
    acts = [policy_actions(pol, xi[None], p) for pol, xi in zip(policies, xs)]
    phi = np.array([float(a[0][0]) for a in acts])
    tau = np.array([float(a[1][0]) for a in acts])
    r = leg_mass.step_map(xs[:, 0], xs[:, 1], xs[:, 2], phi, tau, p)
    return np.column_stack([r.next_pitch_rate, r.next_swing_angle, r.next_swing_rate]), (phi, tau), r


def equilibria(policies, p: LegMassParams = LegMassParams(), n_iter: int = 150, tol: float = 1e-9,
               guesses=None) -> list:
    """The closed-loop fixed point each policy reaches from standing, all policies in one batch.

    From standing, (0, ``standing_swing_angle``, 0), or from ``guesses`` (one TOP state per
    policy, e.g. a neighbouring policy's fixed point), the return map is iterated until
    the TOP state moves less than ``tol`` (at most ``n_iter`` steps), then
    refined by Newton on ``F(x) - x`` with a central-difference Jacobian
    (steps of 1e-4), whose spectral radius says whether the fixed point is
    stable.  Returns per policy the planar keys plus ``swing_angle``,
    ``swing_rate``, ``hip_work`` (J per step), ``hip_work_per_m`` (J/m),
    ``spectral_radius``, ``stable``, ``residual``, ``converged`` and ``limit_cycle`` (still
    moving after the iterations from standing; from a guess: Newton did not converge).

    ``forward_speed`` is the hip's: the step length at touchdown over the
    step time (what the 1 ms simulator's hip covers, and what a commanded
    speed is matched to); the swing leg lags the servo's target, so the feet
    land a little short of the step angle and this is 1-2.5 % below
    ``cost_speed``, the cost's estimate ``2 l sin(phi/2) / T`` of equation (3).
    ``step_length`` (m) and ``hip_work_per_m`` use the landed step.
    """
    pols = list(policies)
    n = len(pols)
    x = np.tile([0.0, p.standing_swing_angle, 0.0], (n, 1)) if guesses is None else \
        np.array(guesses, dtype=float).reshape(n, 3)
    moving = np.ones(n, dtype=bool)
    for _ in range(n_iter):
        nx, _, r = return_map(pols, x, p)
        if np.any(r.fell):
            bad = int(np.nonzero(r.fell)[0][0])
            raise RuntimeError(f"policy v={pols[bad].v} falls from TOP state {x[bad].round(4).tolist()} "
                               f"({leg_mass.REASONS[r.reason[bad]]})")
        moving = np.max(np.abs(nx - x), axis=1) > tol
        x = nx
        if not moving.any():
            break
    hs = np.array([1e-4, 1e-4, 1e-4])
    eye = np.eye(3)
    for _ in range(3):
        pts = np.concatenate([x[:, None, :], x[:, None, :] + hs * eye, x[:, None, :] - hs * eye], axis=1)
        nx, _, _ = return_map([pol for pol in pols for _ in range(7)], pts.reshape(-1, 3), p)
        nx = nx.reshape(n, 7, 3)
        J = ((nx[:, 1:4] - nx[:, 4:7]) / (2 * hs[:, None])).transpose(0, 2, 1)
        f = nx[:, 0] - x
        step = np.array([np.linalg.solve(np.eye(3) - Ji, fi) if np.all(np.isfinite(Ji)) else np.zeros(3)
                         for Ji, fi in zip(J, f)])
        x = x + np.clip(step, -0.05, 0.05)
    nx, (phi, tau), r = return_map(pols, x, p)
    out = []
    for i, pol in enumerate(pols):
        T = float(r.step_time[i])
        length = float(r.step_length[i])     # the feet at touchdown: the hip's distance from TOP to TOP
        rho = float(np.max(np.abs(np.linalg.eigvals(J[i])))) if np.all(np.isfinite(J[i])) else float("nan")
        resid = float(np.max(np.abs(nx[i] - x[i])))
        out.append({"top_pitch_rate": float(x[i, 0]), "step_angle": float(phi[i]), "ankle_torque": float(tau[i]),
                    "step_time": T, "forward_speed": length / T,
                    "cost_speed": float(costs.step_speed(phi[i], T, p.leg_length)), "step_length": length,
                    "swing_angle": float(x[i, 1]), "swing_rate": float(x[i, 2]),
                    "hip_work": float(r.hip_work[i]), "hip_work_per_m": float(r.hip_work[i] / length),
                    "spectral_radius": rho, "stable": bool(rho < 1.0), "residual": resid,
                    "converged": bool(resid < 1e-6),
                    "limit_cycle": bool(moving[i]) if guesses is None else bool(resid >= 1e-6)})
    return out


def _observe(sim, pitch_rate):
    return (pitch_rate, *sim.last_top_swing)


def _act(policy, obs, p):
    phi, tau = policy_actions(policy, np.array(obs)[None], p)
    return float(phi[0]), float(tau[0])


CLOSED_LOOP = Loop(MODEL, observe=_observe, act=_act)


# --- walker_dp hooks -----------------------------------------------------------

def stepmap_json(state: dict, action: dict, params=None) -> dict:
    """One TOP-to-TOP step: ``{"next_state": {pitch_rate, swing_angle, swing_rate}, "step_time", "fell", "reason"}``."""
    return step_json(leg_mass, (STATE_NAMES, ACTION_NAMES), state, action, params or LegMassParams())


def check_stepmap_input(state: dict, action: dict, params=None):
    """Raise ValueError naming the first out-of-range value (what the model refuses as INVALID)."""
    p = params or LegMassParams()
    limits = [("pitch_rate", state["pitch_rate"], 0.0, p.max_pitch_rate, "rad/s"),
              ("swing_angle", state["swing_angle"], -p.max_swing_angle, p.max_swing_angle, "rad"),
              ("swing_rate", state["swing_rate"], -p.max_swing_rate, p.max_swing_rate, "rad/s"),
              ("ankle_torque", action["ankle_torque"], -p.max_ankle_torque, p.max_ankle_torque, "N m")]
    check_limits(limits, action["step_angle"], p.max_step_angle)


def equilibrium_row(policy) -> dict:
    """The planar keys plus the swing state at TOP, the hip work per metre and ``stable``."""
    e = policy.equilibrium
    return dict(planar_row(policy), swing_angle=float(e["swing_angle"]), swing_rate=float(e["swing_rate"]),
                hip_work_per_m=float(e["hip_work_per_m"]), stable=bool(e["stable"]))


def format_equilibria(rows, model: str = MODEL) -> str:
    """Plain-text table of the equilibria rows, with the paper's planar column and the hip work per metre."""
    paper = dict(zip(PAPER_VELOCITIES, PAPER_PLANAR_EQUILIBRIA))
    columns = (V_COLUMNS + (("paper", "paper", 6, 2), STEP_COLUMN, TORQUE_COLUMN) + TIME_SPEED_COLUMNS
               + (("swing", "swing_angle", 6, 3), ("rate", "swing_rate", 6, 3), ("hip J/m", "hip_work_per_m", 8, 3)))
    return format_rows([dict(r, paper=paper.get(r["v"], float("nan"))) for r in rows], columns)


# --- walker_dp sweep ------------------------------------------------------------

def sweep_model(walker):
    """``walker_dp sweep --model leg_mass``: eq. (3)'s weights, the leg mass and its distance from the hip
    (b <= l = 1 m), the hip mass, the torque bound, the hip servo's P gain and the grid as settings;
    the common metrics with the hip work per metre, each policy walked from standing
    (:mod:`walker_dp_controller.sweep`).  The table is built in the cell's own process (a Dask worker
    may not start a pool of its own)."""
    from .. import sweep as sw
    S = sw.Setting
    g = LegMassGridSpec()
    settings = sw.settings_table(
        *sw.weight_settings("eq. (3)"),
        S("leg_mass", "params", "leg_mass", "kg", 0.0, 10.0, lo_open=True,
          description="point mass on each leg (0.1 kg; the paper's massless legs are the planar walker)"),
        S("leg_mass_distance", "params", "leg_mass_distance", "m", 0.0, 1.0, lo_open=True,
          description="hip to a leg's point mass, b <= the 1 m leg (0.5 m)"),
        S("hip_mass", "params", "hip_mass", "kg", 0.0, 1e3, lo_open=True, description="hip point mass (paper 1 kg)"),
        sw.limit_setting("torque_limit", "max_ankle_torque", 10.0, "ankle torque bound |tau| (paper 1 N m)"),
        S("hip_kp", "params", "hip_kp", "N m/rad", 0.0, 1e4, lo_open=True,
          description="P gain of the hip servo (20 N m/rad; D keeps it critically damped)"),
        sw.pitch_rates_setting(g.n_pitch_rates),
        S("swing_angle_step", "grid", "swing_angle_step", "rad", 0.0, 0.9, lo_open=True,
          description=f"swing-angle resolution of the TOP state over [0, 0.9] rad (shipped {g.swing_angle_step:g})"),
        S("swing_rate_step", "grid", "swing_rate_step", "rad/s", 0.0, 3.0, lo_open=True,
          description=f"swing-rate resolution of the TOP state over [0, 3] rad/s (shipped {g.swing_rate_step:g})"),
        *sw.step_angle_settings(g.step_angle_min, g.step_angle_max, g.step_angle_step),
        sw.torque_step_setting(g.torque_step))
    unused = {"torso": "the torso weight (eq. 5) does not enter this walker's cost (eq. 3); sweep it with a torso "
                       "model",
              "leg_length": "this walker's legs are 1 m (the leg-mass distance b is swept against them)"}
    return sw.SweepModel(walker, settings=settings, check=_sweep_check, unused=unused,
                         metrics=sw.common_metrics(walker, extras=("spectral_radius", "cost_speed", "step_length",
                                                                   "hip_work_per_m"), walk=True,
                                                   cell_extras=(("hip_work_per_m_max", "hip_work_per_m", max),)),
                         walk_s=sw.WALK_S, build=lambda problem: problem.build_table(workers=1),
                         report_columns=(("hip_work_per_m_max", "largest hip work (J/m)"), sw.ON_CYCLE))


def _sweep_check(problem, where: str):
    """Step angles inside (0, 1) rad; the torque step divides [-limit, limit] and the swing steps their
    ranges (the standing posture's swing angle falls inside the grid); 2 or more values per axis."""
    from ..sweep import check_divides, check_step_angle_span, check_two_or_more
    p, grid = problem.params, problem.grid
    check_step_angle_span(where, grid, p)
    check_divides(where, (("torque_step", grid.torque_step, 2 * p.max_ankle_torque, "the torques [-limit, limit] N m"),
                          ("swing_angle_step", grid.swing_angle_step, grid.swing_angle_max - grid.swing_angle_min,
                           "the swing angles at TOP"),
                          ("swing_rate_step", grid.swing_rate_step, grid.swing_rate_max - grid.swing_rate_min,
                           "the swing rates at TOP")))
    check_two_or_more(where, grid.action_axes(p) + tuple(grid.state_grid(p).axes[1:]),
                      "step (step_angle_step, torque_step, swing_angle_step, swing_rate_step)")
