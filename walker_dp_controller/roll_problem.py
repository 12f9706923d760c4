"""DP problem, equilibria, closed loop and analysis of the 3D walker with roll (paper Section IV).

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

import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from walker_sim.models import roll
from walker_sim.models.roll import RollParams
from .dp import costs
from .dp.grid import Grid
from .dp.solver import SolverOptions, TransitionTable, solve
from .policy import PolicyTable, policy_filename, write_index
from .problems import PAPER_VELOCITIES

MODEL = "roll"
STATE_NAMES = ("pitch_rate", "roll", "roll_rate")
ACTION_NAMES = ("step_angle", "step_roll", "ankle_torque")
ROLL_VELOCITIES = tuple(PAPER_VELOCITIES)
FIG7_PITCH_RATE = 0.95  # rad/s, the slice of the paper's Fig. 7


def _axis(lo, hi, step):
    n = int(np.floor((hi - lo) / step + 1e-9))
    return np.round(lo + step * np.arange(n + 1), 10)


def _sym_axis(half, step):
    """-half..half in steps of ``step`` (symmetric about 0, 0 included)."""
    n = int(round(half / step))
    return np.round(np.arange(-n, n + 1) * step, 10)


@dataclass(frozen=True)
class RollGridSpec:
    """Resolution of the roll DP (defaults: the shipped policies).

    State grid: ``n_pitch_rates`` over [0, 3] rad/s x roll -0.25..0.25 rad in
    ``roll_step`` x roll rate -0.5..0.5 rad/s in ``roll_rate_step``.  Actions:
    step angles ``step_angle_min..step_angle_max`` (``step_angle_step``), step
    rolls -0.5..0.5 rad (``step_roll_step``), torques -1..1 N m (``torque_step``).
    """

    n_pitch_rates: int = 31
    roll_step: float = 0.05
    roll_rate_step: float = 0.1
    step_angle_min: float = 0.2
    step_angle_max: float = 0.9
    step_angle_step: float = 0.05
    step_roll_step: float = 0.05
    torque_step: float = 0.25

    def state_grid(self, p: RollParams) -> Grid:
        return Grid([np.linspace(0.0, p.max_pitch_rate, self.n_pitch_rates),
                     _sym_axis(p.max_roll, self.roll_step), _sym_axis(p.max_roll_rate, self.roll_rate_step)])

    def action_axes(self, p: RollParams):
        return (_axis(self.step_angle_min, self.step_angle_max, self.step_angle_step),
                _sym_axis(p.max_step_roll, self.step_roll_step),
                _sym_axis(p.max_ankle_torque, self.torque_step))

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


COARSE_GRID = RollGridSpec(n_pitch_rates=16, roll_step=0.125, roll_rate_step=0.25, step_angle_min=0.2,
                           step_angle_max=0.8, step_angle_step=0.1, step_roll_step=0.125, torque_step=0.5)
MEDIUM_GRID = RollGridSpec(n_pitch_rates=21, roll_step=0.0625, roll_rate_step=0.125, step_angle_step=0.1,
                           step_roll_step=0.1, torque_step=0.5)


BOX_TOL = 1e-9


def left_box(next_state, p: RollParams = RollParams()):
    """True where a next TOP state (..., 3) is outside the roll box (nan: not a TOP, False)."""
    with np.errstate(invalid="ignore"):
        return ((np.abs(next_state[..., 1]) > p.max_roll + BOX_TOL)
                | (np.abs(next_state[..., 2]) > p.max_roll_rate + BOX_TOL))


def _check_axes(p: RollParams, grid: RollGridSpec):
    s, r, t = grid.action_axes(p)
    if not (s[0] > 0 and s[-1] < p.max_step_angle and np.all(np.abs(r) <= p.max_step_roll + 1e-12)
            and np.all(np.abs(t) <= p.max_ankle_torque + 1e-12)):
        raise ValueError(f"action grid outside the model's ranges: step angles in (0, {p.max_step_angle}), "
                         f"|step roll| <= {p.max_step_roll}, |torque| <= {p.max_ankle_torque}")
    return s, r, t


def _groups_job(args):
    w, ph, rh, tq, s, r, p, dtype = args
    res = roll.step_groups(w, ph, rh, tq, s, r, p, dtype=dtype)
    return tuple(res), dict(roll.PROFILE)


def _run_groups(w, ph, rh, tq, s, r, p, dtype, workers):
    """step_groups over (G,) groups, split into ``workers`` processes; returns (arrays, profile)."""
    G = w.size
    if workers <= 1 or G < 64:
        roll.reset_profile()
        res = roll.step_groups(w, ph, rh, tq, s, r, p, dtype=dtype)
        return tuple(res), dict(roll.PROFILE)
    bounds = np.linspace(0, G, workers + 1).astype(int)
    jobs = [(w[a:b], ph[a:b], rh[a:b], tq[a:b], s, r, p, dtype) for a, b in zip(bounds[:-1], bounds[1:])]
    import multiprocessing as mp
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("fork")) as ex:
        parts = list(ex.map(_groups_job, jobs))
    arrays = tuple(np.concatenate([pt[0][k] for pt in parts]) for k in range(5))
    prof = {k: sum(pt[1][k] for pt in parts) for k in parts[0][1]}
    return arrays, prof


def default_workers() -> int:
    return max(1, min(2, os.cpu_count() or 1))


def build_roll_table(params: RollParams = RollParams(), grid: RollGridSpec = RollGridSpec(),
                     dtype=np.float32, use_mirror: bool = True, workers: int | None = None) -> TransitionTable:
    """Transition table over the state grid x action set by the fast path (see the module doc).

    Actions are the tensor product (step_angle, step_roll, ankle_torque) in C
    order.  The table carries ``profile`` (seconds per phase, trajectories).
    """
    sg = grid.state_grid(params)
    s_ax, r_ax, t_ax = _check_axes(params, grid)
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
    mesh = np.meshgrid(s_ax, r_ax, t_ax, indexing="ij")
    actions = np.stack([m.ravel() for m in mesh], axis=-1)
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
    from walker_sim.roll_simulator import RollSimulator
    sg = grid.state_grid(params)
    s_ax, r_ax, t_ax = _check_axes(params, grid)
    states = sg.points()
    mesh = np.meshgrid(s_ax, r_ax, t_ax, indexing="ij")
    actions = np.stack([m.ravel() for m in mesh], axis=-1)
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
class RollProblem:
    """The 3D walker with roll and the cost of equation (4)."""

    params: RollParams = RollParams()
    grid: RollGridSpec = RollGridSpec()
    weights: costs.CostWeights = costs.CostWeights()
    model: str = MODEL
    state_names: tuple = STATE_NAMES
    action_names: tuple = ACTION_NAMES

    def build_table(self, dtype=np.float32, workers: int | None = None) -> TransitionTable:
        return build_roll_table(self.params, self.grid, dtype=dtype, workers=workers)

    def cost_terms(self, table: TransitionTable) -> dict:
        """Named, unweighted terms of eq. (4) for every (state, action)."""
        phi = table.actions[None, :, 0]
        phr = table.actions[None, :, 1]
        tau = table.actions[None, :, 2]
        t = table.step_time
        with np.errstate(invalid="ignore", divide="ignore"):
            return {"torque": np.broadcast_to(costs.torque_term(tau), t.shape),
                    "swing": costs.swing_term(phi, t) + costs.swing_term(phr, t),
                    "speed": costs.step_speed(phi, t, self.params.leg_length)}

    def cost(self, terms: dict, v: float):
        w = self.weights
        return (w.torque * terms["torque"] + w.swing * terms["swing"]
                + w.velocity * np.square(terms["speed"] - v))

    def cost_from_actions(self, phi, phr, tau, step_time, v: float):
        with np.errstate(invalid="ignore", divide="ignore"):
            terms = {"torque": costs.torque_term(tau),
                     "swing": costs.swing_term(phi, step_time) + costs.swing_term(phr, step_time),
                     "speed": costs.step_speed(phi, step_time, self.params.leg_length)}
        return self.cost(terms, v)

    def weights_dict(self) -> dict:
        w = self.weights
        return {"torque": w.torque, "swing": w.swing, "velocity": w.velocity}

    def metadata(self, options: SolverOptions) -> dict:
        return {"params": self.params.to_dict(), "weights": self.weights_dict(),
                "discount": options.discount, "grid": self.grid.to_dict(), "fail_cost": options.fail_cost,
                "cost": "eq. (4): 10 tau^2 + (phi/T^2)^2 + 10 (2 l sin(phi/2)/T - v)^2 + (phi_roll/T^2)^2",
                "stance_convention": "world frame, + roll and + step_roll = right; the same table serves "
                                     "either stance leg (mirror symmetry, see docs/roll_model.md)"}


# --- closed loop ---------------------------------------------------------------

def clip_action(phi, phr, tau, p: RollParams = RollParams()) -> tuple:
    return (min(max(float(phi), 1e-9), p.max_step_angle - 1e-9),
            min(max(float(phr), -p.max_step_roll), p.max_step_roll),
            min(max(float(tau), -p.max_ankle_torque), p.max_ankle_torque))


def policy_actions(policy, x, p: RollParams = RollParams()):
    """(step_angle, step_roll, ankle_torque) arrays at states x (n, 3), clipped to the limits."""
    a = policy.lookup(np.atleast_2d(x))
    phi = np.clip(a["step_angle"], 1e-9, p.max_step_angle - 1e-9)
    phr = np.clip(a["step_roll"], -p.max_step_roll, p.max_step_roll)
    tau = np.clip(a["ankle_torque"], -p.max_ankle_torque, p.max_ankle_torque)
    return phi, phr, tau


def return_map(policy, x, p: RollParams = RollParams()):
    """One closed-loop step of ``policy`` from TOP states x (n, 3): (next (n, 3), RollStepResult)."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    xs = np.column_stack([np.clip(x[:, 0], 0.0, p.max_pitch_rate), np.clip(x[:, 1], -p.max_roll, p.max_roll),
                          np.clip(x[:, 2], -p.max_roll_rate, p.max_roll_rate)])
    phi, phr, tau = policy_actions(policy, xs, p)
    r = roll._diag_groups(np.column_stack([xs, tau]), phi, phr, p, np.float64, 200_000)
    res = roll.RollStepResult(*r)
    return np.column_stack([res.next_pitch_rate, res.next_roll, res.next_roll_rate]), res


def equilibrium(policy, p: RollParams = RollParams(), guess: float = 0.8, tol: float = 1e-9) -> dict:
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
    for _ in range(8):   # settle on the attractor first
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
    from walker_sim.roll_simulator import RollSimulator
    sim = RollSimulator(params, pitch_rate, roll_angle, roll_rate)
    rows = []

    def answer(t):
        x = np.array([sim.last_top_rate, *sim.last_top_roll])
        phi, phr, tau = (float(a[0]) for a in policy_actions(policy, x[None], params))
        phi, phr, tau = clip_action(phi, phr, tau, params)
        sim.set_action(phi, tau, phr)
        rows.append((t, x[0], x[1], x[2], phi, phr, tau, sim.hip_state().hip_y))

    answer(0.0)
    while len(rows) < n_steps + 1 and not sim.fallen and sim.time < max_time:
        for ev in sim.advance():
            if ev.kind == "top":
                answer(ev.time)
    cols = [np.asarray(c, dtype=float) for c in zip(*rows)]
    return RollRun(*cols, fell=sim.fallen, fall_reason=sim.fall_reason)


def recovery_set(policy, pitch_rate: float, rolls, roll_rates, n_steps: int = 30,
                 params: RollParams = RollParams(), tol_roll: float = 0.02, tol_rate: float = 0.05):
    """Which initial (roll, roll rate) at TOP pitch rate ``pitch_rate`` recover under ``policy``.

    Recovered: no fall in ``n_steps`` steps, |roll| and |roll rate| stay inside
    the state box, and the last 5 TOPs have |roll| < tol_roll, |rate| < tol_rate.
    Returns a dict of arrays over the (roll, roll_rate) grid plus per-start
    peaks and the final pitch rates.
    """
    rolls = np.asarray(rolls, dtype=float)
    rates = np.asarray(roll_rates, dtype=float)
    ok = np.zeros((rolls.size, rates.size), dtype=bool)
    peak_roll = np.full(ok.shape, np.nan)
    final_w = np.full(ok.shape, np.nan)
    final_roll = np.full(ok.shape, np.nan)
    reasons = np.full(ok.shape, "", dtype=object)
    for i, r0 in enumerate(rolls):
        for j, rr0 in enumerate(rates):
            run = run_roll(policy, pitch_rate, r0, rr0, n_steps, params)
            peak_roll[i, j] = np.max(np.abs(run.roll))
            final_w[i, j] = run.pitch_rate[-1]
            final_roll[i, j] = run.roll[-1]
            reasons[i, j] = run.fall_reason
            tail = slice(-5, None)
            ok[i, j] = (not run.fell and run.roll.size >= n_steps
                        and np.all(np.abs(run.roll) <= params.max_roll + 1e-9)
                        and np.all(np.abs(run.roll_rate) <= params.max_roll_rate + 1e-9)
                        and np.all(np.abs(run.roll[tail]) < tol_roll)
                        and np.all(np.abs(run.roll_rate[tail]) < tol_rate))
    return {"rolls": rolls, "roll_rates": rates, "recovered": ok, "peak_roll": peak_roll,
            "final_pitch_rate": final_w, "final_roll": final_roll, "fall_reasons": reasons}


# --- analysis of the lateral placement law (the paper's claims) ----------------

def slice_at_pitch_rate(policy, pitch_rate: float, n: int = 41):
    """step_roll over (roll, roll rate) at a fixed pitch rate: (rolls, rates, table (n_roll, n_rate))."""
    ax = policy.state_axes
    rolls = np.linspace(ax[1][0], ax[1][-1], n)
    rates = np.linspace(ax[2][0], ax[2][-1], n)
    R, RR = np.meshgrid(rolls, rates, indexing="ij")
    pts = np.stack([np.full(R.size, pitch_rate), R.ravel(), RR.ravel()], axis=-1)
    return rolls, rates, policy.lookup(pts)["step_roll"].reshape(R.shape)


def plane_fit(policy, pitch_rate: float):
    """Least-squares plane step_roll = k_roll roll + k_rate roll_rate + c on the grid nodes of the slice.

    Uses the table's own nodes at the nearest tabulated pitch rate when it is
    on the grid, else the interpolated slice at the nodes.  Returns
    {k_roll, k_rate, c, r2}.
    """
    ax = policy.state_axes
    R, RR = np.meshgrid(ax[1], ax[2], indexing="ij")
    pts = np.stack([np.full(R.size, pitch_rate), R.ravel(), RR.ravel()], axis=-1)
    y = policy.lookup(pts)["step_roll"]
    X = np.column_stack([R.ravel(), RR.ravel(), np.ones(R.size)])
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    res = y - X @ coef
    ss_tot = np.sum((y - y.mean()) ** 2)
    r2 = float(1.0 - np.sum(res ** 2) / ss_tot) if ss_tot > 0 else float("nan")
    return {"k_roll": float(coef[0]), "k_rate": float(coef[1]), "c": float(coef[2]), "r2": r2}


def gain_vs_pitch_rate(policy, pitch_rates=None):
    """Slope of step_roll against roll rate at roll = 0, per pitch rate (a line fit over the rate axis).

    Returns {pitch_rate: [...], k_rate: [...], r2: [...]} (rad per rad/s).
    """
    ax = policy.state_axes
    ws = ax[0][(ax[0] > 0.15) & (ax[0] <= 2.5)] if pitch_rates is None else np.asarray(pitch_rates, float)
    rates = ax[2]
    ks, r2s = [], []
    for w in ws:
        pts = np.stack([np.full(rates.size, w), np.zeros(rates.size), rates], axis=-1)
        y = policy.lookup(pts)["step_roll"]
        X = np.column_stack([rates, np.ones(rates.size)])
        coef, *_ = np.linalg.lstsq(X, y, rcond=None)
        res = y - X @ coef
        ss = np.sum((y - y.mean()) ** 2)
        ks.append(float(coef[0]))
        r2s.append(float(1 - np.sum(res ** 2) / ss) if ss > 0 else float("nan"))
    return {"pitch_rate": [float(w) for w in ws], "k_rate": ks, "r2": r2s}


def alpha_check(p: RollParams = RollParams(), roll0: float = 0.05, horizon: float = 3.0) -> dict:
    """Which alpha gives the no-effort direction: start upright in pitch at (roll0, -alpha roll0).

    Integrates the stance dynamics (pitch held at TOP with zero pitch rate and
    torque) for each candidate alpha and reports the smallest |roll| reached
    and the final |roll|: the right alpha returns to vertical (roll -> 0).
    Also the eigenvalues of the linearised roll dynamics.
    """
    k = p.mass * p.gravity * p.leg_length / p.inertia
    out = {"linearised_eigenvalues": [-np.sqrt(k), np.sqrt(k)], "candidates": {}}
    for name, a in (("m*l*g/I (as printed)", k), ("sqrt(m*l*g/I)", np.sqrt(k))):
        th, ph, om, rh = (np.zeros(1), np.array([roll0]), np.zeros(1), np.array([-a * roll0]))
        ath, aph = roll._accel(np.sin(th), np.cos(th), np.sin(ph), np.cos(ph), om, rh, 0.0, p)
        n = int(horizon / p.dt)
        mn, t_min = abs(roll0), 0.0
        for i in range(n):
            th, ph, om, rh, ath, aph = roll._rk4(th, ph, om, rh, ath, aph, 0.0, p.dt, p)
            if abs(ph[0]) < mn:
                mn, t_min = abs(ph[0]), (i + 1) * p.dt
            if abs(ph[0]) > 1.0:
                break
        out["candidates"][name] = {"alpha": float(a), "min_abs_roll": float(mn), "t_min": t_min,
                                   "final_roll": float(ph[0]), "crossed_vertical": bool(np.sign(ph[0]) != np.sign(roll0))}
    return out


# --- design --------------------------------------------------------------------

_SOLVE_CTX: dict = {}   # the table and costs, inherited by forked solver processes


def _solve_job(v):
    table, problem, terms, options = _SOLVE_CTX["args"]
    t = time.perf_counter()
    values, pi, iterations = solve(table, problem.cost(terms, v), options)
    return values, pi, int(iterations), time.perf_counter() - t


def _solve_all(table, problem, terms, vs, options, workers):
    """One DP solve per v; in ``workers`` forked processes sharing the table (copy on write)."""
    _SOLVE_CTX["args"] = (table, problem, terms, options)
    try:
        if workers <= 1 or len(vs) < 2 or options.callback is not None:
            return [_solve_job(v) for v in vs]
        import multiprocessing as mp
        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("fork")) as ex:
            return list(ex.map(_solve_job, vs))
    finally:
        _SOLVE_CTX.clear()


def design_roll_library(problem: RollProblem = RollProblem(), velocities=ROLL_VELOCITIES, out_dir=None,
                        options: SolverOptions = SolverOptions(), table: TransitionTable = None,
                        progress: bool = False, workers: int | None = None):
    """Build (or reuse) the table, solve every v, compute the equilibria, optionally save.

    Returns (policies, timings) with ``table_seconds``, ``solve_seconds`` (per
    v), ``iterations``, ``equilibrium_seconds`` and the table's ``profile``.
    """
    t0 = time.perf_counter()
    if table is None:
        table = problem.build_table(workers=workers)
    timings = {"table_seconds": time.perf_counter() - t0, "solve_seconds": [], "iterations": [],
               "equilibrium_seconds": [], "profile": getattr(table, "profile", {})}
    terms = problem.cost_terms(table)
    vs = list(velocities)
    meta = problem.metadata(options)
    policies = []
    rows = np.arange(table.n_states)
    sg = table.state_grid
    t = time.perf_counter()
    solved = _solve_all(table, problem, terms, vs, options, default_workers() if workers is None else workers)
    timings["solves_wall_seconds"] = time.perf_counter() - t
    it = zip(vs, solved)
    if progress:
        from tqdm import tqdm
        it = tqdm(list(it), desc="equilibria roll", unit="policy")
    for v, (values, pi, iterations, seconds) in it:
        timings["solve_seconds"].append(seconds)
        timings["iterations"].append(int(iterations))
        acts = table.actions[pi]
        ok = ~table.failed[rows, pi]
        m = dict(meta, solver={"method": options.method, "iterations": int(iterations)},
                 failed_states=int(np.sum(~ok)),
                 box_rule="a next TOP state with |roll| > max_roll or |roll rate| > max_roll_rate is a failure")
        pol = PolicyTable(model=problem.model, v=float(v), state_names=problem.state_names,
                          state_axes=sg.axes, action_names=problem.action_names,
                          actions={nm: acts[:, i] for i, nm in enumerate(problem.action_names)},
                          value=values, metadata=m)
        t = time.perf_counter()
        eq = equilibrium(pol, problem.params)
        eq.pop("jacobian")
        pol.metadata["equilibrium"] = eq
        timings["equilibrium_seconds"].append(time.perf_counter() - t)
        policies.append(pol)
    if out_dir is not None:
        save_library(policies, out_dir)
    return policies, timings


def save_library(policies, out_dir) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    saved = [(p, p.save(out / policy_filename(p.v))) for p in policies]
    return write_index(out, saved)


def fig7_policy(library, pitch_rate: float = FIG7_PITCH_RATE):
    """The library policy whose equilibrium TOP pitch rate is closest to ``pitch_rate``."""
    return min(library.policies, key=lambda p: abs(p.equilibrium["top_pitch_rate"] - pitch_rate))
