"""Robustness of the planar walker's control laws: pure metrics and the ``walker_dp robustness`` report.

For each policy of a library and each controller type (``dp``,
``gain_scheduled``, ``lqr``, built by :class:`.control_laws.LawFactory`),
all from the policy's own equilibrium ``x*`` (TOP pitch rate, rad/s) unless
stated, with the closed loop ``x_{k+1} = f(x_k, law(x_k + noise_k))``:

=================  ============================================================
metric             definition
=================  ============================================================
basin              initial TOP pitch rates x0 in [0, 3] rad/s from which the
                   loop is within ``tol`` of x* after ``basin_steps`` steps,
                   without a fall
push (fwd / back)  largest horizontal impulse on the hip (N s) at phase
                   ``push_phase`` of the first step (the stance angle halfway
                   from TOP to touchdown: the action is already committed)
                   such that every smaller push is recovered: no fall and
                   within ``tol`` of x* after ``push_steps`` steps
terrain            largest amplitude a (m) of seeded random ground (each
                   step's height change i.i.d. uniform in [-a, a],
                   :meth:`walker_sim.perturbations.Terrain.random`) walked for
                   ``terrain_steps`` steps without a fall on every seed
mass / leg length  range of the simulated mass (leg length) scale, containing
                   1, over which ``mismatch_steps`` steps are walked without a
                   fall and the mean TOP rate of the last 10 steps stays
                   within ``speed_band`` (20 %) of x* (the controller keeps
                   its nominal tables)
torque limit       smallest scale of the ankle-torque limit walked likewise
                   (commands saturate at the scaled limit)
noise              largest std sigma (rad/s) of Gaussian noise on the TOP
                   pitch rate the controller sees
                   (:class:`walker_sim.perturbations.TopNoise`) walked for
                   ``noise_steps`` steps without a fall on every seed
=================  ============================================================

Thresholds are found by a scan of the whole range then a finer scan of the
first failing interval (:func:`.core.threshold`; resolution given in the
report), so "largest" means the largest value below which everything passed.  The loop uses the exact
vectorised step map :func:`walker_sim.perturbations.perturbed_step_map`; a
sample of the thresholds is re-run on the 1 ms simulator (:func:`simulate`)
and must give the same outcome.  Everything is seeded and deterministic.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from walker_sim import perturbations as pert
from walker_sim.models.planar import PlanarParams
from ...control_laws import CONTROLLER_TYPES
from .core import Figures, PolicyResult, Report, SpecBase, bracket, closed_loop, controller_laws, ge, holds_speed, \
    intervals, most_common, run_on_simulator, threshold, unit_noise

P = PlanarParams()
CONTROLLERS = CONTROLLER_TYPES    # the control laws compared by default (the other walkers: the DP tables)
REPORT_STEM = "robustness"        # docs/robustness.md, figures/robustness_*.png: the first report


@dataclass(frozen=True)
class RobustnessSpec(SpecBase):
    """Protocol of the report (defaults: the full report; :meth:`quick` for tests)."""

    tol: float = 0.03               # rad/s, "at the equilibrium"
    basin_points: int = 151         # initial TOP rates over [0, 3] rad/s
    basin_steps: int = 100
    push_phase: float = 0.5         # fraction of the stance angle from TOP to touchdown
    push_steps: int = 30            # steps allowed to recover
    push_max: float = 4.0           # N s, scan range
    terrain_steps: int = 100
    terrain_max: float = 0.12       # m, scan range
    mismatch_steps: int = 100
    mass_range: tuple = (0.1, 10.0)  # scan range of the mass scale
    leg_range: tuple = (0.25, 4.0)  # scan range of the leg-length scale
    speed_band: float = 0.2         # mismatch: mean TOP rate of the last 10 steps within this fraction of x*
    noise_steps: int = 100
    noise_max: float = 1.5          # rad/s, scan range
    noise_rms_sigma: float = 0.05   # rad/s, sigma at which the RMS tracking error is reported
    seeds: int = 10                 # seeds 0 .. seeds-1 for terrain and noise
    scan: int = 61                  # points of the coarse scan
    refine: int = 41                # points of the fine scan
    sim_check: bool = True          # re-run the push and terrain thresholds on the 1 ms simulator

    QUICK = dict(basin_points=31, basin_steps=60, push_steps=20, terrain_steps=40, mismatch_steps=40,
                 noise_steps=40, seeds=3, scan=21, refine=11, sim_check=False)
    NO_SIM_CHECK = dict(sim_check=False)


Spec = RobustnessSpec


# --- vectorised closed loop -----------------------------------------------------

@dataclass
class Rollout:
    """Outcome of N closed-loop runs (arrays of length N)."""

    final: np.ndarray      # rad/s, TOP pitch rate after the last step (nan if fell)
    alive: np.ndarray      # bool, no fall
    reason: np.ndarray     # int8, walker_sim.perturbations.REASONS code of the fall (0 = none)
    fell_at: np.ndarray    # step index of the fall (-1 = none)
    trajectory: np.ndarray | None = None  # (N, n_steps + 1) TOP rates when recorded


def _actions(law, x):
    a = law.lookup(np.asarray(x, dtype=float)[:, None])
    return np.asarray(a["step_angle"], dtype=float).reshape(-1), np.asarray(a["ankle_torque"], dtype=float).reshape(-1)


def rollout(law, x0, n_steps: int, params: PlanarParams = P, height_changes=None, push=0.0,
            push_phase: float = 0.5, noise=None, mass=None, leg_length=None, max_ankle_torque=None,
            record: bool = False) -> Rollout:
    """Run N closed loops at once for ``n_steps`` steps.

    ``x0`` (N,) initial TOP rates (rad/s); ``height_changes`` (N, n_steps) m
    per step; ``push`` (N,) N s on the first step at ``push_phase``; ``noise``
    (N, n_steps) rad/s added to what the law sees (clipped to [0, 3]);
    ``mass``, ``leg_length``, ``max_ankle_torque`` (N,) simulated values.
    """
    zeros = np.zeros(np.size(x0))

    def step(k, i, x):
        xs = x[:, 0]
        obs = xs if noise is None else np.clip(xs + noise[:, k], 0.0, params.max_pitch_rate)
        phi, tau = _actions(law, obs)
        r = pert.perturbed_step_map(xs, phi, tau, params,
                                    zeros if height_changes is None else height_changes[:, k],
                                    push if k == 0 else 0.0, push_phase, mass, leg_length, max_ankle_torque)
        return r.next_pitch_rate, r.reason

    loop = closed_loop(np.reshape(x0, -1), n_steps, step, dead=0.5)     # every row, a fixed batch shape
    rates = np.ascontiguousarray(loop.states[..., 0].T).T     # (N, n_steps + 1), steps outermost in memory
    return Rollout(rates[:, -1], loop.alive, loop.reason, loop.fell_at, rates if record else None)


def basin(law, x_star: float, spec: RobustnessSpec = RobustnessSpec(), params: PlanarParams = P):
    """(grid, converged mask) over initial TOP rates in [0, 3] rad/s."""
    grid = np.linspace(0.0, params.max_pitch_rate, spec.basin_points)
    r = rollout(law, grid, spec.basin_steps, params)
    return grid, r.alive & (np.abs(r.final - x_star) <= spec.tol)


def max_push(law, x_star: float, direction: int, spec: RobustnessSpec = RobustnessSpec(),
             params: PlanarParams = P):
    """Largest push (N s, magnitude) in ``direction`` (+1 forward, -1 backward) recovered; and what fails beyond."""
    sgn = 1.0 if direction > 0 else -1.0

    def ok(J):
        r = rollout(law, np.full(J.size, x_star), spec.push_steps, params, push=sgn * J, push_phase=spec.push_phase)
        return r.alive & (np.abs(r.final - x_star) <= spec.tol)

    val, fail = threshold(ok, 0.0, spec.push_max, spec.scan, spec.refine)
    why = "beyond scan"
    if fail is not None:
        r = rollout(law, [x_star], spec.push_steps, params, push=sgn * fail, push_phase=spec.push_phase)
        why = (pert.REASONS[int(r.reason[0])] if not r.alive[0]
               else "not_recovered" if abs(r.final[0] - x_star) > spec.tol else "ok")
    return val, why


def step_push_limit(law, x_star: float, direction: int, spec: RobustnessSpec = RobustnessSpec(),
                    params: PlanarParams = P) -> float:
    """Largest push (N s) in ``direction`` that the pushed step itself survives (reaches its next TOP).

    The action of that step is committed before the push, so this bounds
    :func:`max_push` for every controller with the same action at x*.
    """
    sgn = 1.0 if direction > 0 else -1.0
    phi, tau = _actions(law, [x_star])

    def ok(J):
        return ~pert.perturbed_step_map(x_star, phi[0], tau[0], params, push=sgn * J,
                                        push_phase=spec.push_phase).fell

    return threshold(ok, 0.0, spec.push_max, spec.scan, spec.refine)[0]


def _terrain(seeds: int, n_steps: int) -> np.ndarray:
    """Unit-amplitude terrain height changes of seeds 0 .. seeds - 1, (seeds, n_steps)."""
    return np.array([pert.Terrain.random(1.0, s).height_changes(n_steps) for s in range(seeds)])


def _all_seeds_ok(law, x_star, values, base, n_steps, params, key):
    """True per value when every seed walks ``n_steps`` with ``key`` = value * base (seeds x steps)."""
    S = base.shape[0]
    v = np.repeat(values, S)
    scaled = v[:, None] * np.tile(base, (values.size, 1))
    r = rollout(law, np.full(v.size, x_star), n_steps, params, **{key: scaled})
    return r.alive.reshape(values.size, S).all(axis=1), r


def max_terrain(law, x_star, spec: RobustnessSpec = RobustnessSpec(), params: PlanarParams = P):
    """Largest random-terrain amplitude (m) walked on every seed; and the fall beyond it."""
    base = _terrain(spec.seeds, spec.terrain_steps)

    def ok(a):
        return _all_seeds_ok(law, x_star, a, base, spec.terrain_steps, params, "height_changes")[0]

    val, fail = threshold(ok, 0.0, spec.terrain_max, spec.scan, spec.refine)
    why = "beyond scan"
    if fail is not None:
        _, r = _all_seeds_ok(law, x_star, np.array([fail]), base, spec.terrain_steps, params, "height_changes")
        codes = r.reason[~r.alive]
        why = pert.REASONS[int(np.bincount(codes).argmax())] if codes.size else "ok"
    return val, why


def max_noise(law, x_star, spec: RobustnessSpec = RobustnessSpec(), params: PlanarParams = P):
    """Largest TOP-noise sigma (rad/s) walked on every seed, and the RMS TOP-rate error at spec.noise_rms_sigma."""
    base = unit_noise(spec.seeds, spec.noise_steps)

    def ok(s):
        return _all_seeds_ok(law, x_star, s, base, spec.noise_steps, params, "noise")[0]

    val, _ = threshold(ok, 0.0, spec.noise_max, spec.scan, spec.refine)
    r = rollout(law, np.full(spec.seeds, x_star), spec.noise_steps, params,
                noise=spec.noise_rms_sigma * base, record=True)
    rms = float(np.sqrt(np.nanmean((r.trajectory[:, 1:] - x_star) ** 2))) if r.alive.all() else math.nan
    return val, rms


def mismatch_range(law, x_star, which: str, spec: RobustnessSpec = RobustnessSpec(), params: PlanarParams = P):
    """(lo, hi) scale of ``mass`` or ``leg_length`` (``torque``: (lo, 1)) around 1 that is tolerated.

    Tolerated: no fall in ``spec.mismatch_steps`` steps from x* and the mean
    TOP rate of the last 10 steps within ``spec.speed_band`` of x*.
    """
    nominal = {"mass": params.mass, "leg_length": params.leg_length, "max_ankle_torque": params.max_ankle_torque}
    key = {"mass": "mass", "leg_length": "leg_length", "torque": "max_ankle_torque"}[which]

    def ok(scale):
        r = rollout(law, np.full(scale.size, x_star), spec.mismatch_steps, params,
                    **{key: scale * nominal[key]}, record=True)
        return holds_speed(r.alive, r.trajectory, x_star, spec.speed_band)

    rng = {"mass": spec.mass_range, "leg_length": spec.leg_range, "torque": (0.0, 1.0)}[which]
    lo = threshold(ok, 1.0, rng[0], spec.scan, spec.refine)[0]
    hi = 1.0 if which == "torque" else threshold(ok, 1.0, rng[1], spec.scan, spec.refine)[0]
    return lo, hi


# --- the 1 ms simulator --------------------------------------------------------

def simulate(law, perturbations: pert.Perturbations, x0: float, n_steps: int, params: PlanarParams = P,
             max_time: float = 10.0):
    """Closed loop on the 1 ms simulator with ``perturbations``; returns (TOP rates, fall reason or '').

    At each TOP the law sees ``perturbations.observe(step, rate)`` and the
    command is saturated to the simulated torque limit.
    """
    sim = perturbations.make_simulator(params, x0)
    rates = [x0]

    def answer():
        obs = perturbations.observe(sim.step, rates[-1], hi=params.max_pitch_rate)
        phi, tau = _actions(law, [obs])
        sim.set_action(*pert.saturate_action(float(phi[0]), float(tau[0]), sim.params))

    answer()
    why = run_on_simulator(sim, answer, n_steps, max_time, lambda ev: rates.append(ev.pitch_rate))
    return np.array(rates), why


def _sim_checks(law, x_star, push_fwd, push_back, terrain_a, spec, params):
    """Re-run the scenarios just below and above the push/terrain thresholds on the 1 ms simulator.

    Returns a list of (scenario, vectorised outcome, simulator outcome).
    """
    out = []
    for sgn, a in bracket({1: push_fwd, -1: push_back, 0: terrain_a}):
        if sgn == 0:
            rates, why = simulate(law, pert.Perturbations.from_seed(0, terrain_amplitude=a), x_star,
                                  spec.terrain_steps, params)
            r = rollout(law, [x_star], spec.terrain_steps, params, height_changes=a * _terrain(1, spec.terrain_steps))
            out.append((f"terrain {a:.4f} m seed 0", bool(r.alive[0]), not why))
            continue
        j = sgn * a
        pz = pert.Perturbations(0, pushes=(pert.Push(j, at_phase=spec.push_phase),))
        rates, why = simulate(law, pz, x_star, spec.push_steps, params)
        sim_ok = not why and abs(rates[-1] - x_star) <= spec.tol
        r = rollout(law, [x_star], spec.push_steps, params, push=j, push_phase=spec.push_phase)
        out.append((f"push {j:+.3f} N s", bool(r.alive[0] and abs(r.final[0] - x_star) <= spec.tol), sim_ok))
    return out


# --- the report ----------------------------------------------------------------

@dataclass
class PolicyRobustness(PolicyResult):
    x_star: float
    step_angle: float
    clearance: float            # m, swing-foot height at TOP at the equilibrium: l (1 - cos phi*)
    step_limit_forward: float   # N s, largest forward push the pushed step itself survives (action committed)
    step_limit_backward: float  # N s, same backward
    energy_climb: float         # m, x*^2 l / (2 g): the climb paid by the TOP kinetic energy
    basin_fraction: float
    basin_intervals: list
    push_forward: float
    push_forward_fails_by: str
    push_backward: float
    push_backward_fails_by: str
    terrain: float
    terrain_fails_by: str
    mass: tuple
    leg_length: tuple
    torque_limit: float
    noise: float
    noise_rms: float


def evaluate_law(law, spec: RobustnessSpec = RobustnessSpec(), params: PlanarParams = P) -> PolicyRobustness:
    """All metrics for one law (an ActiveLaw with ``lookup``, ``v`` and ``equilibrium``)."""
    e = law.equilibrium
    x_star = float(e["top_pitch_rate"])
    grid, mask = basin(law, x_star, spec, params)
    pf, pf_why = max_push(law, x_star, +1, spec, params)
    pb, pb_why = max_push(law, x_star, -1, spec, params)
    ta, ta_why = max_terrain(law, x_star, spec, params)
    noise, rms = max_noise(law, x_star, spec, params)
    phi = float(e["step_angle"])
    res = PolicyRobustness(
        float(law.v), float(e["forward_speed"]), x_star, phi,
        float(pert.clearance(phi, params.leg_length)),
        step_push_limit(law, x_star, +1, spec, params), step_push_limit(law, x_star, -1, spec, params),
        x_star ** 2 * params.leg_length ** 2 / (2 * params.gravity),
        float(mask.mean()), intervals(grid, mask),
        pf, pf_why, pb, pb_why, ta, ta_why, mismatch_range(law, x_star, "mass", spec, params),
        mismatch_range(law, x_star, "leg_length", spec, params),
        mismatch_range(law, x_star, "torque", spec, params)[0], noise, rms)
    if spec.sim_check:
        res.sim_checks = _sim_checks(law, x_star, pf, pb, ta, spec, params)
    return res


def evaluate_library(library, controllers=CONTROLLER_TYPES, spec: RobustnessSpec = RobustnessSpec(),
                     params: PlanarParams = P, progress=None) -> dict:
    """{controller: [PolicyRobustness per policy, by ascending speed]}."""
    return evaluate_laws(controller_laws(library, controllers), library.policies, spec, params, progress)


def evaluate_laws(laws: dict, tables, spec: RobustnessSpec = RobustnessSpec(), params: PlanarParams = P,
                  progress=None) -> dict:
    """{controller: [PolicyRobustness per law]} of :func:`.core.controller_laws`' laws; ``progress(kind, v)`` after each.

    ``tables``: the library's policies (the other walkers' basin grids come
    from them; here unused).
    """
    out = {}
    for kind, row in laws.items():
        out[kind] = []
        for law in row:
            out[kind].append(evaluate_law(law, spec, params))
            if progress:
                progress(kind, law.v)
    return out


#: The note of a report comparing two policy sets (``walker_dp robustness --compare-policies``).
COMPARED = (" Two policy sets side by side, paired by design velocity v: the lead columns (speed, x*, step "
            "angle, clearance, energy climb) and the slow-walking finding are the first set's; each set's "
            "policy starts at its own equilibrium (both sets' equilibria: `docs/terrain_design.md`).")


def format_report(results: dict, spec: RobustnessSpec, seconds: float, command: str,
                  stem: str = "robustness") -> str:
    """Markdown report of :func:`evaluate_library`'s results (figures ``figures/<stem>_*.png``)."""
    kinds = list(results)
    first = results[kinds[0]]
    rep = Report()
    add = rep.add
    add("# Robustness of the planar walker", "")
    add(f"{rep.generated(command, seconds)} (2-core machine); deterministic: rerunning gives "
        "the same numbers. Pure core only (`walker_dp_controller/analysis/robustness/planar.py`, "
        "`walker_sim/perturbations.py`). The torso and roll walkers have their own reports "
        "(`docs/robustness_torso.md`, `docs/robustness_roll.md`).", "")
    add(rep.controllers_text(kinds) + " Each row is one policy (one speed), started at its own equilibrium TOP "
        "pitch rate x*." + (COMPARED if "@" in kinds[0] else ""), "")
    rep.findings(findings(results, spec))
    rep.section("Protocol")
    add(f"* Tolerance: within {spec.tol} rad/s of x*.")
    add(f"* Basin: {spec.basin_points} initial TOP rates over [0, 3] rad/s; converged = no fall and within "
        f"tolerance after {spec.basin_steps} steps.")
    add(f"* Push: a horizontal impulse on the hip mass at phase {spec.push_phase} of the first step "
        f"(the stance angle {spec.push_phase} of the way from TOP to touchdown, so the step's action is "
        f"already committed); delta omega = J cos(theta) / (m l). Recovered = no fall and within tolerance "
        f"after {spec.push_steps} steps. Largest push such that every smaller one recovers, scanned over "
        f"[0, {spec.push_max}] N s ({spec.scan} points, then {spec.refine} in the first failing interval: "
        f"resolution {spec.resolution(spec.push_max):.4f} N s).")
    add(f"* Terrain: `Terrain.random(a, seed)` (each step's height change i.i.d. uniform in [-a, a]), "
        f"seeds 0-{spec.seeds - 1}; walked = no fall in {spec.terrain_steps} steps on every seed; "
        f"resolution {spec.resolution(spec.terrain_max) * 1000:.2f} mm.")
    add(f"* Model mismatch: the simulated mass, leg length or ankle-torque limit scaled while the "
        f"controller keeps its nominal tables (commands saturate at the scaled limit); tolerated = no fall "
        f"in {spec.mismatch_steps} steps and the mean TOP rate of the last 10 steps within "
        f"{spec.speed_band:.0%} of x* (the speed is still held); scan ranges mass x{spec.mass_range}, "
        f"leg length x{spec.leg_range}, torque limit x(0, 1).")
    add(f"* TOP noise: Gaussian noise of std sigma on the TOP pitch rate the controller sees "
        f"(`TopNoise(sigma, seed)`, seeds 0-{spec.seeds - 1}); tolerated = no fall in {spec.noise_steps} "
        f"steps on every seed; the RMS TOP-rate error is at sigma = {spec.noise_rms_sigma} rad/s.")
    add("* Every loop uses the exact step map with the perturbation "
        "(`perturbed_step_map`, equal to the 1 ms simulator to 1e-13 rad/s)"
        + ("; the push and terrain thresholds are re-run on the 1 ms simulator (last section)." if spec.sim_check
           else "."), "")

    def table(title, header, cell, *notes, lead=(("x* (rad/s)", lambda r: f"{r.x_star:.3f}"),)):
        """A section of one row per policy: the ``lead`` columns, then ``cell`` of each controller."""
        rep.section(title, *notes)
        rep.policy_table(first, [c for c, _ in lead] + [f"{k}{header}" for k in kinds],
                         lambda i, row: [f(row) for _, f in lead] + [cell(results[k][i]) for k in kinds],
                         "---:|" * len(lead) + "---|" * len(kinds))

    def pushes(r):
        return f"{ge(r.push_forward, spec.push_max)} / {ge(r.push_backward, spec.push_max)}"

    table("Basin of attraction", " (fraction; converging x0 rad/s)",
          lambda r: f"{r.basin_fraction:.2f}; "
                    + (", ".join(f"{a:.2f}-{b:.2f}" for a, b in r.basin_intervals) or "none"),
          f"![basin](figures/{stem}_basin.png)")
    table("Largest push recovered", " fwd / back (N s)", pushes,
          "Beyond the limit the first failing push falls as: forward mostly "
          + _most(results, "push_forward_fails_by") + " (the next TOP rate would exceed 3 rad/s: the foot "
          "lifts off), backward mostly " + _most(results, "push_backward_fails_by") + ". The column *pushed-step "
          "limit* is the largest push that the pushed step itself survives with the equilibrium action "
          "(`step_push_limit`): no controller acts inside the pushed step, so no law with that action can "
          "do better; a law reaching it recovers everything the physics allows.", f"![push](figures/{stem}_push.png)",
          lead=(("x* (rad/s)", lambda r: f"{r.x_star:.3f}"), ("pushed-step limit fwd / back (N s)", lambda r:
                f"{ge(r.step_limit_forward, spec.push_max)} / {ge(r.step_limit_backward, spec.push_max)}")))
    table(f"Terrain amplitude walked for {spec.terrain_steps} steps", " (mm; fails by)",
          lambda r: f"{r.terrain * 1000:.1f}; {r.terrain_fails_by}",
          "*Clearance* `l (1 - cos phi*)` is the swing foot's height at TOP at the equilibrium "
          "step angle: a step up higher than the clearance of the step taken trips the walker, a step "
          "down deeper misses the foothold (see `docs/planar_model.md`). *Energy climb* "
          "`l^2 x*^2 / (2 g)` is the rise the TOP kinetic energy pays for (the ankle adds work on top): "
          "the falls are `no_top` (a step up the walker cannot get over) long before the clearance.",
          f"![terrain](figures/{stem}_terrain.png)",
          lead=(("clearance (mm)", lambda r: f"{r.clearance * 1000:.1f}"),
                ("energy climb (mm)", lambda r: f"{r.energy_climb * 1000:.1f}")))
    table("Model mismatch tolerated", " mass x / leg length x / torque limit x",
          lambda r: (f"{r.mass[0]:.2f}-{r.mass[1]:.2f} / {r.leg_length[0]:.2f}-{r.leg_length[1]:.2f} / "
                     f">= {r.torque_limit:.2f}"),
          f"Scale ranges (simulated / nominal) walked without a fall and holding the speed within "
          f"{spec.speed_band:.0%}; an end of a scan range (mass {spec.mass_range}, leg length {spec.leg_range}) "
          f"means no failure was found up to it.\n\n![mismatch](figures/{stem}_mismatch.png)")
    table("TOP noise tolerated", " sigma (rad/s); RMS error at %g" % spec.noise_rms_sigma,
          lambda r: f"{ge(r.noise, spec.noise_max)}; " + (f"{r.noise_rms:.3f}" if np.isfinite(r.noise_rms)
                                                           else "falls"),
          f"`>=` marks the end of the scan (no fall found up to {spec.noise_max} rad/s). The RMS error is over "
          f"all steps and seeds at sigma = {spec.noise_rms_sigma} rad/s; *falls* where some seed falls at "
          "that sigma.\n\n"
          f"![noise](figures/{stem}_noise.png)")
    rep.summary(results, [
        ("basin fraction mean / min", "---|", lambda rs: f"{np.mean([r.basin_fraction for r in rs]):.2f} / "
                                                         f"{min(r.basin_fraction for r in rs):.2f}"),
        ("push fwd min (N s)", "---:|", lambda rs: f"{min(r.push_forward for r in rs):.3f}"),
        ("push back min (N s)", "---:|", lambda rs: f"{min(r.push_backward for r in rs):.3f}"),
        ("terrain min (mm)", "---:|", lambda rs: f"{min(r.terrain for r in rs) * 1000:.1f}"),
        ("mass range (intersection)", "---|",
         lambda rs: f"{max(r.mass[0] for r in rs):.2f}-{min(r.mass[1] for r in rs):.2f}"),
        ("noise sigma min (rad/s)", "---:|", lambda rs: f"{min(r.noise for r in rs):.3f}")])
    rep.cross_check(
        [(f"{k} v={r.v:g}", c) for k in kinds for r in results[k] for c in r.sim_checks],
        lambda agree, n: (
            f"Each push threshold at 0.97x and 1.03x, and each terrain threshold at 0.97x and 1.03x (seed 0), "
            f"re-run on the 1 ms RK4 simulator (`analysis.robustness.planar.simulate`, pushes scheduled with "
            f"`Simulator.schedule_push(at_phase=...)`, terrain passed to `Simulator`): the outcome (recovered / "
            f"walked or not) agrees with the step-map loop in **{agree} of {n}** runs."), limit=10)
    return rep.text()


def findings(results: dict, spec: RobustnessSpec) -> list:
    """A few sentences computed from the results (nothing here is typed in by hand)."""
    kinds = list(results)
    n = len(results[kinds[0]])

    def each(fn):
        return "; ".join(f"`{k}` {fn(results[k])}" for k in kinds)

    res = spec.resolution(spec.push_max)

    def at_limit(attr, lim):
        return lambda rs: f"{sum(getattr(r, lim) - getattr(r, attr) <= 1.5 * res for r in rs)}/{n}"

    def span(attr, scale=1.0, fmt=".3f"):
        return lambda rs: (f"{min(getattr(r, attr) for r in rs) * scale:{fmt}}-"
                           f"{max(getattr(r, attr) for r in rs) * scale:{fmt}}")

    out = [
        "Policies converging from every initial TOP rate in [0, 3] rad/s: "
        + each(lambda rs: f"{sum(r.basin_fraction == 1.0 for r in rs)}/{n} "
                          f"(smallest basin {min(r.basin_fraction for r in rs):.0%})") + ".",
        "Speeds at which the largest push recovered equals the pushed-step limit (the most any law with the "
        "equilibrium action can recover), forward: " + each(at_limit("push_forward", "step_limit_forward"))
        + "; backward: " + each(at_limit("push_backward", "step_limit_backward")) + ".",
        "Largest push recovered over the speeds (N s), forward: " + each(span("push_forward"))
        + "; backward: " + each(span("push_backward")) + ".",
        f"Random terrain amplitude walked for {spec.terrain_steps} steps (mm, min-max over the speeds): "
        + each(span("terrain", 1000.0, ".1f")) + ".",
        "Mass scale tolerated at every speed: "
        + each(lambda rs: f"{max(r.mass[0] for r in rs):.2f}-{min(r.mass[1] for r in rs):.2f}x")
        + "; smallest TOP-noise sigma tolerated (rad/s): " + each(lambda rs: f"{min(r.noise for r in rs):.3f}")
        + ".",
    ]
    slow = results[kinds[0]][0]
    out.append(f"Slow walking is the fragile regime: at v = {slow.v:g} ({slow.forward_speed:.2f} m/s) the TOP "
               f"kinetic energy pays for a climb of only {slow.energy_climb * 1000:.1f} mm, and a backward push "
               f"of {slow.step_limit_backward:.3f} N s is the most the pushed step survives.")
    return out


def _most(results, attr) -> str:
    return f"`{most_common([getattr(r, attr) for rs in results.values() for r in rs])}`"


COLORS = {"dp": "C0", "gain_scheduled": "C1", "lqr": "C2"}
_SECOND = {"dp": "C3", "gain_scheduled": "C4", "lqr": "C5"}     # the second set of a comparison


def _color(label: str, first: str) -> str:
    """A result label's colour: its controller's; ``kind@set`` labels of the second set get their own."""
    kind, _, where = label.partition("@")
    return COLORS.get(kind, "k") if not where or where == first else _SECOND.get(kind, "k")


def write_figures(results: dict, spec: RobustnessSpec, out_dir, stem: str = "robustness") -> list:
    """``<stem>_{basin,push,terrain,mismatch,noise}.png`` in ``out_dir``."""
    figs = Figures(out_dir)
    plt = figs.plt
    kinds = list(results)
    first_set = kinds[0].partition("@")[2]

    def speeds(k):
        return np.array([r.forward_speed for r in results[k]])

    # basin: one panel per controller, converging initial rates per policy (bars span +-half a grid step)
    half = 1.5 / (spec.basin_points - 1)
    fig, axes = plt.subplots(1, len(kinds), figsize=(4.2 * len(kinds), 4.5), sharey=True, squeeze=False)
    for ax, k in zip(axes[0], kinds):
        for r in results[k]:
            for a, b in r.basin_intervals:
                ax.plot([max(a - half, 0.0), min(b + half, 3.0)], [r.forward_speed] * 2, color=_color(k, first_set),
                        lw=4, solid_capstyle="butt")
            ax.plot(r.x_star, r.forward_speed, "k|", ms=9)
        ax.set_xlim(0, 3)
        ax.set_title(k)
        ax.set_xlabel("initial TOP pitch rate (rad/s)")
    axes[0][0].set_ylabel("equilibrium forward speed (m/s)")
    fig.suptitle(f"Basin of attraction (bars: converge within {spec.tol} rad/s in {spec.basin_steps} steps; "
                 "|: equilibrium)", fontsize=9)
    figs.save(fig, f"{stem}_basin.png")

    def series(label, fn, style):
        return [(speeds(k), [fn(r) for r in results[k]], style, f"{k} {label}".strip(), _color(k, first_set))
                for k in kinds]

    figs.lines(f"{stem}_push.png", "largest push recovered (N s)",
               f"Pushes on the hip at phase {spec.push_phase} of a step, recovered within {spec.push_steps} steps",
               [s for k_s in zip(series("forward", lambda r: r.push_forward, "o-"),
                                 series("backward", lambda r: r.push_backward, "s--")) for s in k_s])
    first = results[kinds[0]]
    figs.lines(f"{stem}_terrain.png", "terrain amplitude a (mm)",
               f"Random terrain (height change per step in [-a, a]) walked {spec.terrain_steps} steps, "
               f"{spec.seeds} seeds",
               [(speeds(k), [r.terrain * 1000 for r in results[k]], "o-", k, _color(k, first_set)) for k in kinds]
               + [([r.forward_speed for r in first], [r.clearance * 1000 for r in first], "k:",
                   "clearance l(1 - cos phi*) at x*", None)])

    figs.mismatch(f"{stem}_mismatch.png",
                  f"Model mismatch walked {spec.mismatch_steps} steps with the nominal controller",
                  [(speeds(k), [r.mass for r in results[k]], [r.leg_length for r in results[k]],
                    [r.torque_limit for r in results[k]], k, _color(k, first_set)) for k in kinds])

    figs.lines(f"{stem}_noise.png", "TOP noise sigma tolerated (rad/s)",
               f"Gaussian noise on the TOP pitch rate seen by the controller, {spec.noise_steps} steps, "
               f"{spec.seeds} seeds", series("", lambda r: r.noise, "o-"))
    return figs.written
