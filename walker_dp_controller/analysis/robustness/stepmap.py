"""Robustness of any walker on its own step map and 1 ms simulator, through the problem interface.

The metrics module a walker's problem module names with ``ROBUSTNESS =
"walker_dp_controller.analysis.robustness.stepmap"`` (the walker with leg
mass does); nothing here is written for one walker.  What it reads:

* the problem (:func:`walker_dp_controller.problems.get_problem`): the state
  and action names, :meth:`~.problems.base.Problem.fixed_point` (x*, u*) of
  each policy's equilibrium and :meth:`~.problems.base.Problem.step_result`,
  the model's vectorised step map with its failure codes, for a given
  (possibly mismatched) parameter set;
* the problem module's ``CLOSED_LOOP.observe`` (the TOP state read from the
  1 ms simulator) and ``MISMATCH`` ({"mass": fields, "leg_length": fields}:
  the parameters scaled together by a mass or a length mismatch);
* the registry: the body's 1 ms simulator (``simulator_for``) and its
  hooks' flags (``terrain``), the model's ``REASONS``.

For each policy and controller type (the DP tables by default), from the
policy's equilibrium TOP state ``x*``, the closed loop is

    a_k = law(x_k + (noise_k, 0, ...)),   x_{k+1} = step_map(x_k, a_k)

and a fall is any non-zero reason of the step map (a TOP state outside the
model's ranges included: ``invalid``).

=================  ============================================================
metric             definition (from x*, N = ``steps`` steps)
=================  ============================================================
push (fwd / back)  largest horizontal impulse J (N s) on the hip at phase
                   ``push_phase`` of the first step (the action is already
                   committed) such that every smaller scanned push is
                   recovered: no fall and the TOP pitch rate within ``tol``
                   of x*'s after N steps.  The pushed step is one step of the
                   1 ms simulator (``schedule_push(J, at_phase=...)``,
                   ``run_to_top``; a TOP pitch rate above ``max_pitch_rate``
                   there is ``too_fast``, as in the step map), the other N - 1
                   the step-map loop, batched over candidates and policies
noise              largest std sigma (rad/s) of Gaussian noise on the TOP
                   pitch rate the controller sees (``TopNoise``), walked N
                   steps without a fall on every seed
torque limit       smallest scale of the ankle-torque limit walked N steps
                   without a fall with the mean TOP rate of the last 10 steps
                   within ``speed_band`` of x* (commands saturate there)
mass / leg length  range of the simulated scale (the ``MISMATCH`` fields scaled
                   together), containing 1, walked likewise; the controller
                   keeps its tables.  Scanned outwards on a geometric grid,
                   one step-map loop per scale with every policy in it
=================  ============================================================

Push, noise and torque thresholds are a scan of the whole range then a finer
scan of the first failing interval (:func:`.core.scan_thresholds`).  With
``sim_check`` the push thresholds of a few policies (and the first failing
push beyond each) are re-run on the 1 ms simulator for all N steps.  Terrain
is run only where the body's simulator takes it (``SimulatorHooks.terrain``);
a walker that refuses terrain gets a line saying so.  Everything is seeded
and deterministic.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from walker_sim import walkers
from .core import Figures, PolicyResult, Report, SpecBase, Threshold, by_controller, closed_loop, holds_speed, \
    lookup_rows, outward_scan, run_on_simulator, scan_thresholds, split_by_controller, unit_noise

CONTROLLERS = ("dp",)      # compared by default: the DP tables (``--controllers`` adds the linear laws)
COLORS = {"dp": "C0", "gain_scheduled": "C1", "lqr": "C2"}
REPORT_STEM = "robustness_{policy_dir}"


@dataclass(frozen=True)
class StepMapRobustnessSpec(SpecBase):
    """Protocol of the report (defaults: the full report; :meth:`quick` for tests)."""

    tol: float = 0.03               # rad/s, TOP pitch rate "at the equilibrium"
    steps: int = 20                 # N, steps of every closed loop
    push_max: float = 3.0           # N s, scan range
    push_phase: float = 0.5         # fraction of the stance angle from TOP to touchdown
    noise_max: float = 1.5          # rad/s, scan range
    seeds: int = 3                  # noise seeds 0 .. seeds-1
    speed_band: float = 0.2         # torque / mismatch: mean TOP rate of the last 10 steps within this of x*
    mass_range: tuple = (0.25, 4.0)  # scan range of the mass scale
    leg_range: tuple = (0.5, 2.0)   # scan range of the leg-length scale
    mismatch_points: int = 4        # geometric grid points from 1 to each end of a range
    scan: int = 16                  # points of the coarse scan
    refine: int = 11                # points of the fine scan
    sim_check: bool = True          # re-run push thresholds on the 1 ms simulator
    sim_check_v: tuple = (1.0, 5.0, 10.0)  # policies (v) re-run there

    QUICK = dict(steps=6, seeds=2, push_max=1.0, mass_range=(0.8, 1.25), leg_range=(0.9, 1.1), mismatch_points=1,
                 scan=5, refine=3, sim_check=False)
    NO_SIM_CHECK = dict(sim_check=False)


Spec = StepMapRobustnessSpec


@dataclass
class StepMapRobustness(PolicyResult):
    """Metrics of one policy (see the module docstring)."""

    x_star: tuple                    # TOP state at the equilibrium, table order
    push_forward: Threshold = None   # N s
    push_backward: Threshold = None
    noise: Threshold = None          # rad/s
    torque_limit: Threshold = None   # smallest scale walked (scanned 1 -> 0)
    mass: tuple = (1.0, 1.0)         # scale range walked
    leg_length: tuple = (1.0, 1.0)
    mass_fails_by: tuple = ("", "")  # (below, above): how the first failing scale fails ('' none in the scan)
    leg_length_fails_by: tuple = ("", "")
    model: str = ""                  # the walker (registry name)


class _Walker:
    """What the metrics read of one walker: its problem, model, simulator body and mismatch fields."""

    def __init__(self, model: str):
        from ...problems import get_problem, module_of
        self.model = model
        self.problem = get_problem(model)
        self.params = self.problem.params
        mod = module_of(model)
        self.observe = mod.CLOSED_LOOP.observe
        self.mismatch = dict(getattr(mod, "MISMATCH", {}))
        w = walkers.get(model)
        self.body = w.body
        self.title = w.summary
        self.reasons = w.model_module().REASONS
        self.torque_index = self.problem.action_names.index("ankle_torque")
        from walker_sim.simulator import simulator_class
        self.sim_class = simulator_class(self.body)
        self.terrain = bool(self.sim_class.hooks_class.terrain)

    def reason(self, code) -> str:
        return self.reasons[int(code)]

    def scaled(self, kind: str, scale: float):
        """The parameters with the ``MISMATCH[kind]`` fields scaled by ``scale``."""
        return replace(self.params, **{f: getattr(self.params, f) * scale for f in self.mismatch[kind]})

    def actions(self, laws, owner, obs, torque_limit=None) -> np.ndarray:
        """(n, m) actions of ``laws[owner[i]]`` at ``obs[i]`` (the ankle torque saturated at ``torque_limit``)."""
        a = lookup_rows(laws, owner, obs)
        u = np.stack([np.asarray(a[n], dtype=float) for n in self.problem.action_names], axis=1)
        lim = self.params.max_ankle_torque if torque_limit is None else np.asarray(torque_limit, dtype=float)
        u[:, self.torque_index] = np.clip(u[:, self.torque_index], -lim, lim)
        return u

    def loop(self, laws, owner, x0, n_steps: int, noise=None, torque_limit=None, params=None):
        """N closed loops of the step map (:func:`.core.closed_loop`); ``noise`` (N, n_steps) on the pitch rate seen."""
        owner = np.asarray(owner, dtype=int)
        tl = None if torque_limit is None else np.asarray(torque_limit, dtype=float)

        def step(k, i, x):
            obs = x.copy()
            if noise is not None:
                obs[:, 0] = np.clip(obs[:, 0] + noise[i, k], 0.0, self.params.max_pitch_rate)
            u = self.actions(laws, owner[i], obs, None if tl is None else tl[i])
            nxt, _, code = self.problem.step_result(x, u, params)
            return nxt, code

        return closed_loop(np.asarray(x0, dtype=float), n_steps, step)

    def simulator(self, x, params=None):
        sim = self.sim_class(self.params if params is None else params)
        sim.reset(float(x[0]), *(float(v) for v in x[1:]))
        return sim

    def top_state(self, sim, ev) -> np.ndarray:
        return np.array(self.observe(sim, ev.pitch_rate), dtype=float)

    def pushed_step(self, laws, owner, x0, impulse, push_phase: float):
        """One 1 ms simulator step per row from TOP state ``x0[i]``, pushed by ``impulse[i]`` N s.

        Returns (next TOP states (n, d), nan where fell; reason codes (n,)).
        """
        owner = np.asarray(owner, dtype=int)
        x0 = np.asarray(x0, dtype=float)
        u = self.actions(laws, owner, x0)
        nxt, code = np.full(x0.shape, np.nan), np.zeros(len(x0), np.int8)
        p = self.params
        for i in range(len(x0)):
            sim = self.simulator(x0[i])
            sim.set_action(*u[i])
            if impulse[i] != 0.0:
                sim.schedule_push(float(impulse[i]), at_phase=push_phase)
            ev = sim.run_to_top(p.max_step_time)
            if ev is None or ev.kind != "top":
                code[i] = self.reasons.index(sim.fall_reason) if sim.fall_reason in self.reasons else \
                    self.reasons.index("no_top")
            elif ev.pitch_rate > p.max_pitch_rate:
                code[i] = self.reasons.index("too_fast")
            else:
                nxt[i] = self.top_state(sim, ev)
        return nxt, code


# --- the metrics ---------------------------------------------------------------------

def _fails_by(walker, alive, reason, fell_at, recovered, first_step_code=None) -> list:
    out = []
    for j in range(alive.size):
        if first_step_code is not None and first_step_code[j]:
            out.append(f"{walker.reason(first_step_code[j])}, step 0")
        elif not alive[j]:
            out.append(f"{walker.reason(reason[j])}, step {int(fell_at[j]) + (first_step_code is not None)}")
        else:
            out.append("ok" if recovered[j] else "not_recovered")
    return out


def _push_scan(walker, laws, stars, spec) -> dict:
    """Forward and backward push thresholds of every law in one batch per scan stage."""
    n = len(laws)
    tol = spec.tol

    def run(vals):
        names = list(vals)
        owner, J, x0 = [], [], []
        for k in names:
            sgn = 1.0 if k == "forward" else -1.0
            m = vals[k].shape[1]
            owner.append(np.repeat(np.arange(n), m))
            J.append(sgn * vals[k].reshape(-1))
            x0.append(np.repeat(stars, m, axis=0))
        owner, J, x0 = np.concatenate(owner), np.concatenate(J), np.concatenate(x0)
        after, code = walker.pushed_step(laws, owner, x0, J, spec.push_phase)
        start = np.where(code[:, None] == 0, after, stars[owner])
        lp = walker.loop(laws, owner, start, spec.steps - 1)
        alive = lp.alive & (code == 0)
        ok = alive & (np.abs(lp.final[:, 0] - stars[owner, 0]) <= tol)
        why = _fails_by(walker, alive, lp.reason, lp.fell_at, ok, code)
        out, lo = {}, 0
        for k in names:
            m = vals[k].shape[1]
            sl = slice(lo, lo + n * m)
            out[k] = (ok[sl].reshape(n, m), np.array(why[sl], dtype=object).reshape(n, m).tolist())
            lo += n * m
        return out

    return scan_thresholds({"forward": (0.0, spec.push_max), "backward": (0.0, spec.push_max)}, run,
                           spec.scan, spec.refine, rows=n)


def _nominal_scan(walker, laws, stars, spec) -> dict:
    """Noise and torque-limit thresholds of every law, both metrics in one step-map loop per stage."""
    n, S = len(laws), spec.seeds
    base = unit_noise(S, spec.steps)

    def run(vals):
        parts = []      # (name, owner, x0, noise, torque limit)
        if "noise" in vals:
            m = vals["noise"].shape[1]
            sig = np.repeat(vals["noise"].reshape(-1), S)
            parts.append(("noise", np.repeat(np.arange(n), m * S), sig[:, None] * np.tile(base, (n * m, 1)),
                          np.full(n * m * S, walker.params.max_ankle_torque)))
        if "torque" in vals:
            m = vals["torque"].shape[1]
            parts.append(("torque", np.repeat(np.arange(n), m), np.zeros((n * m, spec.steps)),
                          vals["torque"].reshape(-1) * walker.params.max_ankle_torque))
        owner = np.concatenate([p[1] for p in parts])
        lp = walker.loop(laws, owner, stars[owner], spec.steps, noise=np.concatenate([p[2] for p in parts]),
                         torque_limit=np.concatenate([p[3] for p in parts]))
        held = holds_speed(lp.alive, lp.states[..., 0], stars[owner, 0], spec.speed_band)
        out, lo = {}, 0
        for name, own, _, _ in parts:
            sl = slice(lo, lo + own.size)
            lo += own.size
            if name == "noise":
                m = vals["noise"].shape[1]
                alive = lp.alive[sl].reshape(n, m, S)
                codes = lp.reason[sl].reshape(n, m, S)
                why = [[walker.reason(codes[p, j][~alive[p, j]][0]) if not alive[p, j].all() else "ok"
                        for j in range(m)] for p in range(n)]
                out[name] = (alive.all(axis=2), why)
            else:
                m = vals["torque"].shape[1]
                ok = held[sl]
                why = [walker.reason(c) if not a else ("ok" if h else "speed_off_band")
                       for a, c, h in zip(lp.alive[sl], lp.reason[sl], ok)]
                out[name] = (ok.reshape(n, m), np.array(why, dtype=object).reshape(n, m).tolist())
        return out

    return scan_thresholds({"noise": (0.0, spec.noise_max), "torque": (1.0, 0.0)}, run, spec.scan, spec.refine,
                           rows=n)


def _mismatch(walker, laws, stars, kind: str, lo_hi: tuple, spec) -> tuple:
    """(lo, hi) scale walked by every law, and how the first failing scale below / above fails ('' none)."""
    def run(idx, s):
        lp = walker.loop(laws, idx, stars[idx], spec.steps, params=walker.scaled(kind, s))
        ok = holds_speed(lp.alive, lp.states[..., 0], stars[idx, 0], spec.speed_band)
        return ok, [walker.reason(lp.reason[j]) if not lp.alive[j] else "speed_off_band" for j in range(len(idx))]
    return outward_scan(len(laws), lo_hi, spec.mismatch_points, run)


def _sim_run(walker, law, x_star, impulse, spec) -> bool:
    """The push case on the 1 ms simulator for all N steps: recovered (no fall, within tol)."""
    sim = walker.simulator(x_star)
    state = {"x": np.asarray(x_star, dtype=float)}

    def answer():
        sim.set_action(*walker.actions([law], [0], state["x"][None])[0])

    answer()
    sim.schedule_push(float(impulse), at_phase=spec.push_phase)

    def on_top(ev):
        state["x"] = walker.top_state(sim, ev)

    def check(ev):
        return "too_fast" if ev is not None and ev.kind == "top" and ev.pitch_rate > walker.params.max_pitch_rate \
            else ""

    why = run_on_simulator(sim, answer, spec.steps, walker.params.max_step_time, on_top, check=check)
    return not why and abs(state["x"][0] - x_star[0]) <= spec.tol


def evaluate_library(library, controllers=CONTROLLERS, spec: StepMapRobustnessSpec = StepMapRobustnessSpec(),
                     progress=None) -> dict:
    """{controller: [StepMapRobustness per policy, by ascending speed]} of ``library`` (a PolicyLibrary)."""
    from .core import controller_laws
    return evaluate_laws(controller_laws(library, controllers), library.policies, spec, progress)


def evaluate_laws(laws: dict, tables, spec: StepMapRobustnessSpec = StepMapRobustnessSpec(), progress=None) -> dict:
    """{controller: [StepMapRobustness per law]}: every law of every controller type in the same batches."""
    kinds = list(laws)
    walker = _Walker(tables[0].model)
    flat = [law for k in kinds for law in laws[k]]
    stars = np.array([walker.problem.fixed_point(law.equilibrium)[0] for law in flat])
    pushes = _push_scan(walker, flat, stars, spec)
    if progress:
        progress("pushes", None)
    nominal = _nominal_scan(walker, flat, stars, spec)
    if progress:
        progress("noise, torque limit", None)
    mass, mass_why = _mismatch(walker, flat, stars, "mass", spec.mass_range, spec)
    leg, leg_why = _mismatch(walker, flat, stars, "leg_length", spec.leg_range, spec)
    if progress:
        progress("mismatch", None)
    rows = []
    for i, law in enumerate(flat):
        r = StepMapRobustness(float(law.v), float(law.equilibrium["forward_speed"]), tuple(stars[i]),
                              pushes["forward"].threshold(i), pushes["backward"].threshold(i),
                              nominal["noise"].threshold(i), nominal["torque"].threshold(i),
                              mass[i], leg[i], mass_why[i], leg_why[i], walker.model)
        if spec.sim_check and any(abs(law.v - v) < 1e-9 for v in spec.sim_check_v):
            for label, t in (("forward", r.push_forward), ("backward", r.push_backward)):
                sgn = 1.0 if label == "forward" else -1.0
                for what, J, expect in (("limit", t.value, True), ("first failing", t.fail, False)):
                    if J is None or J == 0.0:
                        continue
                    r.sim_checks.append((f"{label} push {what} {J:.3f} N s", expect,
                                         _sim_run(walker, law, stars[i], sgn * J, spec)))
        rows.append(r)
    return split_by_controller(rows, kinds, len(flat) // len(kinds))


# --- the report ------------------------------------------------------------------

def format_report(results, spec: StepMapRobustnessSpec, seconds: float, command: str, stem: str) -> str:
    results = by_controller(results)
    kinds = list(results)
    first = results[kinds[0]]
    walker = _Walker(first[0].model)
    names = walker.problem.state_names
    rep = Report()
    add = rep.add
    add(f"# Robustness of the {walker.title}", "")
    add(f"{rep.generated(command, seconds)} (2-core machine); deterministic: rerunning gives the same numbers. "
        "Pure core only: the generic step-map metrics (`walker_dp_controller/analysis/robustness/stepmap.py`) "
        "on this walker's own step map and 1 ms simulator.", "")
    add(rep.controllers_text(kinds) + " Each row is one policy (one speed), started at its own equilibrium TOP "
        f"state x* = ({', '.join(names)}).", "")

    def span(rs, attr):
        vals = [getattr(r, attr).value for r in rs]
        return f"{min(vals):.3f}-{max(vals):.3f}"

    finds = []
    for k in kinds:
        rs = results[k]
        finds.append(f"`{k}`: largest push recovered {span(rs, 'push_forward')} N s forward and "
                     f"{span(rs, 'push_backward')} N s backward over the speeds; TOP-noise sigma tolerated "
                     f"{span(rs, 'noise')} rad/s; smallest torque-limit scale walked "
                     f"{span(rs, 'torque_limit')}; mass scale walked at every speed "
                     f"{max(r.mass[0] for r in rs):.2f}-{min(r.mass[1] for r in rs):.2f}x, leg length "
                     f"{max(r.leg_length[0] for r in rs):.2f}-{min(r.leg_length[1] for r in rs):.2f}x.")
    weakest = min(first, key=lambda r: r.push_backward.value)
    finds.append(f"The weakest backward push is at v = {weakest.v:g} ({weakest.push_backward.value:.3f} N s, "
                 f"beyond it: {weakest.push_backward.fails_by}).")
    if not walker.terrain:
        finds.append("Terrain: not run; this walker's simulator refuses uneven ground (its hooks' `terrain` "
                     "flag is off), so the report has no terrain section.")
    rep.findings(finds)
    rep.section("Protocol")
    add(f"* Closed loop: the model's vectorised step map, N = {spec.steps} steps from x*; a fall is any failure "
        "reason of the step map (a TOP state outside the model's ranges included).")
    add(f"* Push: a horizontal impulse on the hip at phase {spec.push_phase} of the first step (the action is "
        f"committed), that step on the 1 ms simulator, then N - 1 step-map steps; recovered = no fall and the "
        f"TOP pitch rate within {spec.tol} rad/s of x*'s; scanned over [0, {spec.push_max}] N s ({spec.scan} "
        f"points, then {spec.refine}: resolution {spec.resolution(spec.push_max):.4f} N s).")
    add(f"* TOP noise: Gaussian noise of std sigma on the pitch rate the controller sees (`TopNoise`, seeds "
        f"0-{spec.seeds - 1}); tolerated = no fall in N steps on every seed; scanned over [0, {spec.noise_max}] "
        "rad/s.")
    add(f"* Torque limit: the ankle-torque limit scaled (commands saturate there); walked = no fall in N steps "
        f"and the mean TOP rate of the last 10 steps within {spec.speed_band:.0%} of x*; scanned from 1 to 0.")
    add(f"* Model mismatch: the simulated masses ({', '.join(walker.mismatch.get('mass', ()))}) or lengths "
        f"({', '.join(walker.mismatch.get('leg_length', ()))}) scaled together, the controller keeping its "
        f"tables; walked as for the torque limit; {spec.mismatch_points} geometric points from 1 to each end of "
        f"mass x{spec.mass_range}, leg length x{spec.leg_range}.")
    if not walker.terrain:
        add("* Terrain: refused by this walker (`walker_sim model:=...` rejects a terrain), so not measured.")
    add("")

    def table(title, header, cell, *notes):
        rep.section(title, *notes)
        rep.policy_table(first, ["x* " + ", ".join(names)] + [f"{k}{header}" for k in kinds],
                         lambda i, row: [", ".join(f"{v:.3f}" for v in row.x_star)]
                         + [cell(results[k][i]) for k in kinds], "---|" + "---|" * len(kinds))

    table("Largest push recovered", " fwd / back (N s; fails by)",
          lambda r: f"{r.push_forward.cell()} / {r.push_backward.cell()}",
          "A cell: the largest push with every smaller scanned one recovered, then how the first failing push "
          "fails (the fall reason and its step, or `not_recovered`); `>=`: nothing failed in the scan.",
          f"![push](figures/{stem}_push.png)")
    table("TOP noise tolerated", " sigma (rad/s; fails by)", lambda r: r.noise.cell())
    table("Model mismatch tolerated", " mass x / leg length x / torque limit x",
          lambda r: (f"{r.mass[0]:.2f}-{r.mass[1]:.2f} / {r.leg_length[0]:.2f}-{r.leg_length[1]:.2f} / "
                     f"{r.torque_limit.value:.2f}"),
          "Scale ranges (simulated / nominal) walked without a fall and holding the speed; an end of a scan "
          f"range (mass {spec.mass_range}, leg length {spec.leg_range}) means no failure was found up to it.",
          f"![mismatch](figures/{stem}_mismatch.png)")
    rep.summary(results, [
        ("push fwd min (N s)", "---:|", lambda rs: f"{min(r.push_forward.value for r in rs):.3f}"),
        ("push back min (N s)", "---:|", lambda rs: f"{min(r.push_backward.value for r in rs):.3f}"),
        ("noise sigma min (rad/s)", "---:|", lambda rs: f"{min(r.noise.value for r in rs):.3f}"),
        ("torque limit max (scale)", "---:|", lambda rs: f"{max(r.torque_limit.value for r in rs):.2f}"),
        ("mass range (intersection)", "---|",
         lambda rs: f"{max(r.mass[0] for r in rs):.2f}-{min(r.mass[1] for r in rs):.2f}")])
    rep.cross_check(
        [(f"{k} v={r.v:g}", c) for k in kinds for r in results[k] for c in r.sim_checks],
        lambda agree, n: (
            f"The push limits and first failing pushes of the policies v = "
            f"{', '.join(f'{v:g}' for v in spec.sim_check_v)}, re-run for all {spec.steps} steps on the 1 ms "
            f"simulator (the closed loop answering every TOP): recovered as the scan says in **{agree} of {n}** "
            "runs."), limit=10)
    return rep.text()


def write_figures(results, spec: StepMapRobustnessSpec, out_dir, stem: str) -> list:
    """``<stem>_push.png`` and ``<stem>_mismatch.png`` in ``out_dir``."""
    results = by_controller(results)
    figs = Figures(out_dir)
    kinds = list(results)

    def speeds(k):
        return [r.forward_speed for r in results[k]]

    series = []
    for k in kinds:
        series.append((speeds(k), [r.push_forward.value for r in results[k]], "o-", f"{k} forward", COLORS.get(k)))
        series.append((speeds(k), [r.push_backward.value for r in results[k]], "s--", f"{k} backward",
                       COLORS.get(k)))
    figs.lines(f"{stem}_push.png", "largest push recovered (N s)",
               f"Pushes on the hip at phase {spec.push_phase} of a step, recovered within {spec.steps} steps", series)
    figs.mismatch(f"{stem}_mismatch.png", f"Model mismatch walked {spec.steps} steps with the nominal controller",
                  [(speeds(k), [r.mass for r in results[k]], [r.leg_length for r in results[k]],
                    [r.torque_limit.value for r in results[k]], k, COLORS.get(k, "k")) for k in kinds])
    return figs.written
