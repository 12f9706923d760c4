"""Robustness of the walker with a torso (paper Section V): pure metrics and the report.

The torso walker's metrics on the robustness scaffold (:mod:`.core`), as
:mod:`.planar` for the planar walker's control laws, for each controller type
asked for (the DP tables by default; ``gain_scheduled`` and ``lqr``: the
linear laws fitted on this walker's own return map,
:func:`.core.controller_laws`), every law of every type in the same
vectorised loops (:func:`evaluate_laws`).  TOP state ``x = (omega, psi)`` (pitch rate rad/s,
torso angle rad), torso rate ``nu`` at TOP; the closed loop is

    a_k = law(omega_k + noise_k, psi_k),   (omega, psi, nu)_{k+1} = step_map((omega, psi, nu)_k, a_k)

with :func:`walker_sim.models.torso.step_map`.  The DP
(:mod:`walker_dp_controller.problems.torso`) drops the torso rate at TOP: its
tables, and the equilibrium stored in each policy, come from the step map
with the torso at rest at TOP.  Here the rate the step map returns is carried
into the next step, as the 1 ms :class:`walker_sim.simulator.TorsoSimulator`
does, so ``x*`` is the fixed point of *that* loop (Newton from the stored
one; both are in the report).  A TOP pitch rate above max_pitch_rate (3
rad/s: the stance foot lifts off) is a fall (``too_fast``) in the step map
and the simulator alike.  The TOP torso angle is not bounded short of the
horizontal (nor is it in the simulator).

The push acts inside the first step, at phase ``push_phase`` (default 0.5:
the stance angle half-way from TOP to its touchdown angle phi/2, i.e.
theta = phi/4), so the action answering that TOP is already committed and
the controller first reacts at the next TOP.  The step map has no push
inside a step, so the pushed step is integrated on the 1 ms
:class:`walker_sim.simulator.TorsoSimulator` (``schedule_push(J,
at_phase=push_phase)``, ``run_to_top``; :func:`pushed_step`), which decides
its outcome (a fall event, or no TOP within ``max_step_time``, is a fall);
the remaining N - 1 steps are the vectorised step-map loop, batched over all
candidate pushes and policies.  Neither model checks the stance foot's load
during a step: the 3 rad/s bound at the next TOP stands for lift-off.
``push_phase = 0`` reproduces the earlier TOP-instant push (vectorised:
``push_velocity_change`` at theta = 0, then the step map); there a pushed
TOP rate outside [0, max_pitch_rate] is a fall at once (``too_fast`` /
``fell_back`` at step 0), a rule the simulator does not apply at the push
instant (it walks on from a TOP rate of 6 rad/s, and the servo's reaction on
the stance leg can undo a small reversal within its tick), so
:func:`simulate_push` applies it too.

=================  ============================================================
metric             definition (from x*, N = ``steps`` steps)
=================  ============================================================
basin              fraction of a grid of initial TOP states (pitch rate in
                   [0, 3] rad/s x the policy table's torso-angle range, torso
                   at rest) from which the loop is within ``tol`` (rad/s) and
                   ``tol_torso`` (rad) of x* after N steps, without a fall
push (fwd / back)  largest horizontal impulse J (N s) on the hip at phase
                   ``push_phase`` of the first step (0.5: stance angle phi/4,
                   half-way to touchdown; the action is already committed,
                   ``push_velocity_change`` at that theta changes omega and
                   nu), such that every smaller scanned push is recovered:
                   no fall and within tolerance of x* after N steps (the
                   pushed step on the 1 ms simulator, then N - 1 step-map
                   steps)
noise              largest std sigma (rad/s) of Gaussian noise on the pitch
                   rate the controller sees (``TopNoise``), walked N steps
                   without a fall on every seed
mass / leg length  range of the simulated scale (``ModelMismatch.apply``;
                   both point masses scale), containing 1, walked N steps
                   without a fall with the mean TOP rate of the last 10 steps
                   within ``speed_band`` of x*; the controller keeps its
                   tables.  Scanned outwards on a geometric grid
torque limit       smallest scale of the ankle-torque limit walked likewise
                   (commands saturate at the scaled limit, ``saturate_action``)
=================  ============================================================

Push, noise and torque thresholds are a scan of the whole range then a finer
scan of the first failing interval (:func:`.core.scan_thresholds`).  The
step map's cost is numpy's per-call overhead, so every policy and every
nominal-parameter experiment runs in one vectorised loop (two: scan, then
refinement; the pushed first steps are the only scalar part, one 1 ms
simulator step per candidate push); each mismatched walker needs its own
loop.  The push thresholds of a few policies, and the first failing push
beyond each, are re-run on the 1 ms simulator for all N steps
(:func:`sim_checks`).
Everything is seeded and deterministic.

Terrain (:func:`terrain_walks`): the closed loop on the 1 ms
:class:`walker_sim.simulator.TorsoSimulator` from x* on
``Terrain.random(a, seed)`` (the touchdown guard and impact of a foothold
``dh`` above or below the stance foot: ``docs/torso_model.md``, "Terrain"),
the fewest steps walked before a fall over the seeds at each amplitude
(:func:`.core.terrain_walk`).  The step map is flat ground, so this section
is the simulator's alone.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import partial
from typing import NamedTuple

import numpy as np

from walker_sim import perturbations as pert
from walker_sim.models import torso
from walker_sim.models.torso import TorsoParams
from .core import Figures, PolicyResult, Report, SpecBase, by_controller, closed_loop, dash as _r, ge as _ge, \
    holds_speed, inward as _inward, lookup_rows, outward_scan, run_on_simulator, run_parts, scan_thresholds, split_by_controller, \
    terrain_walk, unit_noise

P = TorsoParams()
CONTROLLERS = ("dp",)      # compared by default: the DP tables (``--controllers`` adds the linear laws)
COLORS = {"dp": "C0", "gain_scheduled": "C1", "lqr": "C2"}
REPORT_STEM = "robustness_{policy_dir}"    # torso, torso_vertical


@dataclass(frozen=True)
class TorsoRobustnessSpec(SpecBase):
    """Protocol of the report (defaults: the full report; :meth:`quick` for tests)."""

    tol: float = 0.03               # rad/s, pitch rate "at the equilibrium"
    tol_torso: float = 0.03         # rad, torso angle "at the equilibrium"
    steps: int = 30                 # N, steps of every closed loop
    basin_rates: int = 31           # initial pitch rates over [0, max_pitch_rate]
    basin_torso: int = 11           # initial torso angles over the table's axis
    push_max: float = 4.0           # N s, scan range
    push_phase: float = 0.5         # fraction of the stance angle from TOP to touchdown (0: the TOP instant)
    noise_max: float = 1.5          # rad/s, scan range
    seeds: int = 5                  # noise seeds 0 .. seeds-1
    speed_band: float = 0.2         # mismatch: mean TOP rate of the last 10 steps within this fraction of x*
    mass_range: tuple = (0.25, 4.0)  # scan range of the mass scale
    leg_range: tuple = (0.5, 2.0)   # scan range of the leg-length scale
    mismatch_points: int = 10       # geometric grid points from 1 to each end of a range
    scan: int = 21                  # points of the coarse scan
    refine: int = 11                # points of the fine scan
    sim_check: bool = True          # re-run push thresholds on the 1 ms simulator
    sim_check_v: tuple = (1.0, 5.0, 10.0)  # policies (v) re-run there
    terrain_amplitudes: tuple = (0.005, 0.01, 0.02, 0.03, 0.05)   # m, seeded random terrain (1 ms simulator)
    terrain_seeds: int = 2          # terrain seeds 0 .. terrain_seeds-1
    terrain_steps: int = 20         # steps asked for on terrain

    QUICK = dict(terrain_amplitudes=(0.01,), terrain_seeds=1, terrain_steps=8,
                 steps=15, basin_rates=11, basin_torso=5, seeds=3, mass_range=(0.5, 2.0), leg_range=(0.9, 1.1),
                 mismatch_points=1, scan=11, refine=6, sim_check=False)
    NO_SIM_CHECK = dict(sim_check_v=())


@dataclass
class TorsoRobustness(PolicyResult):
    """Metrics of one policy (see the module docstring); its forward speed is the stored equilibrium's."""

    x_star: tuple                    # (omega rad/s, psi rad, nu rad/s) at TOP, carried-rate loop
    x_star_dp: tuple                 # (omega, psi) of the stored (torso-rate-dropped) equilibrium
    basin_fraction: float
    basin_count: int
    basin_mask: np.ndarray = field(repr=False)   # (basin_rates, basin_torso) bool
    basin_torso_axis: tuple = ()     # (lo, hi) rad of the basin grid
    at_equilibrium: bool = True      # the loop from x* itself converges (stays at x*)
    push_forward: float = math.nan   # N s
    push_backward: float = math.nan
    push_forward_fails_by: str = ""  # what the first failing push does ("reason, step k")
    push_backward_fails_by: str = ""
    push_forward_fail: float = math.nan   # N s, first failing push (nan: none in the scan)
    push_backward_fail: float = math.nan
    push_forward_top: tuple = (math.nan, math.nan)   # next TOP rate (rad/s) after the limit / first failing push
    push_backward_top: tuple = (math.nan, math.nan)  # (nan: that push fell in its own step)
    push_forward_kick: tuple = (math.nan, math.nan)  # (stance angle rad, pitch rate rad/s) right after the fwd limit
    noise: float = math.nan          # rad/s
    torque_limit: float = math.nan   # smallest scale walked
    mass: tuple = (1.0, 1.0)         # scale range walked
    leg_length: tuple = (1.0, 1.0)


Spec = TorsoRobustnessSpec


# --- vectorised closed loop -----------------------------------------------------

class Rollout(NamedTuple):
    """Outcome of N closed loops (arrays of length N)."""

    final: np.ndarray    # (N, 3) omega, psi, nu at the last TOP (nan where fell)
    alive: np.ndarray    # bool
    reason: np.ndarray   # int8 torso.REASONS code of the fall (0 = none)
    fell_at: np.ndarray  # step index of the fall (-1 = none)
    rates: np.ndarray    # (N, steps + 1) TOP pitch rates (nan after a fall)
    owner: np.ndarray    # (N,) index of the policy run


def actions(policies, owner, omega, psi, torque_limit=None, params: TorsoParams = P):
    """(phi, tau, psid) of ``policies[owner[i]]`` (tables or laws) at (omega[i], psi[i]), clipped; tau saturated."""
    a = lookup_rows(policies, owner, np.stack([np.asarray(omega, dtype=float).reshape(-1),
                                               np.asarray(psi, dtype=float).reshape(-1)], axis=-1))
    out = np.stack([a["step_angle"], a["ankle_torque"], a["torso_target"]])
    lim = params.max_ankle_torque if torque_limit is None else torque_limit
    return (np.clip(out[0], 1e-9, params.max_step_angle - 1e-9), np.clip(out[1], -lim, lim),
            np.clip(out[2], -params.max_torso_angle, params.max_torso_angle))


def _loose(params: TorsoParams) -> TorsoParams:
    """``params`` with the TOP torso angle unbounded short of the horizontal (as in the simulator)."""
    return replace(params, max_torso_angle=0.5 * math.pi)


def pushed_step(omega, psi, nu, phi, tau, psid, impulse, push_phase: float = 0.5, params: TorsoParams = P):
    """One step from the TOP states (omega, psi, nu) under the committed actions, pushed by ``impulse`` N s.

    ``push_phase > 0``: each pushed row is one step of the 1 ms simulator,
    ``push_phase == 0``: the vectorised TOP-instant push (the module docstring
    says how each decides a fall); rows with no push are the step map.
    Returns (next TOP states (n, 3), nan where fell; torso.REASONS codes (n,) int8).
    """
    om, ps, nu, phi, tau, psid, J = (np.array(np.broadcast_to(np.asarray(a, float), np.shape(omega)), float).ravel()
                                     for a in (omega, psi, nu, phi, tau, psid, impulse))
    loose = _loose(params)
    nxt, code = np.full((om.size, 3), np.nan), np.zeros(om.size, np.int8)
    sim_rows = np.nonzero(J != 0.0)[0] if push_phase > 0.0 else np.zeros(0, int)
    if push_phase == 0.0:
        d_om, d_nu = torso.push_velocity_change(0.0, ps, J, params)
        om, nu = om + d_om, nu + d_nu
    vec = np.setdiff1d(np.arange(om.size), sim_rows)
    if vec.size:
        r = torso.step_map(om[vec], ps[vec], phi[vec], tau[vec], psid[vec], loose, torso_rate=nu[vec])
        nxt[vec] = np.stack([r.next_pitch_rate, r.next_torso_angle, r.next_torso_rate], axis=1)
        c = r.reason.astype(np.int8)
        c[om[vec] < 0] = torso.FELL_BACK                       # reversed by a push at TOP
        c[om[vec] > params.max_pitch_rate] = torso.TOO_FAST    # pushed beyond the TOP range at TOP: lift-off
        code[vec] = c
    if sim_rows.size:
        from walker_sim.simulator import TorsoSimulator
        for i in sim_rows:
            sim = TorsoSimulator(loose, om[i], ps[i], nu[i])
            sim.set_action(phi[i], tau[i], psid[i])
            sim.schedule_push(float(J[i]), at_phase=push_phase)
            ev = sim.run_to_top(params.max_step_time)
            if ev is not None and ev.kind == "top":
                nxt[i] = ev.pitch_rate, sim.psi, sim.nu
            else:
                code[i] = torso.REASONS.index(sim.fall_reason) if sim.fallen else torso.NO_TOP
    nxt[code != 0] = np.nan
    return nxt, code


def rate_after_push(policy, x0, impulse: float, push_phase: float = 0.5, params: TorsoParams = P) -> tuple:
    """(stance angle, pitch rate) right after the push of :func:`pushed_step` from ``x0`` (nan: none fired).

    The 1 ms simulator's state at the push instant (for ``push_phase == 0``:
    theta = 0 and x0's rate plus ``push_velocity_change``).
    """
    from walker_sim.simulator import TorsoSimulator

    class Probe(TorsoSimulator):
        kick = (math.nan, math.nan)

        def apply_push(self, impulse, lateral=0.0):
            d = super().apply_push(impulse, lateral)
            self.kick = (float(self.theta), float(self.omega))
            return d

    sim = Probe(_loose(params), *(float(a) for a in x0))
    sim.set_action(*(float(a[0]) for a in actions([policy], [0], [x0[0]], [x0[1]], None, params)))
    sim.schedule_push(float(impulse), at_phase=push_phase)
    sim.run_to_top(params.max_step_time)
    return sim.kick


def rollout(policies, owner, x0, n_steps: int, params: TorsoParams = P, push=None, noise=None,
            torque_limit=None, push_phase: float = 0.5) -> Rollout:
    """Run closed loops of ``policies[owner[i]]`` from ``x0[i] = (omega, psi, nu)`` at once.

    ``params`` are the simulated walker's; ``push`` (N,) N s in the first
    step at phase ``push_phase``, after its action (:func:`pushed_step`: the
    pushed steps on the 1 ms simulator, 0: at the TOP instant, vectorised);
    ``noise`` (N, n_steps) rad/s on the pitch rate the law sees (clipped to
    [0, max_pitch_rate]); ``torque_limit`` (N,) N m.
    """
    owner = np.asarray(owner, dtype=int).ravel()
    n = owner.size
    tlim = None if torque_limit is None else np.broadcast_to(np.asarray(torque_limit, float), (n,))
    loose = _loose(params)

    def step(k, i, x):
        om, ps, nu = x.T
        obs = om if noise is None else np.clip(om + noise[i, k], 0.0, params.max_pitch_rate)
        phi, tau, psid = actions(policies, owner[i], obs, ps, None if tlim is None else tlim[i], params)
        if k == 0 and push is not None:
            J = np.broadcast_to(np.asarray(push, float), (n,))[i]
            return pushed_step(om, ps, nu, phi, tau, psid, J, push_phase, params)
        r = torso.step_map(om, ps, phi, tau, psid, loose, torso_rate=nu)
        return np.stack([r.next_pitch_rate, r.next_torso_angle, r.next_torso_rate], axis=1), r.reason

    loop = closed_loop(np.reshape(x0, (n, 3)), n_steps, step)
    return Rollout(np.array(loop.states[:, -1]), loop.alive, loop.reason, loop.fell_at, np.array(loop.states[..., 0]),
                   owner)


def loop_equilibria(policies, params: TorsoParams = P, n_newton: int = 10):
    """Fixed points (omega, psi, nu) of the carried-rate loops, by Newton from the stored equilibria.

    Returns (x (n, 3), residual (n,) rad/s or rad of one step from x).
    """
    n = len(policies)
    x = np.array([[p.equilibrium[k] for k in ("top_pitch_rate", "torso_top_angle", "torso_top_rate")]
                  for p in policies], dtype=float)
    own, h = np.arange(n), 1e-6
    for _ in range(n_newton):
        pts = np.concatenate([x] + [x + h * e for e in np.eye(3)])
        f = rollout(policies, np.tile(own, 4), pts, 1, params).final.reshape(4, n, 3)
        g = f[0] - x
        if np.all(np.abs(g) < 1e-11):
            break
        J = np.stack([(f[j + 1] - f[0]) / h for j in range(3)], axis=2) - np.eye(3)
        ok = np.all(np.isfinite(J), axis=(1, 2)) & np.all(np.isfinite(g), axis=1)
        step = np.zeros_like(x)
        step[ok] = np.linalg.solve(J[ok], -g[ok][..., None])[..., 0]
        x = x + np.clip(step, -0.1, 0.1)
    g = rollout(policies, own, x, 1, params).final - x
    return x, np.max(np.abs(g), axis=1)


def converged(r: Rollout, xs, spec: TorsoRobustnessSpec) -> np.ndarray:
    """No fall and within (tol, tol_torso) of the states ``xs`` (N, >= 2)."""
    return (r.alive & (np.abs(r.final[:, 0] - xs[:, 0]) <= spec.tol)
            & (np.abs(r.final[:, 1] - xs[:, 1]) <= spec.tol_torso))


def held(r: Rollout, xs, spec: TorsoRobustnessSpec) -> np.ndarray:
    """No fall and the mean TOP rate of the last 10 steps within ``speed_band`` of x*."""
    return holds_speed(r.alive, r.rates, xs[:, 0], spec.speed_band)


def basin_grid(policy, spec: TorsoRobustnessSpec, params: TorsoParams = P) -> np.ndarray:
    """(basin_rates * basin_torso, 3) initial TOP states, torso at rest (C order: rate, then angle)."""
    ax = policy.state_axes[list(policy.state_names).index("torso_angle")]
    w, s = np.meshgrid(np.linspace(0.0, params.max_pitch_rate, spec.basin_rates),
                       np.linspace(ax[0], ax[-1], spec.basin_torso), indexing="ij")
    return np.stack([w.ravel(), s.ravel(), np.zeros(w.size)], axis=1)


def _experiment(kind, values, xs, spec, params) -> dict:
    """Trajectories testing ``values`` (n_policies, m) of one threshold metric (noise: every seed)."""
    n, m = values.shape
    S = spec.seeds if kind == "noise" else 1
    owner = np.repeat(np.arange(n), m * S)
    v = np.repeat(values.ravel(), S)
    part = {"owner": owner, "x0": xs[owner]}
    if kind == "noise":
        return {**part, "noise": v[:, None] * np.tile(unit_noise(spec.seeds, spec.steps), (n * m, 1))}
    if kind == "torque":
        return {**part, "torque_limit": v * params.max_ankle_torque}
    return {**part, "push": v if kind == "push_forward" else -v}


def _ok(kind, r, owner, xs, spec, shape):
    if kind == "noise":
        return r.alive.reshape(shape + (spec.seeds,)).all(axis=-1)
    return (converged(r, xs[owner], spec) if kind.startswith("push") else held(r, xs[owner], spec)).reshape(shape)


def _run_batch(policies, parts: dict, spec, params) -> dict:
    """One rollout of all the parts' trajectories; returns {name: Rollout}."""
    run = partial(rollout, policies, n_steps=spec.steps, params=params, push_phase=spec.push_phase)
    return dict(zip(parts, run_parts(list(parts.values()), run, {
        "owner": None, "x0": None, "push": np.zeros, "noise": lambda m: np.zeros((m, spec.steps)),
        "torque_limit": lambda m: np.full(m, params.max_ankle_torque)})))


def _fails_by(r: Rollout, xs, spec) -> list:
    """Per run: its fall reason and step (``"reason, step k"``), else ``not_recovered`` or ``ok``."""
    conv = converged(r, xs, spec)
    return [f"{torso.REASONS[int(c)]}, step {int(k)}" if not a else ("ok" if ok else "not_recovered")
            for a, c, k, ok in zip(r.alive, r.reason, r.fell_at, conv)]


def _basin_and_thresholds(pols, xs, grids, spec, params):
    """(basin masks (n, G), x* converged (n,)) and, per threshold metric, (value, first failing value, fails-by, next TOP rates).

    Next TOP rates: per policy, the first TOP rate after the limit value and
    after the first failing one (read for the pushes: the rate the controller
    first answers; nan where that push fell in its own step).

    Stage 1 of :func:`.core.scan_thresholds` runs the basin and the coarse
    scans in one loop, stage 2 the fine scans of each policy's first failing
    interval.
    """
    n, G = len(pols), grids[0].shape[0]
    basin = []

    def run(values):
        parts = {} if basin else {"basin": {"owner": np.repeat(np.arange(n), G), "x0": np.concatenate(grids)},
                                  "x*": {"owner": np.arange(n), "x0": xs}}
        parts.update({k: _experiment(k, v, xs, spec, params) for k, v in values.items()})
        res = _run_batch(pols, parts, spec, params)
        if not basin:
            r, eq = res.pop("basin"), res.pop("x*")
            basin.append((converged(r, xs[r.owner], spec).reshape(n, G), converged(eq, xs, spec)))
        out = {}
        for k, r in res.items():
            owner = r.owner
            m = values[k].shape[1]
            pay = None
            if k.startswith("push"):     # how each run fails, and the TOP rate the controller first answers
                pay = [list(zip(row, top)) for row, top in
                       zip(np.reshape(np.array(_fails_by(r, xs[owner], spec), dtype=object), (n, m)),
                           r.rates[:, 1].reshape(n, m))]
            out[k] = (_ok(k, r, owner, xs, spec, (n, m)), pay)
        return out

    ranges = {"push_forward": (0.0, spec.push_max), "push_backward": (0.0, spec.push_max),
              "noise": (0.0, spec.noise_max), "torque": (1.0, 0.0)}
    scans = scan_thresholds(ranges, run, spec.scan, spec.refine, rows=n)
    out = {}
    for k, sc in scans.items():
        why = ["beyond scan" if math.isnan(f) else (w[0] if w else "") for f, w in zip(sc.fail, sc.failing)]
        top = [(float(lim[1]), float(w[1]) if w else math.nan) if lim else None
               for lim, w in zip(sc.limit, sc.failing)]
        out[k] = (sc.value, sc.fail, why, top)
    return basin[0], out


def _mismatch_range(pols, xs, key, rng, spec, params) -> list:
    """(lo, hi) per policy: the outward geometric scan from 1 to each end of ``rng``, stopped at the first failure."""
    def run(active, s):
        sim = pert.ModelMismatch(**{key: s}).apply(params)
        return held(rollout(pols, active, xs[active], spec.steps, sim), xs[active], spec), None
    return outward_scan(len(pols), rng, spec.mismatch_points, run)[0]


def evaluate_library(library, spec: TorsoRobustnessSpec = TorsoRobustnessSpec(), params: TorsoParams = P,
                     progress=None) -> list:
    """Metrics of every policy (DP table) of ``library`` (a PolicyLibrary or a list of policies), in its order."""
    pols = list(getattr(library, "policies", library))
    return evaluate_laws({"dp": pols}, pols, spec, params, progress)["dp"]


def evaluate_laws(laws: dict, tables, spec: TorsoRobustnessSpec = TorsoRobustnessSpec(), params: TorsoParams = P,
                  progress=None) -> dict:
    """{controller: [TorsoRobustness per law]} of ``laws`` {controller: [law per policy of ``tables``]}.

    Every law of every controller runs in the same vectorised loops (the
    basin grid of each from its policy table's torso axis).  ``progress(kind,
    v)`` is called at the start of each stage; the stages cover all laws at
    once (``v`` None) except the simulator check and the terrain.
    """
    kinds, tables = list(laws), list(tables)
    pols = [law for k in kinds for law in laws[k]]
    note = progress or (lambda kind, v: None)
    note("equilibria", None)
    xs, _ = loop_equilibria(pols, params)
    note("basin and thresholds", None)
    grids = [basin_grid(p, spec, params) for p in tables] * len(kinds)
    (basin, at_eq), thr = _basin_and_thresholds(pols, xs, grids, spec, params)
    note("mass", None)
    mass = _mismatch_range(pols, xs, "mass_scale", spec.mass_range, spec, params)
    note("leg_length", None)
    leg = _mismatch_range(pols, xs, "leg_length_scale", spec.leg_range, spec, params)
    out = []
    for p, pol in enumerate(pols):
        e = pol.equilibrium
        res = TorsoRobustness(
            v=float(pol.v), forward_speed=float(e["forward_speed"]), x_star=tuple(float(a) for a in xs[p]),
            x_star_dp=(float(e["top_pitch_rate"]), float(e["top_torso_state"])),
            basin_fraction=float(basin[p].mean()), basin_count=int(basin[p].sum()),
            basin_mask=basin[p].reshape(spec.basin_rates, spec.basin_torso),
            basin_torso_axis=(float(grids[p][0, 1]), float(grids[p][-1, 1])), at_equilibrium=bool(at_eq[p]),
            push_forward=float(thr["push_forward"][0][p]), push_backward=float(thr["push_backward"][0][p]),
            push_forward_fails_by=thr["push_forward"][2][p], push_backward_fails_by=thr["push_backward"][2][p],
            push_forward_fail=float(thr["push_forward"][1][p]), push_backward_fail=float(thr["push_backward"][1][p]),
            push_forward_top=thr["push_forward"][3][p], push_backward_top=thr["push_backward"][3][p],
            push_forward_kick=rate_after_push(pol, xs[p], float(thr["push_forward"][0][p]), spec.push_phase, params),
            noise=float(thr["noise"][0][p]), torque_limit=float(thr["torque"][0][p]), mass=mass[p], leg_length=leg[p])
        if spec.sim_check and any(abs(res.v - v) < 1e-9 for v in spec.sim_check_v):
            note("sim_check", res.v)
            res.sim_checks = sim_checks(pol, res, spec, params)
        out.append(res)
    terrain_walks(pols, xs, out, spec, params, note)
    return split_by_controller(out, kinds, len(tables))


# --- seeded terrain (the 1 ms simulator) -----------------------------------------

def walk_terrain(policy, x0, terrain, n_steps: int, params: TorsoParams = P) -> tuple:
    """(steps walked, fall reason or '') of the closed loop on ``TorsoSimulator`` from x0 = (omega, psi, nu) on ``terrain``."""
    from walker_sim.simulator import TorsoSimulator
    sim = TorsoSimulator(_loose(params), *(float(a) for a in x0), terrain=terrain)

    def answer():
        phi, tau, psid = (float(a[0]) for a in actions([policy], [0], [sim.omega], [sim.psi], None, params))
        sim.set_action(phi, tau, psid)

    answer()
    why = run_on_simulator(sim, answer, n_steps, params.max_step_time, lambda ev: None,
                           timeout=torso.REASONS[torso.NO_TOP])
    return sim.step, why


def terrain_walks(pols, xs, results, spec: TorsoRobustnessSpec, params: TorsoParams = P, note=None) -> None:
    """Each result's ``terrain_walk`` (:func:`.core.terrain_walk` of :func:`walk_terrain`); none without amplitudes."""
    if not spec.terrain_amplitudes:
        return
    for pol, x, res in zip(pols, xs, results):
        if note:
            note("terrain", res.v)
        res.terrain_walk = terrain_walk(partial(walk_terrain, pol, x, params=params), spec.terrain_amplitudes,
                                        spec.terrain_seeds, spec.terrain_steps)


# --- the 1 ms simulator --------------------------------------------------------

def simulate_push(policy, x0, impulse: float, n_steps: int, params: TorsoParams = P, push_phase: float = 0.5):
    """Closed loop on the 1 ms TorsoSimulator from ``x0`` = (omega, psi, nu), pushed in the first step.

    Every step is the simulator's (``schedule_push(impulse, at_phase=push_phase)``);
    at ``push_phase == 0`` the TOP-range rule of :func:`pushed_step` applies
    too, on the simulator's own rate change.  A step without a TOP within
    ``max_step_time`` is ``no_top``.  Returns (TOP states (k, 2), fall reason or '').
    """
    from walker_sim.simulator import TorsoSimulator
    sim = TorsoSimulator(_loose(params), float(x0[0]), float(x0[1]), float(x0[2]))
    tops = [(float(x0[0]), float(x0[1]))]

    def answer():
        phi, tau, psid = (float(a[0]) for a in actions([policy], [0], [sim.omega], [sim.psi], None, params))
        phi, tau = pert.saturate_action(phi, tau, params)
        sim.set_action(phi, tau, psid)

    def top_range(ev):      # the TOP-range rule of pushed_step()
        if push_phase == 0.0 and len(tops) == 1 and sim.pushes_applied:
            pushed = x0[0] + sim.pushes_applied[0][2]
            if not 0.0 <= pushed <= params.max_pitch_rate:
                return torso.REASONS[torso.TOO_FAST if pushed > 0 else torso.FELL_BACK]
        return ""

    answer()
    if impulse != 0.0:
        sim.schedule_push(float(impulse), at_phase=push_phase)
    why = run_on_simulator(sim, answer, n_steps, params.max_step_time, lambda ev: tops.append((ev.pitch_rate, sim.psi)),
                           timeout=torso.REASONS[torso.NO_TOP], check=top_range)
    return np.array(tops), why


def sim_checks(policy, res: TorsoRobustness, spec: TorsoRobustnessSpec, params: TorsoParams = P) -> list:
    """Each push threshold and the first failing push beyond it, on the step-map loop and the 1 ms simulator.

    The pair brackets the threshold at the resolution of the fine scan (so
    the loop of the metric, pushed step on the simulator then the step map,
    recovers the first and not the second); here every step is the
    simulator's.  Returns [(label, metric's loop recovers, simulator
    recovers)].
    """
    runs = [(f"{name} {label} ({J:.3f} N s)", sgn * J)
            for name, sgn, pair in (("forward", 1.0, (res.push_forward, res.push_forward_fail)),
                                    ("backward", -1.0, (res.push_backward, res.push_backward_fail)))
            if 0.0 < pair[0] < pair[1] < math.inf for label, J in zip(("threshold", "first failing"), pair)]
    if not runs:
        return []
    xs = np.tile(res.x_star, (len(runs), 1))
    ok_map = converged(rollout([policy], np.zeros(len(runs), int), xs, spec.steps, params,
                               push=[J for _, J in runs], push_phase=spec.push_phase), xs, spec)
    out = []
    for (label, J), ok in zip(runs, ok_map):
        tops, why = simulate_push(policy, res.x_star, J, spec.steps, params, spec.push_phase)
        ok_sim = not why and abs(tops[-1, 0] - xs[0, 0]) <= spec.tol and abs(tops[-1, 1] - xs[0, 1]) <= spec.tol_torso
        out.append((label, bool(ok), bool(ok_sim)))
    return out


# --- report --------------------------------------------------------------------

def push_bounds(res: TorsoRobustness, params: TorsoParams = P) -> tuple:
    """(J lifting the TOP rate to max_pitch_rate, J reversing it), N s, for a push at the TOP instant at x*.

    The limits of the ``push_phase = 0`` push (a larger one is a fall at once).
    """
    d = float(torso.push_velocity_change(0.0, res.x_star[1], 1.0, params)[0])
    return (params.max_pitch_rate - res.x_star[0]) / d, res.x_star[0] / d


def lift_off_rate(theta: float, params: TorsoParams = P) -> float:
    """Pitch rate (rad/s) above which a point mass on a rigid leg at stance angle theta unloads its foot."""
    return math.sqrt(params.gravity * math.cos(theta) / params.leg_length)


def findings(results: list, spec: TorsoRobustnessSpec) -> list:
    """A few sentences computed from the results (nothing here is typed in by hand)."""
    n = len(results)

    ends = {"noise": spec.noise_max, "push_forward": spec.push_max, "push_backward": spec.push_max}

    def arg(attr, fn=min, unit="N s"):
        r = fn(results, key=lambda r: getattr(r, attr))
        return f"{_ge(getattr(r, attr), ends.get(attr, math.inf))} {unit} (v = {r.v:g})"

    def most(attr):
        names, counts = np.unique([getattr(r, attr).split(",")[0] for r in results], return_counts=True)
        return f"`{names[np.argmax(counts)]}` ({counts.max()}/{n})"

    shift = max(results, key=lambda r: abs(r.x_star[0] - r.x_star_dp[0]))
    nu = max(results, key=lambda r: abs(r.x_star[2]))
    fb = sum(r.push_backward < r.push_forward for r in results)
    out = [
        f"Policies converging from every initial TOP state of the grid: {sum(r.basin_fraction == 1.0 for r in results)}"
        f"/{n}; smallest basin {min(r.basin_fraction for r in results):.1%} (v = "
        f"{min(results, key=lambda r: r.basin_fraction).v:g}), mean "
        f"{np.mean([r.basin_fraction for r in results]):.1%}.",
        f"Largest forward push recovered ({_where(spec)}): smallest {arg('push_forward')}, largest "
        f"{arg('push_forward', max)}; backward: smallest {arg('push_backward')}, largest "
        f"{arg('push_backward', max)}. The backward limit is the smaller at {fb}/{n} speeds.",
        f"Beyond the limit the first failing push falls mostly by {most('push_forward_fails_by')} forward and "
        f"{most('push_backward_fails_by')} backward. " + _push_limits(results, spec),
    ]
    kick = _kick_text(results, spec)
    if kick:
        out.append(kick)
    return out + [
        f"TOP-noise sigma walked on every seed: smallest {arg('noise', unit='rad/s')}, largest "
        f"{arg('noise', max, 'rad/s')}.",
        f"Mass scale tolerated at every speed: {_inward(max(r.mass[0] for r in results), min(r.mass[1] for r in results))}x; "
        f"leg length {_inward(max(r.leg_length[0] for r in results), min(r.leg_length[1] for r in results))}x; "
        "torque-limit scale down to "
        f"{max(r.torque_limit for r in results):.3f} at every speed (the least tolerant: v = "
        f"{max(results, key=lambda r: r.torque_limit).v:g}).",
        f"Carrying the torso rate (the DP drops it) moves the TOP-rate fixed point by at most "
        f"{abs(shift.x_star[0] - shift.x_star_dp[0]):.4f} rad/s (v = {shift.v:g}) from the stored equilibrium; "
        f"the largest torso rate at TOP on the cycle is {nu.x_star[2]:.4f} rad/s (v = {nu.v:g}).",
    ]


def _where(spec: TorsoRobustnessSpec) -> str:
    if spec.push_phase == 0.0:
        return "at the TOP instant, after the action answering it"
    return f"at phase {spec.push_phase:g} of a step, its action committed"


def _push_limits(results: list, spec: TorsoRobustnessSpec) -> str:
    """What sets the push limits: the pushed step itself (a fall at step 0) or the controller's recovery."""
    res = spec.resolution(spec.push_max)
    n = len(results)
    step0 = {d: [getattr(r, f"push_{d}_fails_by").endswith(", step 0") for r in results]
             for d in ("forward", "backward")}
    f0, b0 = sum(step0["forward"]), sum(step0["backward"])
    text = (f"It falls in the pushed step itself (step 0, before the controller's first answer) at {f0}/{n} "
            f"speeds forward and {b0}/{n} backward")
    if f0 == b0 == n:
        text += (": every push below the limit is recovered, and the first failing one falls before the "
                 "controller answers, so the limits are those of the passive pushed step, not of the controller.")
    else:
        later = [f"{r.v:g}" + ("" if s_f else " fwd") + ("" if s_b else " back")
                 for r, s_f, s_b in zip(results, step0["forward"], step0["backward"]) if not (s_f and s_b)]
        text += f"; the controller's recovery sets the limit at v = {', '.join(later)}."
    fwd = [(r.push_forward_top[0], r.v) for r in results if math.isfinite(r.push_forward_top[0])]
    back = [(r.push_backward_top[0], r.v) for r in results if math.isfinite(r.push_backward_top[0])]
    if fwd and back:
        hi, lo = max(fwd), min(back)
        text += (f" After the limit push the controller first answers a TOP rate of up to {hi[0]:.3f} rad/s "
                 f"(forward, v = {hi[1]:g}) and down to {lo[0]:.3f} rad/s (backward, v = {lo[1]:g}), and recovers.")
    if spec.push_phase == 0.0:
        fwd_b = sum(push_bounds(r)[0] - r.push_forward <= res + 1e-9 and r.push_forward_fails_by == "too_fast, step 0"
                    for r in results)
        back_b = sum(push_bounds(r)[1] - r.push_backward <= res + 1e-9
                     and r.push_backward_fails_by == "fell_back, step 0" for r in results)
        text += (f" The forward limit is the lift-off push at {fwd_b}/{n} speeds and the backward one the "
                 f"reversing push at {back_b}/{n} (within the resolution, {res:.3f} N s)")
        text += (": the limit is the TOP state range [0, 3] rad/s, not the controller." if fwd_b == back_b == n
                 else ".")
    return text


def _kick_text(results: list, spec: TorsoRobustnessSpec, params: TorsoParams = P) -> str:
    """The pitch rate right after the forward limit push against the point-mass lift-off rate ('' at TOP)."""
    if spec.push_phase == 0.0:
        return ""
    k = [(r.push_forward_kick[1], lift_off_rate(r.push_forward_kick[0], params), r.v) for r in results
         if all(math.isfinite(a) for a in r.push_forward_kick)]
    if not k:
        return ""
    over = [v for w, lim, v in k if w > lim]
    text = (f"Right after the forward limit push the pitch rate is {min(w for w, _, _ in k):.2f}-"
            f"{max(w for w, _, _ in k):.2f} rad/s; a point mass on a rigid leg unloads its foot above "
            f"sqrt(g cos(theta) / l) = {min(l for _, l, _ in k):.2f}-{max(l for _, l, _ in k):.2f} rad/s there, "
            f"which neither the step map nor the simulator checks inside a step (only the next TOP rate, "
            f"against {params.max_pitch_rate:g} rad/s)")
    if len(over) == len(k):
        return text + ": it is exceeded at every speed, so the forward limits are upper bounds."
    if over:
        return text + (f": it is exceeded at {len(over)}/{len(k)} speeds (v = {', '.join(f'{v:g}' for v in over)}), "
                       "where the forward limit is an upper bound.")
    return text + ": it is not exceeded at any speed."


def format_report(results, spec: TorsoRobustnessSpec, seconds: float, command: str,
                  figure_prefix: str = "robustness_torso") -> str:
    """Markdown report of :func:`evaluate_laws`' results {controller: rows} (a list: the DP tables' rows).

    Where it compares controllers (any but the DP tables alone): a summary of
    one row per controller, then each controller's sections.
    """
    by_kind = by_controller(results)
    compared = list(by_kind) != ["dp"]
    rep = Report()
    add = rep.add
    at_top = spec.push_phase == 0.0
    add("# Robustness of the walker with a torso (paper Section V)", "")
    add(f"{rep.generated(command, seconds)}. Deterministic: the noise is seeded and everything else is "
        "the same floating-point operations, so a re-run on this build gives the same numbers.", "")
    if at_top:
        push = ("largest push on the hip at the TOP instant (after the action answering it; the step map, a pushed "
                "TOP rate out of [0, 3] rad/s a fall at once)")
    else:
        push = (f"largest push on the hip at phase {spec.push_phase:g} of the first step (the stance angle "
                f"{spec.push_phase:g} of the way from TOP to its touchdown angle phi/2: the step's action is "
                "committed and the controller first answers at the next TOP; the pushed step is integrated on the "
                "1 ms simulator, which decides whether it falls, the N - 1 steps after it on the step map)")
    add(f"For each DP policy, from its equilibrium TOP state x* = (pitch rate, torso angle), the closed loop of the "
        f"step map `walker_sim.models.torso.step_map` is run for N = {spec.steps} steps, carrying the torso rate at "
        "TOP into the next step as the 1 ms simulator does (the DP drops it: x* is the fixed point of the carried "
        f"loop, beside the DP's stored one). *Recovered* means no fall and within {spec.tol} rad/s and "
        f"{spec.tol_torso} rad of x* after N steps. Metrics: basin of attraction, {push}, TOP noise, model mismatch "
        "(definitions: module docstring of `walker_dp_controller.analysis.robustness.torso`). Thresholds: a scan "
        f"then a finer scan of the first failing interval ({spec.scan} then {spec.refine} points). Terrain is not "
        "covered by these step-map metrics (the step map is flat ground): it has its own section, on the 1 ms "
        "simulator.", "")
    if compared:
        add(rep.controllers_text(by_kind) + " Each row of a section is one policy (one speed) under that "
            "section's controller, from the fixed point x* of its own loop.", "")
    add(f"Protocol: `{spec.to_dict()}`", "")
    if compared:
        rep.summary(by_kind, [
            ("basin fraction mean / min", "---|", lambda rs: f"{np.mean([r.basin_fraction for r in rs]):.2f} / "
                                                             f"{min(r.basin_fraction for r in rs):.2f}"),
            ("x* converges", "---:|", lambda rs: f"{sum(r.at_equilibrium for r in rs)}/{len(rs)}"),
            ("push fwd min (N s)", "---:|", lambda rs: _ge(min(r.push_forward for r in rs), spec.push_max)),
            ("push back min (N s)", "---:|", lambda rs: _ge(min(r.push_backward for r in rs), spec.push_max)),
            ("noise sigma min (rad/s)", "---:|", lambda rs: _ge(min(r.noise for r in rs), spec.noise_max)),
            ("mass x (intersection)", "---|",
             lambda rs: _inward(max(r.mass[0] for r in rs), min(r.mass[1] for r in rs))),
            ("leg length x (intersection)", "---|",
             lambda rs: _inward(max(r.leg_length[0] for r in rs), min(r.leg_length[1] for r in rs))),
            ("torque limit x (max)", "---:|", lambda rs: f"{max(r.torque_limit for r in rs):.3f}"),
            *([("terrain walked min (mm)", "---:|", lambda rs: f"{min(r.terrain_walk.walked for r in rs) * 1000:g}")]
              if all(r.terrain_walk is not None for rs in by_kind.values() for r in rs) else [])],
            "Over all speeds: the least of each metric over the policies (the intersection of the mismatch "
            "ranges, the largest torque-limit scale needed); each controller's sections below.")
    for kind, results in by_kind.items():
        _controller_sections(rep, kind, compared, results, spec, figure_prefix)
    return rep.text()


def _controller_sections(rep: Report, kind: str, compared: bool, results: list, spec: TorsoRobustnessSpec,
                         figure_prefix: str):
    """The sections of one controller's rows: basin, pushes, noise and mismatch, terrain, findings, cross-check."""
    add = rep.add
    at_top = spec.push_phase == 0.0

    def title(t):
        return Report.controller_title(t, kind, compared)

    rep.section(title("Basin of attraction"), f"Grid: {spec.basin_rates} pitch rates over [0, 3] rad/s x {spec.basin_torso} "
                f"torso angles over the table's axis, torso at rest. ![basin](figures/{figure_prefix}_basin.png)")
    rep.policy_table(results, ["x* rate (rad/s)", "x* torso (rad)", "x* torso rate (rad/s)", "DP x* rate (rad/s)",
                               "basin fraction", "converging / grid"],
                     lambda i, r: [f"{r.x_star[0]:.4f}", f"{r.x_star[1]:.4f}", f"{r.x_star[2]:.4f}",
                                   f"{r.x_star_dp[0]:.4f}", f"{r.basin_fraction:.2f}",
                                   f"{r.basin_count} / {r.basin_mask.size}"], "---:|" * 6)
    rep.section(title("Largest push recovered"))
    where = "at the TOP instant" if at_top else f"at phase {spec.push_phase:g} of the first step"
    add(f"Push {where}. *Fails by*: what the first failing push does (fall reason and step, step 0 being the "
        "pushed step itself, or `not_recovered`). *Next TOP*: the first TOP pitch rate after the limit push / "
        "after the first failing push, the rate the controller first answers (`-`: that push fell in its own "
        "step, or none failed). " + ("" if at_top else
        "*Rate after push*: the pitch rate right after the forward limit push, at the stance angle in brackets "
        "(the step map and the simulator check the foot's load only through the next TOP rate). ") +
        ("*Lift-off / reversing push*: the push that takes the TOP rate at x* to 3 rad/s / to 0; a larger one is a "
         "fall at once (`too_fast` / `fell_back` at step 0: the TOP state leaves its range; the 1 ms simulator "
         "alone would not notice, see the module docstring). " if at_top else "") +
        f"`>=`: the end of the scan ({spec.push_max} N s). ![push](figures/{figure_prefix}_push.png)", "")

    def push_cells(i, r):
        if at_top:
            col = "{:.3f} / {:.3f}".format(*push_bounds(r))
        else:
            col = f"{_r(r.push_forward_kick[1], '.2f')} ({_r(r.push_forward_kick[0])} rad)"
        return [_ge(r.push_forward, spec.push_max), r.push_forward_fails_by,
                f"{_r(r.push_forward_top[0])} / {_r(r.push_forward_top[1])}", _ge(r.push_backward, spec.push_max),
                r.push_backward_fails_by, f"{_r(r.push_backward_top[0])} / {_r(r.push_backward_top[1])}", col]

    rep.policy_table(results, ["forward (N s)", "fails by", "next TOP (rad/s)", "backward (N s)", "fails by",
                               "next TOP (rad/s)",
                               "lift-off / reversing push (N s)" if at_top else "rate after fwd push (rad/s)"],
                     push_cells, "---:|---|---:|---:|---|---:|---:|")
    rep.section(title("TOP noise and model mismatch tolerated"))
    add(f"Noise: largest sigma (rad/s) walked on {spec.seeds} seeds (`>=`: end of the scan, {spec.noise_max}). "
        f"Mismatch: scale ranges walked without a fall holding the speed within {spec.speed_band:.0%}, on a "
        f"geometric grid of {spec.mismatch_points} point(s) from 1 to each end of mass {spec.mass_range} and leg "
        f"length {spec.leg_range} (an end value: no failure found up to it); torque limit: smallest scale.")
    add("")
    rep.policy_table(results, ["noise sigma (rad/s)", "mass x", "leg length x", "torque limit x"],
                     lambda i, r: [_ge(r.noise, spec.noise_max), _inward(*r.mass), _inward(*r.leg_length),
                                   f"{r.torque_limit:.3f}"], "---:|" * 4)
    rep.terrain(results, title("Seeded random terrain (1 ms simulator)"))
    rep.findings(findings(results, spec), title("Findings"))
    checks = [(f"{kind} v={r.v:g}" if compared else f"v={r.v:g}", c) for r in results for c in r.sim_checks]
    rep.cross_check(checks, lambda agree, n: (
        f"Each push threshold and the first failing push of its fine scan re-run with every step on "
        f"`TorsoSimulator` (`schedule_push(J, at_phase={spec.push_phase:g})`, "
        f"v in {sorted({r.v for r in results if r.sim_checks})}): the outcome (recovered or not) agrees with the "
        "metric's loop " + ("(the step map) " if at_top else "(pushed step on the simulator, then the step map) ")
        + f"in **{agree} of {n}** runs."), title=title("Cross-check on the 1 ms simulator"))


def write_figures(results, spec: TorsoRobustnessSpec, out_dir, prefix: str = "robustness_torso") -> list:
    """``<prefix>_push.png`` and ``<prefix>_basin.png`` in ``out_dir`` (results: as :func:`format_report`'s)."""
    by_kind = by_controller(results)
    compared = list(by_kind) != ["dp"]
    figs = Figures(out_dir)
    first = next(iter(by_kind.values()))
    s = [r.forward_speed for r in first]
    bounds = []
    if spec.push_phase == 0.0:
        bounds = [(s, [push_bounds(r)[0] for r in first], "k:", "lift-off push (TOP rate 3 rad/s)", None),
                  (s, [push_bounds(r)[1] for r in first], "k-.", "reversing push (TOP rate 0)", None)]
    series = []
    for kind, rows in by_kind.items():
        name, color = (f"{kind} ", COLORS.get(kind, "k")) if compared else ("", None)
        series += [([r.forward_speed for r in rows], [r.push_forward for r in rows], "o-", f"{name}forward recovered",
                    color),
                   ([r.forward_speed for r in rows], [r.push_backward for r in rows], "s--",
                    f"{name}backward recovered", color)]
    figs.lines(f"{prefix}_push.png", "push on the hip at TOP (N s)" if spec.push_phase == 0.0 else
               f"push on the hip at phase {spec.push_phase:g} of a step (N s)",
               f"Largest push recovered within {spec.steps} steps (torso walker)", series + bounds)
    panels = [(kind, r) for kind, rows in by_kind.items() for r in rows]
    cols = min(6, len(panels))
    rows = -(-len(panels) // cols)
    fig, axes = figs.plt.subplots(rows, cols, figsize=(2.2 * cols, 2.2 * rows + 0.6), squeeze=False, sharex=True,
                                  sharey=True)
    for a in axes.ravel()[len(panels):]:
        a.axis("off")
    for a, (kind, r) in zip(axes.ravel(), panels):
        lo, hi = r.basin_torso_axis
        dw, ds = 1.5 / (spec.basin_rates - 1), 0.5 * (hi - lo) / (spec.basin_torso - 1)   # half cells
        a.imshow(r.basin_mask.T, origin="lower", aspect="auto", cmap="Blues", vmin=0, vmax=1.4,
                 extent=(-dw, 3 + dw, lo - ds, hi + ds))
        a.plot(r.x_star[0], r.x_star[1], "r+", ms=8)
        a.set_title(f"{kind + ' ' if compared else ''}v = {r.v:g}: {r.basin_fraction:.1%}", fontsize=8)
    for a in axes[-1]:
        a.set_xlabel("TOP rate (rad/s)", fontsize=8)
    for a in axes[:, 0]:
        a.set_ylabel("torso (rad)", fontsize=8)
    fig.suptitle(f"Basin of attraction (blue: within {spec.tol} rad/s, {spec.tol_torso} rad of x* (+) after "
                 f"{spec.steps} steps)", fontsize=9)
    figs.save(fig, f"{prefix}_basin.png")
    return figs.written
