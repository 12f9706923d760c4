"""DP problem, equilibria and closed loop of the walker with a torso (paper Section V).

State at TOP: (pitch_rate, torso_angle); the torso rate at TOP is dropped,
as in the paper (the PD servo has nearly settled by then; how nearly is
measured by :func:`servo_tracking`).  Actions: step_angle, ankle_torque,
torso_target.  Cost: equation (5),

    c = 10 tau^2 + (phi / T^2)^2 + 10 (2 l sin(phi/2) / T - v)^2 + 100 psi_d^2.

Two variants share one model and one transition table:

* ``torso``: the torso target is an action on its grid;
* ``torso-vertical``: the torso held vertical (target fixed at 0), the
  comparison of the paper's Fig. 10.  Its table is the psi_d = 0 slice of
  the torso table (no extra physics to integrate).

The policies use the planar file format (:mod:`walker_dp_controller.policy`)
with a 2-D state grid.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from walker_sim import walkers
from walker_sim.models import torso
from walker_sim.models.torso import TorsoParams
from ..closed_loop import ClosedLoopRun, Loop
from ..dp import costs
from ..dp.grid import Grid, tensor_product
from ..dp.parallel import default_workers, fork_map
from ..dp.solver import TransitionTable
from .base import (PAPER_VELOCITIES, STEP_COLUMN, TIME_SPEED_COLUMNS, TORQUE_COLUMN, V_COLUMNS, Problem,
                   clip_actions, format_rows, planar_row, step_json)
from .base import axis as _axis

# Design velocities: the paper's 15, and higher ones that show the speed limit.
VELOCITIES = tuple(PAPER_VELOCITIES) + (15.0, 20.0)

STATE_NAMES = walkers.get("torso").state_names      # the step-map contract, from the registry
ACTION_NAMES = walkers.get("torso").action_names
VARIANTS = walkers.walkers_of_body("torso")          # ('torso', 'torso-vertical')
ANALYSIS = "walker_dp_controller.analysis.torso"
# The paper's Section V claims, for the report beside ours.
PAPER_MAX_TOP_RATE = {"torso": 2.3, "torso-vertical": 2.0}


@dataclass(frozen=True)
class TorsoGridSpec:
    """Resolution of the torso DP (defaults: the shipped policies).

    State grid: ``n_pitch_rates`` over [0, 3] rad/s times torso angles
    ``torso_lo..torso_hi`` in steps of ``torso_state_step``.  Actions: step
    angles ``step_angle_min..step_angle_max`` (step ``step_angle_step``),
    torques -1..1 N m (step ``torque_step``), torso targets
    ``torso_lo..torso_hi`` (step ``torso_target_step``).  Then the
    coarse-to-fine action search (:mod:`walker_dp_controller.dp.refine`):
    ``refine_levels`` step halvings of up to ``refine_rounds`` rounds each,
    from ``refine_starts`` starts per state.
    """

    n_pitch_rates: int = 121
    torso_lo: float = -0.2
    torso_hi: float = 0.5
    torso_state_step: float = 0.1
    torso_target_step: float = 0.1
    step_angle_min: float = 0.2
    step_angle_max: float = 0.98
    step_angle_step: float = 0.04
    torque_step: float = 0.2
    refine_levels: int = 3
    refine_rounds: int = 4
    refine_starts: int = 2

    #: state/action name -> the field setting its resolution (``walker_dp solve --refine``); the torso
    #: angle and target axes share the range torso_lo..torso_hi
    axis_fields = {"pitch_rate": "n_pitch_rates", "torso_angle": "torso_state_step",
                   "step_angle": "step_angle_step", "ankle_torque": "torque_step",
                   "torso_target": "torso_target_step"}

    def state_grid(self, p: TorsoParams) -> Grid:
        return Grid([np.linspace(0.0, p.max_pitch_rate, self.n_pitch_rates),
                     _axis(self.torso_lo, self.torso_hi, self.torso_state_step)])

    def action_axes(self, p: TorsoParams, vertical: bool = False):
        phi = _axis(self.step_angle_min, self.step_angle_max, self.step_angle_step)
        tau = _axis(-p.max_ankle_torque, p.max_ankle_torque, self.torque_step)
        psid = np.array([0.0]) if vertical else _axis(self.torso_lo, self.torso_hi, self.torso_target_step)
        return phi, tau, psid

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _groups_job(ctx, bounds):
    """step_groups over the groups ``bounds`` = (lo, hi) of a table build: (arrays, profile)."""
    w, ps, tq, pd, phi, params, dtype, chunk = ctx
    lo, hi = bounds
    torso.reset_profile()
    res = torso.step_groups(w[lo:hi], ps[lo:hi], tq[lo:hi], pd[lo:hi], phi, params, dtype=dtype, chunk=chunk)
    return tuple(res), dict(torso.PROFILE)


def build_torso_table(params: TorsoParams, grid: TorsoGridSpec, vertical: bool = False,
                      dtype=np.float32, chunk: int = 100_000, progress=None,
                      workers: int | None = None) -> TransitionTable:
    """Transition table over the state grid x action set, by the vectorised step map.

    One phase-1 integration per (state, torque, target) serves every step
    angle.  The (state, torque, target) groups are split over ``workers``
    forked processes (default :func:`~walker_dp_controller.dp.parallel.default_workers`);
    the result does not depend on the split (tested).  Actions are ordered
    as the tensor product (step angle, torque, target), C order, as
    :func:`walker_dp_controller.dp.solver.build_table`.  ``torso.PROFILE``
    gets the workers' phase times summed.
    """
    sg = grid.state_grid(params)
    phi, tau, psid = grid.action_axes(params, vertical)
    if not (phi[0] > 0 and phi[-1] < params.max_step_angle and np.all(np.abs(tau) <= params.max_ankle_torque)
            and np.all(np.abs(psid) <= params.max_torso_angle)):
        raise ValueError(f"action grid outside the model's ranges: step angles in (0, {params.max_step_angle}), "
                         f"|torque| <= {params.max_ankle_torque}, |torso target| <= {params.max_torso_angle}")
    states = sg.points()
    S, F, NT, NP = states.shape[0], phi.size, tau.size, psid.size
    # groups: (state, torque, target); C order s, t, d
    gs = np.repeat(np.arange(S), NT * NP)
    gt = np.tile(np.repeat(np.arange(NT), NP), S)
    gd = np.tile(np.arange(NP), S * NT)
    G = gs.size
    n_jobs = max(1, default_workers() if workers is None else workers)
    cuts = np.linspace(0, G, n_jobs + 1).astype(int)
    parts = fork_map(_groups_job, list(zip(cuts[:-1], cuts[1:])),
                     (states[gs, 0], states[gs, 1], tau[gt], psid[gd], phi, params, dtype, chunk), n_jobs)
    res = torso.TorsoStepResult(*(np.concatenate([pt[0][k] for pt in parts]) for k in range(len(parts[0][0]))))
    torso.reset_profile()
    for pt in parts:
        for key, val in pt[1].items():
            torso.PROFILE[key] += val

    def to_sa(a):  # (S*NT*NP, F) -> (S, A) with A in C order (phi, tau, psid)
        return a.reshape(S, NT, NP, F).transpose(0, 3, 1, 2).reshape(S, F * NT * NP)

    actions = tensor_product((phi, tau, psid))
    reason = to_sa(res.reason)
    next_state = np.stack([to_sa(res.next_pitch_rate), to_sa(res.next_torso_angle)], axis=-1)
    failed = reason != 0
    # a TOP torso angle outside the tabulated range is clamped by the lookup;
    # keep the TOP torso rate for the servo-tracking report
    table = TransitionTable(sg, ACTION_NAMES, (phi, tau, psid), actions, next_state,
                            to_sa(res.step_time), failed, reason)
    table.torso_rate = to_sa(res.next_torso_rate)
    return table


def restrict_table(table: TransitionTable, torso_target: float = 0.0) -> TransitionTable:
    """The sub-table whose actions hold the torso target at ``torso_target`` (the vertical set)."""
    sel = np.nonzero(np.abs(table.actions[:, 2] - torso_target) < 1e-12)[0]
    if sel.size == 0:
        raise ValueError(f"torso target {torso_target} is not on the table's target axis")
    phi, tau, _ = table.action_axes
    sub = TransitionTable(table.state_grid, table.action_names, (phi, tau, np.array([torso_target])),
                          table.actions[sel], table.next_state[:, sel], table.step_time[:, sel],
                          table.failed[:, sel], table.reason[:, sel],
                          index=table.index[:, sel], weight=table.weight[:, sel])
    if hasattr(table, "torso_rate"):
        sub.torso_rate = table.torso_rate[:, sel]
    return sub


@dataclass(frozen=True)
class TorsoProblem(Problem):
    """The walker with a torso and the cost of equation (5)."""

    params: TorsoParams = TorsoParams()
    grid: TorsoGridSpec = TorsoGridSpec()
    weights: costs.CostWeights = costs.CostWeights()
    vertical: bool = False
    state_names: tuple = STATE_NAMES
    action_names: tuple = ACTION_NAMES

    notes = {"state_note": "torso rate at TOP dropped from the state (assumed 0)"}
    uses_torso_weight = True

    @property
    def model(self) -> str:
        return "torso-vertical" if self.vertical else "torso"

    def build_table(self, dtype=np.float32) -> TransitionTable:
        return build_torso_table(self.params, self.grid, self.vertical, dtype=dtype)

    def prepare_table(self, table):
        """The vertical set solves on the torso table's zero-target slice."""
        if self.vertical and table.action_axes[2].size > 1:
            return restrict_table(table, 0.0)
        return table

    def solve_workers(self) -> int:
        return default_workers()

    def local_search(self) -> tuple:
        """The rounds' steps from the grid spec; the bounds are the spec's (the step-angle axis may stop
        short of ``step_angle_max``), the vertical set holds the torso target at 0."""
        g, p, held = self.grid, self.params, self.vertical
        return ((g.step_angle_step, g.torque_step, 0.0 if held else g.torso_target_step),
                (g.step_angle_min, -p.max_ankle_torque, 0.0 if held else g.torso_lo),
                (g.step_angle_max, p.max_ankle_torque, 0.0 if held else g.torso_hi))

    def equilibria(self, policies, table, solved) -> list:
        """All policies' fixed points at once, started from the table-interpolated closed loops."""
        return equilibria(policies, self.params, guesses=table_guesses(table, [pi for _, pi in solved]))

    def equilibrium(self, policy) -> dict:
        return equilibria([policy], self.params)[0]

    def fixed_point(self, eq: dict) -> tuple:
        """(x*, u*): the TOP state (pitch rate, torso angle) and the actions (the target is ``torso_angle``)."""
        return (np.array([eq["top_pitch_rate"], eq["top_torso_state"]]),
                np.array([eq["step_angle"], eq["ankle_torque"], eq["torso_angle"]]))

    def action_ranges(self) -> tuple:
        """The action grid's ranges; the vertical set holds the torso target at 0."""
        return tuple((float(np.min(a)), float(np.max(a))) for a in self.grid.action_axes(self.params, self.vertical))

    def refinable_axes(self) -> tuple:
        """The grid's axes; the vertical set holds the torso target at 0 (no torso_target axis to refine)."""
        names = tuple(self.grid.axis_fields)
        return tuple(n for n in names if n != "torso_target") if self.vertical else names

    def equilibrium_near(self, policy, guess: dict) -> dict:
        """The fixed point from ``guess``'s TOP state (two closed-loop steps, then Newton)."""
        return equilibria([policy], self.params, guesses=[self.fixed_point(guess)[0]], n_iterate=2)[0]


def problem(name: str = "torso", **kwargs) -> TorsoProblem:
    """The torso problem of ``name``: ``torso`` or ``torso-vertical`` (torso target held at 0)."""
    if name not in VARIANTS:
        raise ValueError(f"unknown torso model {name!r}; choose one of {VARIANTS}")
    return TorsoProblem(vertical=(name == "torso-vertical"), **kwargs)


# --- closed-loop return map and equilibrium -----------------------------------

def _lookup_many(policies, x, params: TorsoParams = TorsoParams()):
    """Actions of policy i at state x[i] (x: (n, 2)) -> (phi, tau, psid) arrays, clipped to the limits."""
    return np.array([clip_action(pol.action(*xi), params) for pol, xi in zip(policies, x)]).reshape(-1, 3).T


def return_map(policies, x, params: TorsoParams = TorsoParams(), torso_rate=None):
    """One closed-loop step for each (policy, state): x (n, 2) -> (TorsoStepResult, actions)."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    phi, tau, psid = _lookup_many(policies, x, params)
    nu = 0.0 if torso_rate is None else torso_rate
    r = torso.step_map(x[:, 0], x[:, 1], phi, tau, psid, params, torso_rate=nu)
    return r, (phi, tau, psid)


def equilibria(policies, params: TorsoParams = TorsoParams(), guesses=None, n_newton: int = 12,
               n_iterate: int = 6, tol: float = 1e-9) -> list:
    """Fixed points of the 2-D return maps of several policies, solved together.

    ``guesses`` (n, 2) start the search (default: 30 steps of each policy's
    closed loop from standing on the table-interpolated map, when tables are
    attached, else from (0.8, 0)).  A few true closed-loop steps move the
    guess onto the attractor, then Newton's method with a finite-difference
    Jacobian (all policies in one vectorised step-map call) converges to the
    fixed point.  Returns one dict per policy with the planar keys plus
    ``torso_angle`` (the torso target at the equilibrium), ``torso_top_angle``
    and ``torso_top_rate`` (servo tracking at TOP), the Jacobian's spectral
    radius ``spectral_radius``, ``stable``, and ``limit_cycle_amplitude`` (the
    range of the TOP pitch rate on the cycle the walker settles on around an
    unstable fixed point; 0 when stable, as in the planar equilibria).
    """
    n = len(policies)
    x = np.tile([0.8, 0.0], (n, 1)) if guesses is None else np.array(guesses, dtype=float)
    lo = np.array([0.0, -params.max_torso_angle])
    hi = np.array([params.max_pitch_rate, params.max_torso_angle])
    for _ in range(n_iterate):
        r, _ = return_map(policies, x, params)
        x = np.where(r.fell[:, None], x, np.stack([r.next_pitch_rate, r.next_torso_angle], axis=1))
    h = 1e-6
    resid = np.full(n, np.inf)
    J = np.tile(np.eye(2), (n, 1, 1))
    for _ in range(n_newton):
        pts = np.concatenate([x, x + [h, 0.0], x + [0.0, h]])
        r, _ = return_map(list(policies) * 3, pts, params)
        F = np.stack([r.next_pitch_rate, r.next_torso_angle], axis=1).reshape(3, n, 2)
        g0 = F[0] - x
        J = np.stack([(F[1] - F[0]) / h, (F[2] - F[0]) / h], axis=2)  # dF/dx (n, 2, 2)
        resid = np.max(np.abs(g0), axis=1)
        if np.all(resid < tol):
            break
        A = J - np.eye(2)
        step = np.linalg.solve(np.where(np.isfinite(A), A, np.eye(2)),
                               np.where(np.isfinite(g0), -g0, 0.0)[..., None])[..., 0]
        step = np.clip(step, -0.2, 0.2)
        x = np.clip(np.where(np.isfinite(step), x + step, x), lo, hi)
    r, acts = return_map(policies, x, params)
    # where the fixed point is unstable the walker settles on a cycle around it:
    # its amplitude in TOP pitch rate (0 where stable), from 40 closed-loop steps
    rhos = np.array([np.max(np.abs(np.linalg.eigvals(J[i]))) if np.all(np.isfinite(J[i])) else np.nan
                     for i in range(n)])
    amplitude = np.zeros(n)
    unstable = np.nonzero(~(rhos < 1.0))[0]
    if unstable.size:
        sub = [policies[i] for i in unstable]
        y = x[unstable] + [1e-3, 0.0]
        trail = []
        for _ in range(40):
            ry, _ = return_map(sub, y, params)
            y = np.where(ry.fell[:, None], y, np.stack([ry.next_pitch_rate, ry.next_torso_angle], axis=1))
            trail.append(y[:, 0])
        amplitude[unstable] = np.ptp(np.array(trail[-10:]), axis=0)
    out = []
    for i, pol in enumerate(policies):
        phi, tau, psid = (float(a[i]) for a in acts)
        T = float(r.step_time[i])
        rho = float(rhos[i])
        out.append({"top_pitch_rate": float(x[i, 0]), "top_torso_state": float(x[i, 1]),
                    "step_angle": phi, "ankle_torque": tau, "torso_angle": psid, "step_time": T,
                    "forward_speed": float(costs.step_speed(phi, T, params.leg_length)),
                    "torso_top_angle": float(r.next_torso_angle[i]),
                    "torso_top_rate": float(r.next_torso_rate[i]),
                    "residual": float(resid[i]), "spectral_radius": rho,
                    "stable": bool(rho < 1.0), "limit_cycle_amplitude": float(amplitude[i]),
                    "converged": bool(resid[i] < 1e-6)})
    return out


def table_guesses(table, policy_indices, n_steps: int = 40):
    """Starting points: iterate each policy's table-interpolated map from standing (0, 0)."""
    rows, grid = np.arange(table.n_states), table.state_grid
    guesses = []
    for pi in policy_indices:
        # the grid-interpolated return map of the solved table (a failed step stays put)
        nxt = np.where(table.failed[rows, pi][:, None], grid.points(), table.next_state[rows, pi])
        x, trail = np.array([0.0, 0.0]), []
        for _ in range(n_steps):
            x = np.array([grid.interpolate(nxt[:, d], x[None, :])[0] for d in range(2)])
            trail.append(x)
        guesses.append(np.mean(trail[-6:], axis=0))
    return np.array(guesses)


# --- servo tracking at TOP -----------------------------------------------------

def servo_tracking(table: TransitionTable) -> dict:
    """How well the servo reaches its target by TOP, over every successful transition.

    Returns percentiles of |psi(TOP) - psi_d| (rad) and |psi'(TOP)| (rad/s).
    """
    ok = ~table.failed
    err = np.abs(table.next_state[..., 1] - table.actions[None, :, 2])[ok]
    rate = np.abs(table.torso_rate[ok]) if hasattr(table, "torso_rate") else np.array([np.nan])
    q = [50, 90, 99, 100]
    return {"angle_error_pct": dict(zip(map(str, q), np.percentile(err, q).tolist())),
            "rate_pct": dict(zip(map(str, q), np.percentile(rate, q).tolist())),
            "n": int(ok.sum())}


# --- offline closed loop (Figs. 9 and 11) --------------------------------------

# Fig. 9: the pattern of Fig. 6 with a longer window (the torso walker's steps
# are longer); Fig. 11: large velocity changes.
FIG9_SCHEDULE = (2.5, 1.0, 5.0, 0.75, 10.0, 2.5)
FIG9_HOLD = 8.0
FIG11_SCHEDULE = (0.5, 10.0, 0.5, 10.0, 0.5)
FIG11_HOLD = 8.0


@dataclass
class TorsoClosedLoopRun(ClosedLoopRun):
    """ClosedLoopRun plus the torso: per TOP and a 10 ms trace of the torso angle."""

    torso_target: np.ndarray = None       # rad, action taken at this TOP
    desired_torso: np.ndarray = None      # rad, torso target at the active policy's equilibrium
    top_torso_angle: np.ndarray = None    # rad, torso angle at this TOP
    top_torso_rate: np.ndarray = None     # rad/s, torso rate at this TOP (dropped by the DP)
    trace_time: np.ndarray = None         # s
    trace_torso: np.ndarray = None        # rad, actual torso angle
    trace_target: np.ndarray = None       # rad, torso target in force


def clip_action(action, params: TorsoParams = TorsoParams()) -> tuple:
    """Actions (step_angle, ankle_torque, torso_target) looked up by interpolation, clipped to the limits.

    Bilinear weights sum to 1 only to rounding, so a lookup between nodes that
    all hold a limit (1 N m) can exceed it by one ulp, which the simulator
    refuses.
    """
    return clip_actions(ACTION_NAMES, action, params)


#: At each TOP the active policy is looked up at (TOP pitch rate, TOP torso
#: angle); the torso rate at TOP is ignored, as in the DP's state.
CLOSED_LOOP = Loop(
    "torso",
    observe=lambda sim, x: (x, sim.psi, sim.nu),
    act=lambda pol, obs, p: clip_action(pol.action(obs[0], obs[1]), p),
    run_cls=TorsoClosedLoopRun,
    extras=lambda pol, obs, a: (a[2], pol.equilibrium["torso_angle"], obs[1], obs[2]),
    extra_names=("torso_target", "desired_torso", "top_torso_angle", "top_torso_rate"),
    trace=lambda sim: (sim.time, sim.psi, sim.torso_target),
    trace_names=("trace_time", "trace_torso", "trace_target"),
    json_tops=lambda run: {"torso_target": run.torso_target.tolist(), "torso_angle": run.top_torso_angle.tolist()})


# --- walker_dp hooks -----------------------------------------------------------

def stepmap_json(state: dict, action: dict, params=None) -> dict:
    """One TOP-to-TOP step from ``state`` {pitch_rate, torso_angle} (torso at rest at TOP).

    ``action`` is {step_angle, ankle_torque, torso_target}.  Returns
    ``{"next_state": {"pitch_rate", "torso_angle", "torso_rate"}, "step_time",
    "fell", "reason"}`` with None for the numbers of a failed step.
    """
    names = (STATE_NAMES, ACTION_NAMES)
    return step_json(torso, names, state, action, params or TorsoParams(), extra=("torso_rate",))


def equilibrium_row(policy) -> dict:
    """The planar keys plus ``torso_angle`` (the desired torso angle at the equilibrium, rad)."""
    return dict(planar_row(policy), torso_angle=float(policy.equilibrium["torso_angle"]))


def format_equilibria(rows, model: str) -> str:
    """Plain-text table of the equilibria rows, with the paper's top speed beside ours."""
    lines = [format_rows(rows, V_COLUMNS + (STEP_COLUMN, TORQUE_COLUMN, ("torso", "torso_angle", 7, 3))
                         + TIME_SPEED_COLUMNS)]
    paper = PAPER_MAX_TOP_RATE.get(model)
    in_paper = [r["top_pitch_rate"] for r in rows if r["v"] <= 10.0 + 1e-9]
    if in_paper and paper is not None:
        lines.append(f"max TOP rate over the paper's v <= 10 m/s: {max(in_paper):.3f} rad/s (paper: {paper}); "
                     f"over all v: {max(r['top_pitch_rate'] for r in rows):.3f}")
    return "\n".join(lines)


# --- standing (the 1 ms standing DP of walker_dp_controller.standing) ------------

def standing_linearisation(p: TorsoParams = TorsoParams(), eps: float = 1e-6):
    """(A, B) of the stance dynamics about upright at rest, x = (theta, omega, psi, nu),
    u = (ankle torque, torso target): x' = A x + B u (central differences of the model)."""
    def f(x, u):
        a_th, a_ps = torso.stance_accel(np.sin(x[0]), np.cos(x[0]), np.sin(x[2]), np.cos(x[2]), x[2], x[1],
                                        x[3], u[0], u[1], p)
        return np.array([x[1], a_th, x[3], a_ps])
    x0, u0 = np.zeros(4), np.zeros(2)
    A = np.stack([(f(x0 + e, u0) - f(x0 - e, u0)) / (2 * eps) for e in np.eye(4) * eps], axis=1)
    B = np.stack([(f(x0, u0 + e) - f(x0, u0 - e)) / (2 * eps) for e in np.eye(2) * eps], axis=1)
    return A, B


def standing_modes(p: TorsoParams = TorsoParams()):
    """(eigenvalues, T): the linearised modes about upright, fastest-growing first; the rows of T
    are the left eigenvectors (z = T x are the modal coordinates), each of unit norm with a
    positive theta coefficient."""
    A, _ = standing_linearisation(p)
    w, V = np.linalg.eig(A)
    if np.max(np.abs(np.imag(w))) > 1e-9:
        raise ValueError("the torso servo's modes about upright are not all real; choose other gains")
    order = np.argsort(-np.real(w))
    w, T = np.real(w[order]), np.real(np.linalg.inv(V))[order]
    T = T / np.linalg.norm(T, axis=1, keepdims=True)
    T = T * np.where(T[:, :1] < 0, -1.0, 1.0)
    return w, T


@dataclass(frozen=True)
class TorsoStandingSpec:
    """The torso walker's standing DP (the standing hooks of the walker with a torso).

    State ``x = (theta, omega, psi, nu)``, actions the ankle torque and the
    torso servo's target, held for 1 ms; cost and discount as the planar
    walker's, with the torso's angle and rate weighted like the stance leg's:
    ``dt (100 theta^2 + 10 omega^2 + 100 psi^2 + 10 nu^2 + tau^2 + psi_d^2)``,
    0.999 per ms.  The grid is uniform over the modal coordinates ``z = T x``
    of the stance dynamics linearised about upright (:func:`standing_modes`:
    the unstable pendulum mode, the stable one, the torso servo's slow and
    fast modes): the stiff servo (a 2.6 ms mode) couples psi into the stance
    leg at 1100 rad/s^2 per rad, which a coarse grid over (psi, nu) cannot
    resolve, while along the modes each axis only needs the range the
    standing walker visits.  ``z_ranges``/``z_counts`` give that grid.
    Stopping steps (:meth:`landings`): step angles, torques and torso targets
    on the ``stop_*`` axes.
    """

    z_ranges: tuple = ((-0.15, 0.15), (-1.0, 0.3), (-0.3, 0.35), (-0.5, 0.7))
    z_counts: tuple = (41, 41, 11, 9)
    torque_step: float = 0.1            # N m
    torso_targets: tuple = (0.0,)       # rad, the servo targets the law may choose
    discount: float = 0.999             # per 1 ms step
    weights: tuple = (100.0, 10.0, 100.0, 10.0, 1.0, 1.0)  # theta^2, omega^2, psi^2, nu^2, tau^2, psi_d^2
    fail_cost: float = 1e3
    stop_step_angles: tuple = (0.1, 0.9, 0.01)   # rad: first, last, step
    stop_torque_step: float = 0.1                # N m
    stop_torso_targets: tuple = (-0.2, 0.4, 0.1)  # rad: first, last, step
    stop_max_time: float = 1.0                    # s, a stopping step lands within this (else not a candidate)
    # the stopping table's TOP-state grid (first, last, step): the walking policies' grid of pitch rates and
    # torso angles, and torso rates about the walking TOPs' (-0.05 .. 0)
    stop_table_pitch_rates = (0.0, 3.0, 0.025)     # rad/s
    stop_table_torso_angles = (-0.2, 0.5, 0.1)     # rad
    stop_table_torso_rates = (-0.3, 0.3, 0.15)     # rad/s

    body = "torso"
    model = "torso_stand"
    state_names = ("stance_pitch", "stance_pitch_rate", "torso_pitch", "torso_pitch_rate")
    grid_names = torso.TorsoHooks.stand_grid   # the stand_law topic's dims (walker_sim's lookup)
    action_names = ("ankle_torque", "torso_target")
    evaluation = "krylov"
    top_names = ("pitch_rate", "torso_angle", "torso_rate")        # what the stopping step starts from
    stop_action_names = ("step_angle", "ankle_torque", "torso_target")

    def to_dict(self) -> dict:
        return {k: [list(x) if isinstance(x, tuple) else x for x in v] if isinstance(v, tuple) else v
                for k, v in self.__dict__.items()}

    @staticmethod
    def params_type():
        return TorsoParams()

    def grid_axes(self, p) -> list:
        return [np.linspace(lo, hi, n) for (lo, hi), n in zip(self.z_ranges, self.z_counts)]

    def transform(self, p):
        return standing_modes(p)[1]

    def action_axes(self, p) -> tuple:
        return (_axis(-p.max_ankle_torque, p.max_ankle_torque, self.torque_step),
                np.asarray(self.torso_targets, float))

    def limits(self, p) -> tuple:
        return (p.max_ankle_torque, p.max_torso_angle)

    def tick(self, x, u, p) -> tuple:
        """One 1 ms RK4 step of the stance dynamics (the simulator's integrator), vectorised."""
        from ..standing import rk4_tick
        tau, psi_d = u

        def acc(q, v):
            return torso.stance_accel(np.sin(q[0]), np.cos(q[0]), np.sin(q[1]), np.cos(q[1]), q[1], v[0], v[1],
                                      tau, psi_d, p)
        th, ps, om, nu = rk4_tick(acc, (x[0], x[2], x[1], x[3]), p.dt)
        return th, om, ps, nu

    def cost(self, x, u, p):
        w = self.weights
        return p.dt * (w[0] * x[0] ** 2 + w[1] * x[1] ** 2 + w[2] * x[2] ** 2 + w[3] * x[3] ** 2
                       + w[4] * u[0] ** 2 + w[5] * u[1] ** 2)

    def top_state(self, sim) -> tuple:
        """What the stopping step starts from: (pitch rate, torso angle, torso rate) at the TOP."""
        return (sim.last_top_rate,) + tuple(sim.last_top_torso)

    def landings(self, top, p, step_angles=None, torques=None, torso_targets=None):
        """Candidate stopping steps from TOP state ``top`` = (pitch_rate, torso_angle, torso_rate).

        ``top`` may also be N TOP states, shape (N, 3), integrated together.
        Returns (actions (M, 3): step angle, torque, torso target; post-impact
        states (M, 4) in (theta, omega, psi, nu), (N, M, 4) for N TOP states;
        ok (M,) or (N, M)): phase 1 of the step map
        (:func:`walker_sim.models.torso.stopping_landings`), then the impact.
        """
        top = np.asarray(top, float)
        tops = np.atleast_2d(top)
        if tops.shape[1] < 3:
            tops = np.pad(tops, ((0, 0), (0, 3 - tops.shape[1])))
        phis = _axis(*self.stop_step_angles) if step_angles is None else np.sort(np.ravel(step_angles))
        taus = _axis(-p.max_ankle_torque, p.max_ankle_torque, self.stop_torque_step) if torques is None \
            else np.ravel(torques)
        psids = _axis(*self.stop_torso_targets) if torso_targets is None else np.ravel(torso_targets)
        p1 = replace(p, max_step_time=min(p.max_step_time, self.stop_max_time))
        ok, th, om, ps, nu = torso.stopping_landings(tops[:, 0], tops[:, 1], tops[:, 2], taus, psids, phis, p1)
        T, D, F = np.meshgrid(taus, psids, phis, indexing="ij")
        n = tops.shape[0]
        states = np.stack([a.reshape(n, -1) for a in (th, om, ps, nu)], axis=-1)
        ok = ok.reshape(n, -1)
        if top.ndim < 2:
            states, ok = states[0], ok[0]
        return np.stack([F.ravel(), T.ravel(), D.ravel()], axis=1), states, ok

    def land(self, tops, actions, p):
        """Post-impact states (N, 4) and ok (N,) of the given stopping steps (N, 3) from TOP states (N, 3)."""
        tops, actions = np.atleast_2d(tops), np.atleast_2d(actions)
        p1 = replace(p, max_step_time=min(p.max_step_time, self.stop_max_time))
        ok, th, om, ps, nu = torso.stopping_landing(tops[:, 0], tops[:, 1], tops[:, 2], actions[:, 1],
                                                    actions[:, 2], actions[:, 0], p1)
        return np.stack([th, om, ps, nu], axis=-1), ok

    def stopping_axes(self, p) -> list:
        """The TOP-state grid of the stopping table: pitch rate, torso angle, torso rate."""
        return [_axis(*self.stop_table_pitch_rates), _axis(*self.stop_table_torso_angles),
                _axis(*self.stop_table_torso_rates)]


def standing_spec():
    """The walker with a torso stands (both variants): the spec of its 4-D 1 ms standing law."""
    return TorsoStandingSpec


# --- walker_dp sweep ------------------------------------------------------------

def sweep_model(walker):
    """``walker_dp sweep --model torso|torso-vertical``: eq. (5); the vertical set holds the torso
    target at 0, so neither the torso weight nor the target resolution enters it
    (:mod:`walker_dp_controller.sweep`)."""
    from .. import sweep as sw
    from ..analysis.compare import HOLD, LONG_HOLD
    S = sw.Setting
    settings = sw.settings_table(
        *sw.weight_settings("eq. (5)", torso=True),
        S("hip_mass", "params", "hip_mass", "kg", 0.0, 100.0, lo_open=True,
          description="hip point mass (paper 0.5 kg)"),
        S("torso_mass", "params", "torso_mass", "kg", 0.0, 100.0, lo_open=True,
          description="torso point mass (paper 0.5 kg)"),
        S("torso_length", "params", "torso_length", "m", 0.0, 5.0, lo_open=True,
          description="hip to torso mass (paper 0.5 m)"),
        sw.leg_length_setting(),
        sw.limit_setting("torque_limit", "max_ankle_torque", 10.0, "ankle torque bound |tau| (paper 1 N m)"),
        S("torso_kp", "params", "torso_kp", "N m/rad", 0.0, 1e4, lo_open=True,
          description="P gain of the torso servo (190 N m/rad)"),
        S("torso_kd", "params", "torso_kd", "N m s/rad", 0.0, 1e3,
          description="D gain of the torso servo (20 N m s/rad)"),
        sw.pitch_rates_setting(121),
        S("torso_state_step", "grid", "torso_state_step", "rad", 0.0, 0.7, lo_open=True,
          description="torso-angle resolution of the TOP state over [-0.2, 0.5] rad (shipped 0.1)"),
        S("torso_target_step", "grid", "torso_target_step", "rad", 0.0, 0.7, lo_open=True,
          description="torso-target resolution over [-0.2, 0.5] rad (shipped 0.1)"),
        *sw.step_angle_settings(0.2, 0.98, 0.04),
        sw.torque_step_setting(0.2),
        sw.refine_levels_setting(3))
    vertical = walker.name != "torso"
    why = f"{walker.name} holds the torso target at 0"
    unused = ({"torso": f"{why}, so the torso term of eq. (5) is 0; sweep it with --model torso",
               "torso_target_step": f"{why}: it has no torso-target axis"} if vertical else {})
    settings = {k: s for k, s in settings.items() if k not in unused}
    return sw.SweepModel(walker, settings=settings, check=_sweep_check, unused=unused,
                         metrics=sw.common_metrics(walker, extras=("spectral_radius",), walk=True,
                                                   cell_extras=(("torso_target_max", "torso_target", max),)),
                         schedule=(sw.FIG6_SCHEDULE, HOLD.get(walker.name, LONG_HOLD)), walk_s=sw.WALK_S,
                         report_columns=(("torso_target_max", "largest torso target (rad)"), sw.ON_CYCLE))


def _sweep_check(problem, where: str):
    """Step angles inside (0, 1) rad; the torque step divides [-limit, limit]; 0 (the upright torso,
    the walker's start and the vertical target) on both torso axes; 2 or more values per axis."""
    from ..sweep import check_divides, check_step_angle_span, check_two_or_more
    p, grid = problem.params, problem.grid
    check_step_angle_span(where, grid, p)
    check_divides(where, (("torque_step", grid.torque_step, 2 * p.max_ankle_torque, "the torques [-limit, limit] N m"),
                          ("torso_state_step", grid.torso_state_step, -grid.torso_lo,
                           f"the torso angles {grid.torso_lo:g} .. 0 rad: 0, the upright torso, must be on the grid"),
                          ("torso_target_step", grid.torso_target_step, -grid.torso_lo,
                           f"the torso targets {grid.torso_lo:g} .. 0 rad: 0, the vertical target, must be on the "
                           "grid")))
    phi, tau, psid = grid.action_axes(p, problem.vertical)
    check_two_or_more(where, (phi, tau, grid.state_grid(p).axes[1]) + ((psid,) if not problem.vertical else ()),
                      "step (step_angle_step, torque_step, torso_state_step, torso_target_step)")
