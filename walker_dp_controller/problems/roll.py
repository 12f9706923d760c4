"""DP problem, equilibria and closed loop of the 3D walker with roll (paper Section IV).

State at TOP: (pitch_rate, roll, roll_rate), rad/s, rad, rad/s.  Actions:
(step_angle, step_roll, ankle_torque), rad, rad, N m.  Cost: equation (4),

    c = 10 tau^2 + (phi / T^2)^2 + 10 (2 l sin(phi/2) / T - v)^2 + (phi_roll / T^2)^2.

The transition table is the expensive part (a 3-D trajectory per
state-action pair).  :func:`build_roll_table` makes it tractable without
changing the answer:

* phase 1 (TOP to touchdown) does not depend on the hip angles, so it is
  integrated once per (state, torque) and every (step angle, step roll)
  touchdown is read off it (:func:`walker_sim.models.roll.step_groups`);
* the step map commutes with the mirror (roll, roll rate, step roll) -> -(...),
  so on a mirror-symmetric grid only the states with roll > 0, or roll = 0
  and roll rate >= 0, are integrated and the rest are their mirror images;
* float32 integration (the difference to float64 is bounded by a test);
* the groups are split over worker processes (2 on the project machine).

:func:`build_roll_table_plain` is the reference: every pair on its own through
the scalar 1 ms simulator.  A test solves both on a small grid and checks
that the policies are the same.

A step whose next TOP state leaves the tabulated box (|roll| > 0.25 rad or
|roll rate| > 0.5 rad/s, the paper's state range) is a failure for the DP
(terminal, like a fall).  The cost (4) has no roll term, so this is what
makes the DP regulate roll at all: with the project's usual clamping of
off-grid states (:mod:`walker_dp_controller.dp.grid`) a walker drifting out
sideways would be valued as if it stayed on the boundary, and the solved law
lets the roll diverge (tried: the closed loop falls sideways in one step).
The physical reason of such a step stays ``ok`` in ``table.reason``; the
mask is ``table.left_box``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from walker_sim import walkers
from walker_sim.models import roll
from walker_sim.models.roll import RollParams
from ..closed_loop import ClosedLoopRun, Loop, run_tops
from ..dp import costs
from ..dp.grid import Grid, tensor_product
from ..dp.parallel import default_workers, fork_map
from ..dp.solver import TransitionTable
from .base import (PAPER_VELOCITIES, STEP_COLUMN, TIME_SPEED_COLUMNS, TORQUE_COLUMN, V_COLUMNS, Problem,
                   check_limits, clip_actions, format_rows, planar_row, step_json)
from .base import axis as _axis
from .base import sym_axis as _sym_axis

MODEL = "roll"
STATE_NAMES = walkers.get(MODEL).state_names      # the step-map contract, from the registry
ACTION_NAMES = walkers.get(MODEL).action_names
VELOCITIES = tuple(PAPER_VELOCITIES)
ANALYSIS = "walker_dp_controller.analysis.roll"


@dataclass(frozen=True)
class RollGridSpec:
    """Resolution of the roll DP (defaults: the shipped policies).

    State grid: ``n_pitch_rates`` over [0, 3] rad/s x roll -0.25..0.25 rad in
    ``roll_step`` x roll rate -0.5..0.5 rad/s in ``roll_rate_step``.  Actions:
    step angles ``step_angle_min..step_angle_max`` (``step_angle_step``), step
    rolls -0.5..0.5 rad (``step_roll_step``), torques -1..1 N m (``torque_step``).
    Then the coarse-to-fine action search (:mod:`walker_dp_controller.dp.refine`):
    ``refine_levels`` step halvings of up to ``refine_rounds`` rounds each,
    from ``refine_starts`` starts per state.
    """

    n_pitch_rates: int = 61
    roll_step: float = 0.05
    roll_rate_step: float = 0.1
    step_angle_min: float = 0.2
    step_angle_max: float = 0.9
    step_angle_step: float = 0.05
    step_roll_step: float = 0.1
    torque_step: float = 0.25
    refine_levels: int = 2
    refine_rounds: int = 4
    refine_starts: int = 2

    #: state/action name -> the field setting its resolution (``walker_dp solve --refine``)
    axis_fields = {"pitch_rate": "n_pitch_rates", "roll": "roll_step", "roll_rate": "roll_rate_step",
                   "step_angle": "step_angle_step", "step_roll": "step_roll_step", "ankle_torque": "torque_step"}

    def state_grid(self, p: RollParams) -> Grid:
        return Grid([np.linspace(0.0, p.max_pitch_rate, self.n_pitch_rates),
                     _sym_axis(p.max_roll, self.roll_step), _sym_axis(p.max_roll_rate, self.roll_rate_step)])

    def action_axes(self, p: RollParams):
        return (_axis(self.step_angle_min, self.step_angle_max, self.step_angle_step),
                _sym_axis(p.max_step_roll, self.step_roll_step),
                _sym_axis(p.max_ankle_torque, self.torque_step))

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


# exhaustive search only (refine_levels=0): the grids of the first convergence study (docs/roll_model.md)
COARSE_GRID = RollGridSpec(n_pitch_rates=16, roll_step=0.125, roll_rate_step=0.25, step_angle_min=0.2,
                           step_angle_max=0.8, step_angle_step=0.1, step_roll_step=0.125, torque_step=0.5,
                           refine_levels=0)
MEDIUM_GRID = RollGridSpec(n_pitch_rates=21, roll_step=0.0625, roll_rate_step=0.125, step_angle_step=0.1,
                           step_roll_step=0.1, torque_step=0.5, refine_levels=0)


def left_box(next_state, p: RollParams = RollParams(), tol: float = 1e-9):
    """True where a next TOP state (..., 3) is outside the roll box (nan: not a TOP, False)."""
    with np.errstate(invalid="ignore"):
        return ((np.abs(next_state[..., 1]) > p.max_roll + tol)
                | (np.abs(next_state[..., 2]) > p.max_roll_rate + tol))


def _check_axes(p: RollParams, grid: RollGridSpec):
    """The action axes of ``grid`` and their C-order tensor product (ValueError outside the ranges)."""
    s, r, t = grid.action_axes(p)
    if not (s[0] > 0 and s[-1] < p.max_step_angle and np.all(np.abs(r) <= p.max_step_roll + 1e-12)
            and np.all(np.abs(t) <= p.max_ankle_torque + 1e-12)):
        raise ValueError(f"action grid outside the model's ranges: step angles in (0, {p.max_step_angle}), "
                         f"|step roll| <= {p.max_step_roll}, |torque| <= {p.max_ankle_torque}")
    return (s, r, t), tensor_product((s, r, t))


def _groups_job(ctx, bounds):
    """step_groups over the groups ``bounds`` = (lo, hi): (arrays, profile of this slice)."""
    w, ph, rh, tq, s, r, p, dtype = ctx
    lo, hi = bounds
    roll.reset_profile()
    res = roll.step_groups(w[lo:hi], ph[lo:hi], rh[lo:hi], tq[lo:hi], s, r, p, dtype=dtype)
    return tuple(res), dict(roll.PROFILE)


def _run_groups(w, ph, rh, tq, s, r, p, dtype, workers):
    """step_groups over (G,) groups, split over ``workers`` forked processes; returns (arrays, profile)."""
    G = w.size
    n = workers if G >= 64 else 1
    bounds = np.linspace(0, G, n + 1).astype(int)
    parts = fork_map(_groups_job, list(zip(bounds[:-1], bounds[1:])), (w, ph, rh, tq, s, r, p, dtype), n)
    arrays = tuple(np.concatenate([pt[0][k] for pt in parts]) for k in range(5))
    prof = {k: sum(pt[1][k] for pt in parts) for k in parts[0][1]}
    return arrays, prof


def build_roll_table(params: RollParams = RollParams(), grid: RollGridSpec = RollGridSpec(),
                     dtype=np.float32, use_mirror: bool = True, workers: int | None = None) -> TransitionTable:
    """Transition table over the state grid x action set by the fast path (see the module doc).

    Actions are the tensor product (step_angle, step_roll, ankle_torque) in C
    order.  The table carries ``profile`` (seconds per phase, trajectories).
    """
    sg = grid.state_grid(params)
    (s_ax, r_ax, t_ax), actions = _check_axes(params, grid)
    states = sg.points()
    S, F, R, NT = states.shape[0], s_ax.size, r_ax.size, t_ax.size
    n_w, n_r, n_rr = sg.shape
    jr, jk = np.meshgrid(np.arange(n_r), np.arange(n_rr), indexing="ij")
    if use_mirror:
        cr, ck = n_r // 2, n_rr // 2
        canon2 = (jr > cr) | ((jr == cr) & (jk >= ck))
    else:
        canon2 = np.ones((n_r, n_rr), dtype=bool)
    canon = np.broadcast_to(canon2, (n_w, n_r, n_rr)).ravel()
    cs = np.nonzero(canon)[0]
    gs = np.repeat(cs, NT)
    gt = np.tile(np.arange(NT), cs.size)
    workers = default_workers() if workers is None else workers
    t0 = time.perf_counter()
    (w1, ph1, rh1, T, reason), prof = _run_groups(states[gs, 0], states[gs, 1], states[gs, 2], t_ax[gt],
                                                  s_ax, r_ax, params, dtype, workers)
    prof["wall_s"] = time.perf_counter() - t0
    # (cs*NT, F, R) -> (S, F, R, NT)
    full = [np.empty((S, F, R, NT)) for _ in range(4)] + [np.empty((S, F, R, NT), dtype=np.int8)]
    for dst, src in zip(full, (w1, ph1, rh1, T, reason)):
        dst[cs] = src.reshape(cs.size, NT, F, R).transpose(0, 2, 3, 1)
    if use_mirror:
        idx3 = np.arange(S).reshape(n_w, n_r, n_rr)
        mir = idx3[:, ::-1, ::-1].ravel()            # state index of the mirror image
        other = np.nonzero(~canon)[0]
        src = mir[other]
        sign = (1.0, -1.0, -1.0, 1.0, 1)
        for dst, sg_ in zip(full, sign):
            dst[other] = dst[src][:, :, ::-1, :] * sg_ if sg_ != 1 else dst[src][:, :, ::-1, :]
    A = F * R * NT
    reason = full[4].reshape(S, A)
    next_state = np.stack([full[0].reshape(S, A), full[1].reshape(S, A), full[2].reshape(S, A)], axis=-1)
    left = left_box(next_state, params)
    table = TransitionTable(sg, ACTION_NAMES, (s_ax, r_ax, t_ax), actions, next_state,
                            full[3].reshape(S, A), (reason != 0) | left, reason)
    table.weight = table.weight.astype(np.float32)
    table.left_box = left
    table.profile = prof
    table.integrated_pairs = int(gs.size * F * R)
    return table


def build_roll_table_plain(params: RollParams = RollParams(), grid: RollGridSpec = COARSE_GRID) -> TransitionTable:
    """Reference table: every (state, action) pair integrated on its own by the scalar 1 ms simulator."""
    from walker_sim.simulator import RollSimulator
    sg = grid.state_grid(params)
    (s_ax, r_ax, t_ax), actions = _check_axes(params, grid)
    states = sg.points()
    S, A = states.shape[0], actions.shape[0]
    nxt = np.full((S, A, 3), np.nan)
    T = np.full((S, A), np.nan)
    reason = np.zeros((S, A), dtype=np.int8)
    codes = {name: i for i, name in enumerate(roll.REASONS)}
    sim = RollSimulator(params)
    for i, x in enumerate(states):
        for a, (s, r, t) in enumerate(actions):
            sim.reset(float(x[0]), float(x[1]), float(x[2]))
            sim.set_action(float(s), float(t), float(r))
            ev = sim.run_to_top(max_time=params.max_step_time)
            if ev is not None and ev.kind == "top":
                nxt[i, a] = (sim.last_top_rate, sim.last_top_roll[0], sim.last_top_roll[1])
                T[i, a] = sim.last_step_time
            else:
                reason[i, a] = codes.get(sim.fall_reason, roll.NO_TOP) if sim.fallen else roll.NO_TOP
    left = left_box(nxt, params)
    table = TransitionTable(sg, ACTION_NAMES, (s_ax, r_ax, t_ax), actions, nxt, T, (reason != 0) | left, reason)
    table.left_box = left
    return table


@dataclass(frozen=True)
class RollProblem(Problem):
    """The 3D walker with roll and the cost of equation (4)."""

    params: RollParams = RollParams()
    grid: RollGridSpec = RollGridSpec()
    weights: costs.CostWeights = costs.CostWeights()
    model: str = MODEL
    state_names: tuple = STATE_NAMES
    action_names: tuple = ACTION_NAMES

    notes = {"cost": "eq. (4): 10 tau^2 + (phi/T^2)^2 + 10 (2 l sin(phi/2)/T - v)^2 + (phi_roll/T^2)^2",
             "stance_convention": "world frame, + roll and + step_roll = right; the same table serves "
                                  "either stance leg (mirror symmetry, see docs/roll_model.md)"}

    def build_table(self, dtype=np.float32, workers: int | None = None) -> TransitionTable:
        return build_roll_table(self.params, self.grid, dtype=dtype, workers=workers)

    def solve_workers(self) -> int:
        return default_workers()

    def dp_failed(self, next_state, reason):
        """A fall, or a next TOP state outside the roll box (the table's rule, see the module doc)."""
        return (reason != 0) | left_box(next_state, self.params)

    def policy_metadata(self, table, policy_index) -> dict:
        ok = ~table.failed[np.arange(table.n_states), policy_index]
        return {"failed_states": int(np.sum(~ok)),
                "box_rule": "a next TOP state with |roll| > max_roll or |roll rate| > max_roll_rate is a failure"}

    def equilibrium(self, policy) -> dict:
        eq = equilibrium(policy, self.params)
        eq.pop("jacobian")
        return eq

    def equilibrium_near(self, policy, guess: dict) -> dict:
        """The fixed point from ``guess``'s TOP pitch rate (two closed-loop steps, then Newton)."""
        eq = equilibrium(policy, self.params, guess=guess["top_pitch_rate"], n_settle=2)
        eq.pop("jacobian")
        return eq


def problem(name: str = "roll", **kwargs) -> RollProblem:
    """The roll problem (``name`` is the registry name, ``roll``)."""
    if name != MODEL:
        raise ValueError(f"unknown roll model {name!r}")
    return RollProblem(**kwargs)


# --- closed loop ---------------------------------------------------------------

def clip_action(phi, phr, tau, p: RollParams = RollParams()) -> tuple:
    """(step_angle, step_roll, ankle_torque) clipped to the limits the simulator accepts."""
    return clip_actions(ACTION_NAMES, (phi, phr, tau), p)


def policy_actions(policy, x, p: RollParams = RollParams()):
    """(step_angle, step_roll, ankle_torque) arrays at states x (n, 3), clipped to the limits."""
    a = policy.lookup(np.atleast_2d(x))
    return clip_actions(ACTION_NAMES, [a[n] for n in ACTION_NAMES], p)


def return_map(policy, x, p: RollParams = RollParams()):
    """One closed-loop step of ``policy`` from TOP states x (n, 3): (next (n, 3), RollStepResult)."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    xs = np.column_stack([np.clip(x[:, 0], 0.0, p.max_pitch_rate), np.clip(x[:, 1], -p.max_roll, p.max_roll),
                          np.clip(x[:, 2], -p.max_roll_rate, p.max_roll_rate)])
    phi, phr, tau = policy_actions(policy, xs, p)
    r = roll._diag_groups(np.column_stack([xs, tau]), phi, phr, p, np.float64, 200_000)
    res = roll.RollStepResult(*r)
    return np.column_stack([res.next_pitch_rate, res.next_roll, res.next_roll_rate]), res


def equilibrium(policy, p: RollParams = RollParams(), guess: float = 0.8, tol: float = 1e-9,
                n_settle: int = 8) -> dict:
    """Closed-loop fixed point on the upright plane (roll = roll rate = 0) and its 3-D stability.

    By mirror symmetry the policy's step roll at roll = rate = 0 is zero (to
    the solver's ties), so the fixed point is (w*, 0, 0).  Newton on
    w -> next pitch rate with the true step map, then a central-difference
    Jacobian of the 3-D return map (steps of half a grid cell in roll and roll
    rate) gives the spectral radius.  Returns the
    planar keys plus ``step_roll``, ``roll_spectral_radius`` (largest
    eigenvalue modulus of the roll block), ``spectral_radius``, ``stable``.
    """
    w = guess
    for _ in range(n_settle):   # settle on the attractor first
        nx, r = return_map(policy, [[w, 0.0, 0.0]], p)
        if r.fell[0]:
            break
        w = float(nx[0, 0])
    h = 1e-6
    resid = np.inf
    for _ in range(20):
        nx, _ = return_map(policy, [[w, 0.0, 0.0], [w + h, 0.0, 0.0]], p)
        g0, g1 = nx[0, 0] - w, nx[1, 0] - (w + h)
        resid = abs(g0)
        if not np.isfinite(g0) or resid < tol:
            break
        d = (g1 - g0) / h
        step = -g0 / d if d != 0 and np.isfinite(d) else 0.0
        w = float(np.clip(w + np.clip(step, -0.2, 0.2), 0.0, p.max_pitch_rate))
    x0 = np.array([w, 0.0, 0.0])
    # central differences; in roll and roll rate over half a grid cell, because the
    # interpolated law has a kink at the node roll = rate = 0 (a one-sided 1e-5 step
    # would see only one side's slope)
    ax = policy.state_axes
    hs = np.array([1e-4, 0.5 * float(np.min(np.diff(ax[1]))), 0.5 * float(np.min(np.diff(ax[2])))])
    pts = np.vstack([x0, x0 + np.diag(hs), x0 - np.diag(hs)])
    nx, r = return_map(policy, pts, p)
    J = ((nx[1:4] - nx[4:7]) / (2.0 * hs[:, None])).T
    finite = np.all(np.isfinite(J))
    rho = float(np.max(np.abs(np.linalg.eigvals(J)))) if finite else float("nan")
    rho_roll = float(np.max(np.abs(np.linalg.eigvals(J[1:, 1:])))) if finite else float("nan")
    phi, phr, tau = (float(a[0]) for a in policy_actions(policy, x0[None], p))
    T = float(r.step_time[0])
    return {"top_pitch_rate": w, "step_angle": phi, "step_roll": phr, "ankle_torque": tau, "step_time": T,
            "forward_speed": float(costs.step_speed(phi, T, p.leg_length)), "residual": float(resid),
            "converged": bool(resid < 1e-6), "spectral_radius": rho, "roll_spectral_radius": rho_roll,
            "stable": bool(rho < 1.0), "jacobian": J.tolist()}


@dataclass
class RollScheduleRun(ClosedLoopRun):
    """ClosedLoopRun plus the step roll taken at each TOP (rad)."""

    step_roll: np.ndarray = None


def _set_action_order(phi, phr, tau) -> tuple:
    """Table-order actions in the simulator's ``set_action`` order (step angle, torque, step roll)."""
    return phi, tau, phr


#: The velocity-schedule loop of :func:`walker_dp_controller.closed_loop.run_schedule` (``walker_dp
#: compare``): at each TOP the policy is looked up at (TOP pitch rate, roll, roll rate).  Not the
#: module's ``CLOSED_LOOP``: ``walker_dp simulate`` and ``plot`` do not cover this walker.
SCHEDULE_LOOP = Loop(
    "roll",
    observe=lambda sim, x: (x, *sim.last_top_roll),
    act=lambda pol, obs, p: _set_action_order(*clip_action(*pol.action(*obs), p)),
    run_cls=RollScheduleRun,
    extras=lambda pol, obs, a: (a[2],),
    extra_names=("step_roll",))


@dataclass
class RollRun:
    """Per-TOP log of a closed-loop run of the roll simulator (SI units)."""

    top_time: np.ndarray       # s
    pitch_rate: np.ndarray     # rad/s at each TOP
    roll: np.ndarray           # rad at each TOP
    roll_rate: np.ndarray      # rad/s at each TOP
    step_angle: np.ndarray     # rad, action taken at this TOP
    step_roll: np.ndarray      # rad
    ankle_torque: np.ndarray   # N m
    hip_y: np.ndarray          # m, lateral hip position at each TOP (+ right)
    fell: bool = False
    fall_reason: str = ""


def run_roll(policy, pitch_rate: float = 0.0, roll_angle: float = 0.0, roll_rate: float = 0.0,
             n_steps: int = 50, params: RollParams = RollParams(), max_time: float = 200.0) -> RollRun:
    """The 1 ms roll simulator under ``policy`` from a TOP state, for ``n_steps`` steps (no ROS).

    At each TOP the policy is looked up at (pitch rate, roll, roll rate),
    clamped to its grid; the actions are held until the next TOP.
    """
    from walker_sim.simulator import RollSimulator
    sim = RollSimulator(params, pitch_rate, roll_angle, roll_rate)
    rows = []

    def answer(t):
        x = np.array([sim.last_top_rate, *sim.last_top_roll])
        phi, phr, tau = (float(a[0]) for a in policy_actions(policy, x[None], params))
        sim.set_action(phi, tau, phr)
        rows.append((t, x[0], x[1], x[2], phi, phr, tau, sim.hip_state().hip_y))

    run_tops(sim, lambda t, _ev: answer(t), lambda: len(rows) < n_steps + 1 and sim.time < max_time)
    cols = [np.asarray(c, dtype=float) for c in zip(*rows)]
    return RollRun(*cols, fell=sim.fallen, fall_reason=sim.fall_reason)


# --- walker_dp hooks -----------------------------------------------------------

def stepmap_json(state: dict, action: dict, params=None) -> dict:
    """One TOP-to-TOP step: ``{"next_state": {pitch_rate, roll, roll_rate}, "step_time", "fell", "reason"}``.

    ``state`` = {pitch_rate, roll, roll_rate}; ``action`` = {step_angle,
    step_roll, ankle_torque}.  The numbers of a failed step are None.
    """
    return step_json(roll, (STATE_NAMES, ACTION_NAMES), state, action, params or RollParams())


def check_stepmap_input(state: dict, action: dict, params=None):
    """Raise ValueError naming the first out-of-range value (what the model refuses as INVALID)."""
    p = params or RollParams()
    limits = [("pitch_rate", state["pitch_rate"], 0.0, p.max_pitch_rate, "rad/s"),
              ("roll", state["roll"], -p.max_roll, p.max_roll, "rad"),
              ("roll_rate", state["roll_rate"], -p.max_roll_rate, p.max_roll_rate, "rad/s"),
              ("step_roll", action["step_roll"], -p.max_step_roll, p.max_step_roll, "rad"),
              ("ankle_torque", action["ankle_torque"], -p.max_ankle_torque, p.max_ankle_torque, "N m")]
    check_limits(limits, action["step_angle"], p.max_step_angle)


def equilibrium_row(policy) -> dict:
    """The planar keys plus ``step_roll``, ``roll_spectral_radius`` and ``stable``."""
    e = policy.equilibrium
    return dict(planar_row(policy), step_roll=float(e["step_roll"]),
                roll_spectral_radius=float(e["roll_spectral_radius"]), stable=bool(e["stable"]))


def format_equilibria(rows, model: str = MODEL) -> str:
    """Plain-text table of the equilibria rows, with the step roll and the roll block's largest |eig|."""
    return format_rows(rows, V_COLUMNS + (STEP_COLUMN, ("roll", "step_roll", 7, 3), TORQUE_COLUMN)
                       + TIME_SPEED_COLUMNS + (("|eig|roll", "roll_spectral_radius", 9, 3),))


# --- walker_dp sweep ------------------------------------------------------------

def sweep_model(walker):
    """``walker_dp sweep --model roll``: eq. (4); the table is built in the cell's own process (the
    sweep's parallelism is over cells, and a Dask worker is a daemon process that may not start a pool
    of its own) (:mod:`walker_dp_controller.sweep`)."""
    from .. import sweep as sw
    from ..analysis.compare import HOLD, LONG_HOLD
    S = sw.Setting
    settings = sw.settings_table(
        *sw.weight_settings("eq. (4)"),
        S("mass", "params", "mass", "kg", 0.0, 1e3, lo_open=True, description="hip point mass (paper 1 kg)"),
        sw.leg_length_setting(),
        sw.limit_setting("torque_limit", "max_ankle_torque", 10.0, "ankle torque bound |tau| (paper 1 N m)"),
        sw.limit_setting("step_roll_limit", "max_step_roll", 1.0, "lateral foot placement bound |step roll| (0.5 rad)"),
        sw.pitch_rates_setting(61),
        S("roll_step", "grid", "roll_step", "rad", 0.0, 0.25, lo_open=True,
          description="roll resolution of the TOP state over [-0.25, 0.25] rad (shipped 0.05)"),
        S("roll_rate_step", "grid", "roll_rate_step", "rad/s", 0.0, 0.5, lo_open=True,
          description="roll-rate resolution of the TOP state over [-0.5, 0.5] rad/s (shipped 0.1)"),
        *sw.step_angle_settings(0.2, 0.9, 0.05),
        S("step_roll_step", "grid", "step_roll_step", "rad", 0.0, 1.0, lo_open=True,
          description="step-roll resolution over [-limit, limit] (shipped 0.1 rad)"),
        sw.torque_step_setting(0.25),
        sw.refine_levels_setting(2))
    unused = {"torso": "the torso weight (eq. 5) does not enter the roll cost (eq. 4); sweep it with a torso model"}
    return sw.SweepModel(walker, settings=settings, check=_sweep_check, unused=unused,
                         metrics=sw.common_metrics(walker, extras=("spectral_radius", "roll_spectral_radius"),
                                                   walk=True, cell_extras=(("roll_spectral_radius_max",
                                                                            "roll_spectral_radius", max),)),
                         schedule=(sw.FIG6_SCHEDULE, HOLD.get(walker.name, LONG_HOLD)), walk_s=sw.WALK_S,
                         near_walk=True, build=lambda problem: problem.build_table(workers=1),
                         report_columns=(("roll_spectral_radius_max", "largest roll |eig|"), sw.ON_CYCLE))


def _sweep_check(problem, where: str):
    """Step angles inside (0, 1) rad; the symmetric axes' steps divide their half ranges (0 and both
    bounds on the grid, as the mirror symmetry of the table needs); 2 or more values per axis."""
    from ..sweep import check_divides, check_step_angle_span, check_two_or_more
    p, grid = problem.params, problem.grid
    check_step_angle_span(where, grid, p)
    check_divides(where, (("roll_step", grid.roll_step, p.max_roll, f"the rolls 0 .. {p.max_roll:g} rad"),
                          ("roll_rate_step", grid.roll_rate_step, p.max_roll_rate,
                           f"the roll rates 0 .. {p.max_roll_rate:g} rad/s"),
                          ("step_roll_step", grid.step_roll_step, p.max_step_roll, "the step rolls 0 .. limit rad"),
                          ("torque_step", grid.torque_step, p.max_ankle_torque, "the torques 0 .. limit N m")))
    check_two_or_more(where, grid.action_axes(p), "step_angle_step / step_roll_step / torque_step")
