"""Robustness of the 3D walker with roll (paper Section IV): pure metrics and the report.

Each shipped DP policy is started at its equilibrium TOP state
``x* = (w*, 0, 0)`` (pitch rate rad/s, roll rad, roll rate rad/s) and run in
closed loop ``x_{k+1} = f(x_k, law(x_k + noise_k))`` for ``spec.steps`` steps.
*Recovered*: no fall and, at each of the last ``settle`` TOPs, within
``tol_pitch_rate`` of w*, ``tol_roll`` of upright and ``tol_roll_rate`` of zero
roll rate (the rule of :func:`walker_dp_controller.problems.roll.recovery_set`, so that a cycle
around x* does not pass by the phase it ends on; unlike it, a state may leave
the table's box on the way, as in the simulator).

=================  ============================================================
metric             definition
=================  ============================================================
basin              initial TOP states recovered: roll x roll rate on the
                   table's nodes at w*; pitch rates over [0, 3] at zero roll
push fwd / back /  largest impulse on the hip (N s) at the TOP instant, after
lateral            the action answering x* is committed (the state jumps by
                   ``roll.push_velocity_change`` at theta = 0), with every
                   smaller push recovered; lateral = +y (right), -y mirrors it
TOP noise          largest std of Gaussian noise (``TopNoise``) on the pitch
                   rate (rad/s; seeds 0..) or on the roll angle (rad; seeds
                   1000..) the controller sees, walked on every seed
mass / leg length  scale range of the simulated walker, containing 1, walked
                   with the mean pitch rate of the last 10 TOPs within
                   ``speed_band`` of w* (the controller keeps its tables)
torque limit       smallest scale of the ankle-torque limit walked likewise
=================  ============================================================

A threshold is a scan of its range then a finer scan of the first failing
interval (:func:`.core.scan_thresholds`); all candidates of all metrics of one policy share one vectorised
:func:`walker_sim.models.roll.step_map` call per step.  Mismatch is
vectorised by the walker's scaling: with mass ``s_m m`` and leg ``s_l l`` the
stance dynamics are the nominal ones in time ``t / sqrt(s_l)``, so its step
map is the nominal one with rates times ``sqrt(s_l)`` and the applied torque
over ``s_m s_l`` (exact for mass and torque; for the leg the 1 ms grid and the
4 s step limit are rescaled, a 1e-6 difference checked by a test against
``ModelMismatch(...).apply(RollParams())``).  Push thresholds of a few
policies are re-run on the 1 ms RollSimulator.  Seeded and deterministic.

Terrain (:func:`terrain_walks`): the closed loop on the 1 ms
:class:`walker_sim.simulator.RollSimulator` from x* on ``Terrain.random(a,
seed)`` (the swing foot lands on a foothold ``dh`` above or below the stance
foot: ``docs/roll_model.md``, "Terrain"), the fewest steps walked before a
fall over the seeds at each amplitude (:func:`.core.terrain_walk`).  The
step map is flat ground, so this section is the simulator's alone.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import partial

import numpy as np

from walker_sim import perturbations as pert
from walker_sim.models import roll
from walker_sim.models.roll import RollParams
from ...problems.roll import clip_action, policy_actions
from .core import Figures, Loop, PolicyResult, Report, RowLaws, SpecBase, Threshold, bracket, by_controller, \
    closed_loop, extreme, holds_speed, intervals, inward as _inward, most_common, run_on_simulator, run_parts, \
    scan_thresholds, split_by_controller, terrain_walk, unit_noise

P = RollParams()
CONTROLLERS = ("dp",)      # compared by default: the DP tables (``--controllers`` adds the linear laws)
COLORS = {"dp": "C0", "gain_scheduled": "C1", "lqr": "C2"}
REPORT_STEM = "robustness_{policy_dir}"


@dataclass(frozen=True)
class RollRobustnessSpec(SpecBase):
    """Protocol of the report (defaults: the full report; :meth:`quick` for tests, coarse)."""

    steps: int = 30                  # TOP-to-TOP steps of every closed loop
    tol_pitch_rate: float = 0.03     # rad/s
    tol_roll: float = 0.02           # rad
    tol_roll_rate: float = 0.05      # rad/s
    settle: int = 5                  # recovered: within the tolerances at each of the last `settle` TOPs
    basin_stride: int = 1            # every n-th node of the table's roll / roll-rate axes (0 kept)
    basin_pitch_rates: int = 31      # initial pitch rates over [0, 3] rad/s
    push_max: float = 3.0            # N s, scan range of forward / backward pushes
    lateral_max: float = 1.0         # N s, scan range of lateral pushes
    noise_max: float = 1.0           # rad/s, scan range of the pitch-rate noise
    roll_noise_max: float = 0.15     # rad, scan range of the roll noise
    mass_range: tuple = (0.25, 4.0)
    leg_range: tuple = (0.25, 4.0)
    speed_band: float = 0.2          # mismatch: mean pitch rate of the last 10 TOPs within this fraction of w*
    seeds: int = 5
    scan: int = 16
    refine: int = 11
    sim_check_v: tuple = (1.0, 3.0, 7.0)  # policies whose push thresholds are re-run on the 1 ms simulator
    terrain_amplitudes: tuple = (0.005, 0.01, 0.02, 0.03, 0.05)   # m, seeded random terrain (1 ms simulator)
    terrain_seeds: int = 2           # terrain seeds 0 .. terrain_seeds-1
    terrain_steps: int = 20          # steps asked for on terrain

    QUICK = dict(steps=20, basin_stride=2, basin_pitch_rates=11, seeds=3, scan=11, refine=6, sim_check_v=(),
                 terrain_amplitudes=(0.01,), terrain_seeds=1, terrain_steps=8)
    NO_SIM_CHECK = dict(sim_check_v=())


Spec = RollRobustnessSpec


# --- vectorised closed loop -----------------------------------------------------

def mismatched_step(x, step_angle, step_roll, ankle_torque, params: RollParams = P, mass=1.0, leg_length=1.0,
                    torque_limit=1.0):
    """One step of walkers with scaled mass, leg length and torque limit (per row of ``x`` (n, 3)).

    Torque saturates at ``torque_limit * params.max_ankle_torque`` (as
    ``saturate_action``); any TOP state is accepted (a push may leave the box).
    Returns (next states (n, 3), nan where fallen; codes of ``roll.REASONS``).
    """
    x = np.atleast_2d(np.asarray(x, dtype=float))
    lim = np.asarray(torque_limit, dtype=float) * params.max_ankle_torque
    tau = np.clip(ankle_torque, -lim, lim) / (np.asarray(mass) * np.asarray(leg_length))
    c = np.sqrt(np.asarray(leg_length, dtype=float)) * np.ones(x.shape[0])
    inf = float("inf")
    wide = dataclasses.replace(params, max_pitch_rate=inf, max_roll=params.fall_roll, max_roll_rate=inf,
                               max_ankle_torque=inf)
    r = roll.step_map(x[:, 0] * c, x[:, 1], x[:, 2] * c, step_angle, step_roll, tau, wide)
    nx = np.column_stack([r.next_pitch_rate / c, r.next_roll, r.next_roll_rate / c])
    reason = np.where(x[:, 0] < 0.0, roll.FELL_BACK, r.reason).astype(np.int8)  # pushed back over TOP
    with np.errstate(invalid="ignore"):
        reason[(reason == roll.OK) & (nx[:, 0] > params.max_pitch_rate)] = roll.TOO_FAST
    nx[reason != roll.OK] = np.nan
    return nx, reason


def rollout(law, x0, steps: int, params: RollParams = P, push=None, noise=None, mass=None, leg_length=None,
            torque_limit=None, owner=None) -> Loop:
    """n closed loops at once from ``x0`` (n, 3): a :class:`.core.Loop` (fall codes of ``roll.REASONS``).

    ``law``: a policy table or a law (``lookup``); with ``owner`` (n,) a list
    of them, row i run by ``law[owner[i]]``.  ``push`` (n, 2): (forward,
    lateral +y) N s at the first TOP, after its action is chosen; ``noise``
    (n, steps, 3) added to the state the law sees; ``mass``, ``leg_length``,
    ``torque_limit`` (n,): scales of the simulated walker.
    """
    x0 = np.atleast_2d(x0)
    mass, leg, lim = (np.ones(x0.shape[0]) * (1.0 if a is None else np.asarray(a, dtype=float))
                      for a in (mass, leg_length, torque_limit))

    def step(k, i, xs):
        who = law if owner is None else RowLaws(law, np.asarray(owner)[i])
        phi, phr, tau = policy_actions(who, xs if noise is None else xs + noise[i, k], params)
        if k == 0 and push is not None:
            dw, dr = roll.push_velocity_change(0.0, xs[:, 1], push[i, 0], push[i, 1], params)
            xs = xs + np.column_stack([dw, np.zeros(i.size), dr])
        return mismatched_step(xs, phi, phr, tau, params, mass[i], leg[i], lim[i])

    return closed_loop(x0, steps, step)


def recovered(r: Loop, x_star: float, spec: RollRobustnessSpec) -> np.ndarray:
    tail = r.states[:, -spec.settle:]
    with np.errstate(invalid="ignore"):
        return r.alive & np.all((np.abs(tail[..., 0] - x_star) <= spec.tol_pitch_rate)
                                & (np.abs(tail[..., 1]) <= spec.tol_roll)
                                & (np.abs(tail[..., 2]) <= spec.tol_roll_rate), axis=1)


def _reasons(r: Loop, ok, drift: str = "not_recovered") -> np.ndarray:
    """Per row: '' where ``ok``, else the fall reason, else ``drift``."""
    return np.where(ok, "", np.where(r.alive, drift, np.array(roll.REASONS, dtype=object)[r.reason]))


# --- thresholds: every candidate of one policy in one batched rollout ----------------

METRICS = ("push_forward", "push_backward", "push_lateral", "noise", "roll_noise", "mass_lo", "mass_hi",
           "leg_lo", "leg_hi", "torque")


def _experiments(x_star: float, spec: RollRobustnessSpec) -> dict:
    """{name: (start, stop, rows(values) -> rollout kwargs, judge(rollout, values) -> (ok, why) per value)}.

    Besides :data:`METRICS`, ``push_lateral_left`` (-y), the mirror image of ``push_lateral``.
    """
    S, N = spec.seeds, spec.steps
    z = {0: unit_noise(S, N), 1: unit_noise(S, N, 1000)}     # pitch rate, roll

    def start(n):
        return np.tile([x_star, 0.0, 0.0], (n, 1))

    def push(dx, dy):
        return lambda J: {"x0": start(J.size), "push": np.column_stack([dx * J, dy * J])}

    def by_recovery(r, _):
        ok = recovered(r, x_star, spec)
        return ok, _reasons(r, ok)

    def noisy(axis):
        def rows(s):
            noise = np.zeros((s.size * S, N, 3))
            noise[:, :, axis] = np.repeat(s, S)[:, None] * np.tile(z[axis], (s.size, 1))
            return {"x0": start(s.size * S), "noise": noise}
        return rows

    def all_seeds(r, s):
        why = _reasons(r, r.alive).reshape(s.size, S)
        return r.alive.reshape(s.size, S).all(axis=1), [most_common(w, skip="") for w in why]

    def scaled(key):
        return lambda s: {"x0": start(s.size), key: s}

    def speed_held(r, _):
        ok = holds_speed(r.alive, r.states[..., 0], x_star, spec.speed_band)
        return ok, _reasons(r, ok, "speed_off_band")

    return {"push_forward": (0.0, spec.push_max, push(1.0, 0.0), by_recovery),
            "push_backward": (0.0, spec.push_max, push(-1.0, 0.0), by_recovery),
            "push_lateral": (0.0, spec.lateral_max, push(0.0, 1.0), by_recovery),
            "push_lateral_left": (0.0, spec.lateral_max, push(0.0, -1.0), by_recovery),
            "noise": (0.0, spec.noise_max, noisy(0), all_seeds),
            "roll_noise": (0.0, spec.roll_noise_max, noisy(1), all_seeds),
            "mass_lo": (1.0, spec.mass_range[0], scaled("mass"), speed_held),
            "mass_hi": (1.0, spec.mass_range[1], scaled("mass"), speed_held),
            "leg_lo": (1.0, spec.leg_range[0], scaled("leg_length"), speed_held),
            "leg_hi": (1.0, spec.leg_range[1], scaled("leg_length"), speed_held),
            "torque": (1.0, 0.0, scaled("torque_limit"), speed_held)}


def _batch(laws, parts, steps, params) -> list:
    """One rollout over the concatenated rows of ``parts`` (rollout kwargs with ``owner``: the index of the
    law in ``laws`` running each row); one Loop per part."""
    return run_parts(parts, partial(rollout, laws, steps=steps, params=params),
                     {"x0": None, "push": lambda n: np.zeros((n, 2)), "noise": lambda n: np.zeros((n, steps, 3)),
                      "mass": np.ones, "leg_length": np.ones, "torque_limit": np.ones, "owner": None})


def thresholds(law, x_star: float, spec: RollRobustnessSpec, params: RollParams = P, names=METRICS, extra=()):
    """({name: Threshold}, [Loop per part of ``extra``]) of one law: :func:`thresholds_of` of ``[law]``."""
    th, extra_res = thresholds_of([law], [x_star], spec, params, names, [extra])
    return th[0], extra_res[0]


def thresholds_of(laws, x_stars, spec: RollRobustnessSpec, params: RollParams = P, names=METRICS, extras=None):
    """([{name: Threshold}] per law, [[Loop per part of ``extras[p]``]] per law): scan, then refine.

    Every candidate of every metric of every law (``laws[p]`` from its
    equilibrium pitch rate ``x_stars[p]``) in one batched rollout per stage.
    ``extras[p]``: more rollout kwargs of law p run with the scan (the basin).
    """
    n = len(laws)
    exps = [_experiments(w, spec) for w in x_stars]
    extras = [()] * n if extras is None else extras
    extra_res = []

    def own(part, p):
        return {**part, "owner": np.full(len(part["x0"]), p)}

    def run(values):
        ks = list(values)
        parts = [own(exps[p][k][2](values[k][p]), p) for p in range(n) for k in ks]
        more = [] if extra_res else [own(e, p) for p in range(n) for e in extras[p]]
        res = _batch(laws, parts + more, spec.steps, params)
        if not extra_res:
            rest = iter(res[len(parts):])
            extra_res.extend([next(rest) for _ in extras[p]] for p in range(n))
        judged = [exps[p][k][3](r, values[k][p]) for (p, k), r in zip([(p, k) for p in range(n) for k in ks], res)]
        return {k: (np.array([np.asarray(judged[p * len(ks) + j][0]) for p in range(n)]),
                    [list(judged[p * len(ks) + j][1]) for p in range(n)]) for j, k in enumerate(ks)}

    ranges = {k: exps[0][k][:2] for k in names} if n else {}
    scans = scan_thresholds(ranges, run, spec.scan, spec.refine, rows=n, rerun_ends=False)
    return [{k: sc.threshold(p) for k, sc in scans.items()} for p in range(n)], extra_res


def push_outcome(law, x_star: float, impulse: float, lateral: float, spec: RollRobustnessSpec,
                 params: RollParams = P) -> tuple:
    """(recovered, fall reason or '') of one push (N s) at the TOP of x*, on the step map."""
    r = rollout(law, [[x_star, 0.0, 0.0]], spec.steps, params, push=np.array([[impulse, lateral]]))
    return bool(recovered(r, x_star, spec)[0]), "" if r.alive[0] else roll.REASONS[int(r.reason[0])]


# --- the 1 ms simulator --------------------------------------------------------

def simulate_push(law, x_star: float, impulse: float, lateral: float, steps: int, params: RollParams = P):
    """The push at the first TOP on the 1 ms RollSimulator: (TOP states (steps + 1, 3), fall reason or '')."""
    from walker_sim.simulator import RollSimulator
    sim = RollSimulator(params, x_star, 0.0, 0.0)

    def answer():
        x = np.array([[sim.last_top_rate, *sim.last_top_roll]])
        phi, phr, tau = clip_action(*(float(a[0]) for a in policy_actions(law, x, params)), params)
        phi, tau = pert.saturate_action(phi, tau, params)
        sim.set_action(phi, tau, phr)

    answer()
    sim.schedule_push(impulse, at_phase=0.0, lateral=lateral)
    tops = np.full((steps + 1, 3), np.nan)
    tops[0] = x_star, 0.0, 0.0

    def on_top(ev):
        tops[sim.step] = sim.last_top_rate, *sim.last_top_roll

    return tops, run_on_simulator(sim, answer, steps, 10.0, on_top)


def sim_checks(law, x_star: float, push: dict, spec: RollRobustnessSpec, params: RollParams = P) -> list:
    """[(scenario, step map recovered, simulator recovered)] at 0.97x and 1.03x each threshold in ``push``.

    ``push``: {"forward" | "backward" | "lateral": threshold N s}; zeros are skipped.
    """
    dirs = {"forward": (1, 0), "backward": (-1, 0), "lateral": (0, 1)}
    cases = bracket(push)
    if not cases:
        return []
    J = np.array([[dirs[k][0] * j, dirs[k][1] * j] for k, j in cases])
    vec = recovered(rollout(law, np.tile([x_star, 0.0, 0.0], (len(J), 1)), spec.steps, params, push=J), x_star, spec)
    out = []
    for (k, j), (jx, jy), ok in zip(cases, J, vec):
        tops, why = simulate_push(law, x_star, jx, jy, spec.steps, params)
        sim_ok = bool(recovered(Loop(tops[None], np.array([not why]), None, None), x_star, spec)[0])
        out.append((f"{k} {j:.4f} N s", bool(ok), sim_ok))
    return out


# --- per policy ------------------------------------------------------------------

@dataclass
class RollPolicyRobustness(PolicyResult):
    x_star: float                 # rad/s, equilibrium TOP pitch rate w*
    spectral_radius: float        # of the equilibrium's 3-D return map (policy metadata)
    at_equilibrium: bool          # x* itself recovered
    cycle: float                  # rad/s, largest |pitch rate - w*| over the last 10 TOPs from x* + 0.01 rad/s
    basin_rolls: list
    basin_roll_rates: list
    basin_map: list               # [roll][roll rate] recovered
    basin_pitch_rates: list
    basin_pitch_mask: list
    push_forward: Threshold
    push_backward: Threshold
    push_lateral: Threshold
    noise: Threshold              # rad/s on the pitch rate seen
    roll_noise: Threshold         # rad on the roll angle seen
    mass: tuple
    leg_length: tuple
    torque_limit: Threshold

    @property
    def basin_fraction(self) -> float:
        return float(np.mean(self.basin_map))

    @property
    def pitch_basin_fraction(self) -> float:
        return float(np.mean(self.basin_pitch_mask))


def evaluate_policy(law, spec: RollRobustnessSpec = RollRobustnessSpec(), params: RollParams = P,
                    sim_check: bool = False, table=None) -> RollPolicyRobustness:
    """All metrics of one law (``lookup``, ``v``, ``equilibrium``); the basin grid from ``table``'s axes
    (None: the law is the policy table)."""
    return evaluate_rows([law], [law if table is None else table], spec, params, [sim_check])[0]


def evaluate_rows(laws, tables, spec: RollRobustnessSpec = RollRobustnessSpec(), params: RollParams = P,
                  sim_check=None) -> list:
    """[RollPolicyRobustness per law]: law p from its equilibrium, its basin on ``tables[p]``'s roll axes.

    Every law's basin and threshold candidates share one batched rollout per
    stage (:func:`thresholds_of`); ``sim_check[p]``: re-run law p's push
    thresholds on the 1 ms simulator.
    """
    grids = []
    for law, table in zip(laws, tables):
        w = float(law.equilibrium["top_pitch_rate"])
        rolls, rates = (a[(len(a) // 2) % spec.basin_stride::spec.basin_stride] for a in table.state_axes[1:])
        ws = np.linspace(0.0, params.max_pitch_rate, spec.basin_pitch_rates)
        R, RR = np.meshgrid(rolls, rates, indexing="ij")
        x0 = np.vstack([[w, 0.0, 0.0], [w + 0.01, 0.0, 0.0],
                        np.column_stack([np.full(R.size, w), R.ravel(), RR.ravel()]),
                        np.column_stack([ws, np.zeros((ws.size, 2))])])
        grids.append((w, rolls, rates, ws, R.shape, x0))
    ths, extra = thresholds_of(laws, [g[0] for g in grids], spec, params, extras=[[{"x0": g[-1]}] for g in grids])
    out = []
    for p, (law, (w, rolls, rates, ws, shape, _), th, (rb,)) in enumerate(zip(laws, grids, ths, extra)):
        e = law.equilibrium
        ok = recovered(rb, w, spec)
        size = shape[0] * shape[1]
        cycle = float(np.max(np.abs(rb.states[1, -10:, 0] - w))) if rb.alive[1] else np.inf
        res = RollPolicyRobustness(
            float(law.v), float(e["forward_speed"]), w, float(e.get("spectral_radius", np.nan)), bool(ok[0]), cycle,
            rolls.tolist(), rates.tolist(), ok[2:2 + size].reshape(shape).tolist(), ws.tolist(),
            ok[2 + size:].tolist(), th["push_forward"], th["push_backward"], th["push_lateral"], th["noise"],
            th["roll_noise"], (th["mass_lo"].value, th["mass_hi"].value), (th["leg_lo"].value, th["leg_hi"].value),
            th["torque"])
        if sim_check is not None and sim_check[p]:
            res.sim_checks = sim_checks(law, w, {k: getattr(res, "push_" + k).value
                                                 for k in ("forward", "backward", "lateral")}, spec, params)
        out.append(res)
    return out


def evaluate_library(library, spec: RollRobustnessSpec = RollRobustnessSpec(), params: RollParams = P,
                     progress=None) -> list:
    """[RollPolicyRobustness per policy (DP table), by ascending speed]."""
    return evaluate_laws({"dp": list(library.policies)}, library.policies, spec, params, progress)["dp"]


def evaluate_laws(laws: dict, tables, spec: RollRobustnessSpec = RollRobustnessSpec(), params: RollParams = P,
                  progress=None) -> dict:
    """{controller: [RollPolicyRobustness per law]} of ``laws`` {controller: [law per policy of ``tables``]}.

    Every law of every controller in the same batched rollouts
    (:func:`evaluate_rows`), then the terrain walks on the 1 ms simulator;
    ``progress(stage, v)`` at the start of each stage (``v`` None: all laws).
    """
    kinds, tables = list(laws), list(tables)
    flat = [law for k in kinds for law in laws[k]]
    if progress:
        progress("basin and thresholds", None)
    out = evaluate_rows(flat, tables * len(kinds), spec, params,
                        [any(abs(law.v - v) < 1e-9 for v in spec.sim_check_v) for law in flat])
    terrain_walks(flat, out, spec, params, progress)
    return split_by_controller(out, kinds, len(tables))


# --- seeded terrain (the 1 ms simulator) -----------------------------------------

def walk_terrain(law, x_star: float, terrain, n_steps: int, params: RollParams = P) -> tuple:
    """(steps walked, fall reason or '') of the closed loop on ``RollSimulator`` from (x*, 0, 0) on ``terrain``."""
    from walker_sim.simulator import RollSimulator
    sim = RollSimulator(params, x_star, 0.0, 0.0, terrain=terrain)

    def answer():
        x = np.array([[sim.last_top_rate, *sim.last_top_roll]])
        phi, phr, tau = clip_action(*(float(a[0]) for a in policy_actions(law, x, params)), params)
        sim.set_action(phi, tau, phr)

    answer()
    why = run_on_simulator(sim, answer, n_steps, params.max_step_time, lambda ev: None,
                           timeout=roll.REASONS[roll.NO_TOP])
    return sim.step, why


def terrain_walks(pols, results, spec: RollRobustnessSpec, params: RollParams = P, progress=None) -> None:
    """Each result's ``terrain_walk`` (:func:`.core.terrain_walk` of :func:`walk_terrain`); none without amplitudes."""
    if not spec.terrain_amplitudes:
        return
    for pol, res in zip(pols, results):
        res.terrain_walk = terrain_walk(partial(walk_terrain, pol, res.x_star, params=params),
                                        spec.terrain_amplitudes, spec.terrain_seeds, spec.terrain_steps)
        if progress:
            progress("terrain", pol.v)


# --- the report ----------------------------------------------------------------

def _span(rs, attr, fmt=".3f") -> str:
    """The least and greatest threshold ``attr`` over the rows ``rs``, each with its v."""
    kw = dict(value=lambda r: getattr(r, attr).value, fmt=fmt, end=lambda r: getattr(r, attr).fail is None)
    return f"{extreme(rs, fn=min, **kw)} to {extreme(rs, fn=max, **kw)}"


def findings(results: list, spec: RollRobustnessSpec) -> list:
    """A few sentences computed from the results (no number in them is typed in by hand)."""
    n, r0 = len(results), results[0]
    worst = min(results, key=lambda r: r.basin_fraction)
    pworst = min(results, key=lambda r: r.pitch_basin_fraction)
    unstable = [r for r in results if r.spectral_radius > 1.0]
    cyc = [r for r in results if r.cycle > spec.tol_pitch_rate]
    out = [f"Basin over {len(r0.basin_rolls)} x {len(r0.basin_roll_rates)} initial (roll, roll rate) at w*: "
           f"complete for {sum(r.basin_fraction == 1.0 for r in results)}/{n} policies, smallest "
           f"{worst.basin_fraction:.0%} at v = {worst.v:g}; over initial pitch rates at zero roll: smallest "
           f"{pworst.pitch_basin_fraction:.0%} at v = {pworst.v:g}. x* itself is recovered at "
           f"{sum(r.at_equilibrium for r in results)}/{n}"
           + ("; equilibria with a return-map spectral radius above 1 (policy metadata): "
              + ", ".join(f"v = {r.v:g} ({r.spectral_radius:.3f})" for r in unstable) if unstable else "") + "."
           + (" From x* + 0.01 rad/s the loop ends on a cycle wider than the tolerance at "
              + ", ".join(f"v = {r.v:g} (+-{r.cycle:.3f} rad/s over the last 10 TOPs)" for r in cyc)
              + ": there the recovery numbers measure where that cycle ends, not convergence to x*." if cyc
              else "")]
    rs = [r for r in results if r.cycle <= spec.tol_pitch_rate] or results
    over = f" over the {len(rs)} policies that settle on x*" if len(rs) < n else ""
    lat = sum(r.push_lateral.value < min(r.push_forward.value, r.push_backward.value) for r in rs)
    out.append(f"Largest push recovered{over} (N s): lateral {_span(rs, 'push_lateral')}; forward "
               f"{_span(rs, 'push_forward')}; backward {_span(rs, 'push_backward')}. Lateral is the "
               f"weakest direction in {lat} of {len(rs)}. (A likely reason, not measured here: the step roll "
               "answering the pushed TOP is committed, zero at x*, so the lateral correction starts a step later.)")
    stops = sum(r.x_star - r.push_backward.value <= 0.05 * r.x_star + spec.resolution(spec.push_max) for r in rs)
    lift = sum(r.push_forward.value > P.max_pitch_rate - r.x_star for r in rs)
    out.append(f"A backward push fails only once it nearly stops the walker at TOP (within 5 % of w*) in {stops} "
               f"of {len(rs)}. The forward threshold exceeds {P.max_pitch_rate:g} rad/s - w* in {lift} of {len(rs)}: "
               f"the pushed TOP rate is past the {P.max_pitch_rate:g} rad/s foot lift-off bound, which the step map "
               "and the simulator check only at the next TOP, so read those forward thresholds as upper bounds.")
    out.append(f"TOP noise walked on every seed: pitch rate sigma {_span(rs, 'noise')} rad/s; roll angle "
               f"sigma {_span(rs, 'roll_noise', '.4f')} rad{over} (most often failing by "
               f"{most_common([r.roll_noise.fails_by for r in results], skip='')}).")
    weak = max(results, key=lambda r: r.torque_limit.value)
    out.append(f"Tolerated at every speed: mass x{_inward(max(r.mass[0] for r in results), min(r.mass[1] for r in results))}, "
               f"leg length x{_inward(max(r.leg_length[0] for r in results), min(r.leg_length[1] for r in results))}, "
               f"torque limit down to x{math.ceil(weak.torque_limit.value * 100 - 1e-9) / 100:.2f} "
               f"(the weakest, v = {weak.v:g}).")
    checks = [c for r in results for c in r.sim_checks]
    if checks:
        out.append(f"The 1 ms simulator agrees with the step-map loop in {sum(c[1] == c[2] for c in checks)} of "
                   f"{len(checks)} push re-runs.")
    return out


def format_report(results, spec: RollRobustnessSpec, seconds: float, command: str,
                  stem: str = "robustness_roll") -> str:
    """The markdown report: intro, findings, protocol, one table per metric, the simulator cross-check.

    ``results``: :func:`evaluate_laws`' {controller: rows} (a list: the DP
    tables' rows).  Where it compares controllers (any but the DP tables
    alone): a summary of one row per controller after the intro, then each
    controller's findings and sections.
    """
    by_kind = by_controller(results)
    compared = list(by_kind) != ["dp"]
    rep = Report()
    rep.add(f"# Robustness of the 3D walker with roll\n\n{rep.generated(command, seconds)} (2-core "
            "machine); deterministic: rerunning gives the same numbers "
            "(`walker_dp_controller/analysis/robustness/roll.py`). Each row is one shipped DP policy "
            "(`policies/roll`) started at its equilibrium TOP state x* = (w*, 0, 0); "
            f"the closed loop is the exact vectorised step map, {spec.steps} steps. *Recovered* = no fall and, at "
            f"each of the last {spec.settle} TOPs, within {spec.tol_pitch_rate} rad/s of w*, {spec.tol_roll} rad of "
            f"upright and {spec.tol_roll_rate} rad/s of zero roll rate. Terrain is not covered by these step-map "
            "metrics (the step map is flat ground): it has its own section, on the 1 ms simulator.\n")
    if compared:
        rep.add(rep.controllers_text(by_kind) + " A section's rows are the policies under its controller.", "")
        rep.summary(by_kind, [
            ("basin fraction mean / min", "---|", lambda rs: f"{np.mean([r.basin_fraction for r in rs]):.2f} / "
                                                             f"{min(r.basin_fraction for r in rs):.2f}"),
            ("x* recovered", "---:|", lambda rs: f"{sum(r.at_equilibrium for r in rs)}/{len(rs)}"),
            *((f"push {d} min (N s)", "---:|", lambda rs, d=d: _least(rs, "push_" + d))
              for d in ("forward", "backward", "lateral")),
            ("pitch-rate noise min (rad/s)", "---:|", lambda rs: _least(rs, "noise")),
            ("roll noise min (rad)", "---:|", lambda rs: _least(rs, "roll_noise", ".4f")),
            ("mass x (intersection)", "---|",
             lambda rs: _inward(max(r.mass[0] for r in rs), min(r.mass[1] for r in rs), 3)),
            ("leg length x (intersection)", "---|",
             lambda rs: _inward(max(r.leg_length[0] for r in rs), min(r.leg_length[1] for r in rs), 3)),
            ("torque limit x (max)", "---:|", lambda rs: f"{max(r.torque_limit.value for r in rs):.3f}"),
            *([("terrain walked min (mm)", "---:|", lambda rs: f"{min(r.terrain_walk.walked for r in rs) * 1000:g}")]
              if all(r.terrain_walk is not None for rs in by_kind.values() for r in rs) else [])],
            "Over all speeds: the least of each threshold over the policies (`>=`: the end of its scan), the "
            "intersection of the mismatch ranges, the largest torque-limit scale needed; each controller's "
            "findings and sections below.")
    else:
        rep.findings(findings(by_kind["dp"], spec))
    rep.add(f"## Protocol\n\n* Thresholds: {spec.scan} points over the range, then {spec.refine} over the first "
            "failing interval; the value is the largest with everything below it passing, `>=` where nothing "
            f"failed. Resolution: push {spec.resolution(spec.push_max):.4f} N s, lateral "
            f"{spec.resolution(spec.lateral_max):.4f} N s, pitch-rate noise {spec.resolution(spec.noise_max):.4f} "
            f"rad/s, roll noise {spec.resolution(spec.roll_noise_max):.5f} rad.\n"
            "* Push: on the hip at the TOP of x*, after the action answering it is chosen (`push_velocity_change` "
            f"at theta = 0: 1 N s = 1/(m l) rad/s); forward and backward up to {spec.push_max} N s, lateral "
            f"(+y, right) up to {spec.lateral_max} N s; -y is the mirror image (a test checks it).\n"
            f"* TOP noise: `TopNoise(sigma, seed)` on the pitch rate the controller sees (seeds 0-{spec.seeds - 1}) "
            f"or on its roll angle (seeds 1000-{999 + spec.seeds}); walked = no fall on every seed.\n"
            "* Model mismatch: the simulated walker is `ModelMismatch(...).apply(RollParams())`, the controller "
            "keeps its tables, commands saturate at the scaled torque limit; walked = no fall and the mean pitch "
            f"rate of the last 10 TOPs within {spec.speed_band:.0%} of w*. Scan ranges: mass x{spec.mass_range}, "
            f"leg length x{spec.leg_range}, torque limit x(0, 1]; an end of a range means nothing failed to it.\n")
    for kind, results in by_kind.items():
        _controller_sections(rep, kind, compared, results, spec, stem)
    return rep.text(strip=True)


def _least(rows, attr, fmt=".3f") -> str:
    """The least threshold ``attr`` over ``rows`` (``>=`` where it is the end of its scan: nothing failed)."""
    t = min((getattr(r, attr) for r in rows), key=lambda t: t.value)
    return f"{'>= ' if t.fail is None else ''}{t.value:{fmt}}"


def _controller_sections(rep: Report, kind: str, compared: bool, results: list, spec: RollRobustnessSpec, stem: str):
    """One controller's sections: (its findings where controllers are compared), one table per metric,
    terrain, the simulator cross-check."""
    def title(t):
        return Report.controller_title(t, kind, compared)

    if compared:
        rep.findings(findings(results, spec), title("Findings"))

    def table(heading, cols, cells, note=""):
        rep.add(f"## {heading}", "", *((note, "") if note else ()))
        rep.policy_table(results, ["w* (rad/s)", *cols], lambda i, r: [f"{r.x_star:.3f}", *cells(r)],
                         "---:|" + "---|" * len(cols))

    def pitch_basin(r):
        runs = intervals(r.basin_pitch_rates, r.basin_pitch_mask)
        return (f"{sum(r.basin_pitch_mask)}/{len(r.basin_pitch_rates)}: "
                + (", ".join(f"{a:.1f}-{b:.1f}" for a, b in runs) or "none"))

    table(title("Basin of attraction"), [("DP tables' " if compared else "") + "return map \\|eig\\|", "x* recovered",
                                         "cycle from x* + 0.01 (rad/s)", "roll x roll-rate basin",
                                         "pitch-rate basin (zero roll; rad/s)"],
          lambda r: [f"{r.spectral_radius:.3f}", "yes" if r.at_equilibrium else "**no**", f"{r.cycle:.3f}",
                     f"{int(np.sum(r.basin_map))}/{np.size(r.basin_map)} ({r.basin_fraction:.0%})", pitch_basin(r)],
          f"![basin](figures/{stem}_basin.png)")
    table(title("Largest push recovered (N s; how the first larger one fails)"),
          ["forward", "backward", "lateral (+y)", "lift-off bound 3 - w*"],
          lambda r: [r.push_forward.cell(), r.push_backward.cell(), r.push_lateral.cell(), f"{P.max_pitch_rate - r.x_star:.3f}"],
          f"![push](figures/{stem}_push.png)")
    table(title("TOP noise tolerated (std; how the first larger one fails)"), ["pitch rate (rad/s)", "roll (rad)"],
          lambda r: [r.noise.cell(), r.roll_noise.cell(".4f")])
    table(title("Model mismatch tolerated (simulated / nominal)"), ["mass", "leg length", "torque limit"],
          lambda r: [_inward(*r.mass, 3), _inward(*r.leg_length, 3),
                     f">= {r.torque_limit.value:.3f}"])
    rep.terrain(results, title("Seeded random terrain (1 ms simulator)"))
    vs = ", ".join(sorted({f"{r.v:g}" for r in results if r.sim_checks}, key=float))
    rep.cross_check([(f"{kind} v={r.v:g}" if compared else f"v={r.v:g}", c) for r in results for c in r.sim_checks],
                    lambda agree, n: (
        f"Each push threshold of v = {vs} at 0.97x and 1.03x, re-run on "
        "`RollSimulator` (`schedule_push(impulse, at_phase=0.0, lateral=...)`, commands through "
        "`saturate_action`): the outcome (recovered or not) agrees with the step-map loop in "
        f"**{agree} of {n}** runs."), gap=True, title=title("Cross-check on the 1 ms simulator"))


def write_figures(results, spec: RollRobustnessSpec, out_dir, stem: str = "robustness_roll") -> list:
    """``<stem>_push.png`` (thresholds vs speed) and ``<stem>_basin.png`` in ``out_dir`` (results: as
    :func:`format_report`'s; controllers compared: their lines in one push figure, a basin panel per law)."""
    by_kind = by_controller(results)
    compared = list(by_kind) != ["dp"]
    figs = Figures(out_dir)
    first = next(iter(by_kind.values()))
    s = [r.forward_speed for r in first]
    series = []
    for kind, rows in by_kind.items():
        name, color = (f"{kind} ", COLORS.get(kind, "k")) if compared else ("", None)
        series += [([r.forward_speed for r in rows], [getattr(r, "push_" + attr).value for r in rows], style,
                    name + attr, color) for attr, style in (("forward", "o-"), ("backward", "s-"), ("lateral", "^-"))]
    figs.lines(f"{stem}_push.png", "largest push recovered (N s)",
               f"Pushes on the hip at the TOP instant, recovered within {spec.steps} steps",
               series + [(s, [P.max_pitch_rate - r.x_star for r in first], "k:", "lift-off bound 3 - w* (forward)",
                          None)],
               extra=lambda ax: ax.plot(s, [r.x_star for r in first], "k--", lw=0.8,
                                        label="w* (a backward push this big stops the walker)"))

    titles = [f"{kind + ' ' if compared else ''}v = {r.v:g}" for kind, rows in by_kind.items() for r in rows]
    results = [r for rows in by_kind.values() for r in rows]
    cols = min(len(results), 5)
    rows = -(-len(results) // cols)
    fig = figs.plt.figure(figsize=(2.6 * cols, 2.5 * rows + 3.0))
    gs = fig.add_gridspec(rows + 1, cols, height_ratios=[1] * rows + [1.2])
    for k, r in enumerate(results):
        ax = fig.add_subplot(gs[k // cols, k % cols])
        ax.imshow(np.array(r.basin_map, dtype=float).T, origin="lower", cmap="Greens", vmin=0, vmax=1, aspect="auto",
                  extent=[r.basin_rolls[0], r.basin_rolls[-1], r.basin_roll_rates[0], r.basin_roll_rates[-1]])
        ax.set_title(f"{titles[k]}: {r.basin_fraction:.0%}", fontsize=8)
        ax.tick_params(labelsize=6)
        ax.set_xlabel("roll (rad)" if k // cols == rows - 1 else "", fontsize=7)
        ax.set_ylabel("roll rate (rad/s)" if k % cols == 0 else "", fontsize=7)
    ax = fig.add_subplot(gs[rows, :])
    half = 0.5 * P.max_pitch_rate / max(spec.basin_pitch_rates - 1, 1)
    owners = [j for j, rows in enumerate(by_kind.values()) for _ in rows]
    for r, j in zip(results, owners):
        y = r.forward_speed + 0.03 * j          # controllers compared: side by side
        for w in np.array(r.basin_pitch_rates)[np.array(r.basin_pitch_mask, dtype=bool)]:
            ax.plot([max(w - half, 0), min(w + half, P.max_pitch_rate)], [y] * 2, "-", lw=4, solid_capstyle="butt",
                    color=COLORS.get(list(by_kind)[j], "k") if compared else "g")
        ax.plot(r.x_star, y, "k|", ms=9)
    ax.set(xlim=(0, P.max_pitch_rate), xlabel="initial TOP pitch rate at zero roll (rad/s); |: w*",
           ylabel="speed (m/s)")
    fig.suptitle(f"Basin of attraction: green = recovered within {spec.steps} steps", fontsize=10)
    figs.save(fig, f"{stem}_basin.png", dpi=100)
    return figs.written
