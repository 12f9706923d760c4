"""Flat-ground vs terrain-aware planar policies: what the DP changes when it designs for rough ground.

``walker_dp terrain-design`` writes ``docs/terrain_design.md`` and its figure
from two planar policy sets (default: the shipped ``policies/planar`` and
``policies/planar_terrain``), paired by design velocity v:

* the equilibrium of each policy on flat ground (TOP rate x*, step angle,
  ankle torque, speed) and its **energy margin**: the climb the TOP kinetic
  energy pays for, ``l^2 x*^2 / (2 g)``, and the largest single step up that
  the equilibrium step survives (``up_step``: the ankle's work included,
  bisection on ``perturbed_step_map``), with the ankle's work per step
  ``tau* phi*`` (J);
* the Fig. 6 schedule on flat ground (steps to settle, both sets);
* the steps walked before a fall on seeded random ground (1 ms simulator,
  standing start, the nearest policy to one commanded speed), seeds x amplitudes.

Pure: no ROS.  The figure: step-angle and ankle-torque laws of three design
velocities, the equilibrium speed and the energy margin against v.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from walker_sim import perturbations as pert
from walker_sim.models.planar import PlanarParams
from walker_sim.simulator import Simulator
from ..closed_loop import format_settle_table, run_schedule, settle_table

P = PlanarParams()
LAW_VS = (0.5, 1.5, 5.0)          # design velocities whose laws the figure shows
AMPLITUDES = (0.022, 0.024, 0.026, 0.028, 0.030)
SEEDS = tuple(range(10))


def up_step_limit(x_star: float, step_angle: float, ankle_torque: float, params: PlanarParams = P,
                  hi: float = 0.3, iters: int = 50) -> float:
    """Largest foothold rise dh (m) the step (x*, phi, tau) survives (bisection on the exact step map)."""
    def ok(dh):
        return not bool(pert.perturbed_step_map(x_star, step_angle, ankle_torque, params, height_change=dh).fell)
    lo = 0.0
    if not ok(lo):
        return 0.0
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def strategy_row(policy, params: PlanarParams = P) -> dict:
    """Equilibrium and energy margin of one policy (flat ground)."""
    e = policy.equilibrium
    x, phi, tau = float(e["top_pitch_rate"]), float(e["step_angle"]), float(e["ankle_torque"])
    return {"v": float(policy.v), "speed": float(e["forward_speed"]), "x_star": x, "step_angle": phi,
            "ankle_torque": tau, "step_time": float(e["step_time"]),
            "energy_climb": params.leg_length ** 2 * x * x / (2.0 * params.gravity),
            "up_step": up_step_limit(x, phi, tau, params), "ankle_work": tau * phi,
            "clearance": float(pert.clearance(phi, params.leg_length))}


def strategy_rows(flat, terrain, params: PlanarParams = P) -> list:
    """(flat row, terrain row) per design velocity of both libraries (paired by v)."""
    if [p.v for p in flat.policies] != [p.v for p in terrain.policies]:
        raise ValueError("the two policy sets must have the same design velocities")
    return [(strategy_row(a, params), strategy_row(b, params)) for a, b in zip(flat.policies, terrain.policies)]


def steps_before_fall(policy, amplitude: float, seed: int, steps: int = 100, params: PlanarParams = P) -> int:
    """Steps walked from standing on ``Terrain.random(amplitude, seed)`` before a fall (``steps`` if none)."""
    sim = Simulator(params, 0.0, terrain=pert.Terrain.random(amplitude, seed) if amplitude > 0 else None)
    for k in range(steps):
        sim.set_action(*policy.action(sim.last_top_rate))
        ev = sim.run_to_top(10.0)
        if ev is None or ev.kind != "top":
            return k
    return steps


def nearest(library, speed: float):
    """The policy the controller's ``speed_mode:=nearest`` runs for a speed command."""
    return min(library.policies, key=lambda p: abs(p.equilibrium["forward_speed"] - speed))


def walk_table(libraries: dict, speed: float, amplitudes=AMPLITUDES, seeds=SEEDS, steps: int = 100) -> dict:
    """{set name: {amplitude: [steps before a fall per seed]}} at one commanded speed."""
    return {name: {a: [steps_before_fall(nearest(lib, speed), a, s, steps) for s in seeds] for a in amplitudes}
            for name, lib in libraries.items()}


def plot(flat, terrain, rows, out_png, names=("flat", "terrain")) -> Path:
    """The four-panel figure: laws (phi, tau) of LAW_VS, equilibrium speed and energy margin vs v."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(2, 2, figsize=(11, 8))
    x = flat.policies[0].state_axes[0]
    for i, v in enumerate(LAW_VS):
        c = f"C{i}"
        for lib, style, name in ((flat, "--", names[0]), (terrain, "-", names[1])):
            pol = lib.by_v(v)
            ax[0, 0].plot(x, pol.actions["step_angle"], style, color=c, label=f"v={v:g} {name}")
            ax[0, 1].plot(x, pol.actions["ankle_torque"], style, color=c, label=f"v={v:g} {name}")
            e = pol.equilibrium
            ax[0, 0].plot(e["top_pitch_rate"], e["step_angle"], "o", color=c, mfc="none" if style == "--" else c)
            ax[0, 1].plot(e["top_pitch_rate"], e["ankle_torque"], "o", color=c, mfc="none" if style == "--" else c)
    for a, t in ((ax[0, 0], "step angle law phi(x) (rad)"), (ax[0, 1], "ankle torque law tau(x) (N m)")):
        a.set_xlabel("TOP pitch rate x (rad/s)")
        a.set_title(t + ";  o: equilibrium", fontsize=10)
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    vs = [f["v"] for f, _ in rows]
    for k, (name, style) in enumerate(zip(names, ("s--", "o-"))):
        ax[1, 0].plot(vs, [r[k]["speed"] for r in rows], style, label=name)
        ax[1, 1].plot(vs, [r[k]["energy_climb"] * 1000 for r in rows], style, color="C0",
                      label=f"{name}: TOP energy climb l^2 x*^2 / 2g")
        ax[1, 1].plot(vs, [r[k]["up_step"] * 1000 for r in rows], style, color="C3",
                      label=f"{name}: largest step up survived (ankle incl.)")
    ax[1, 0].set_title("equilibrium forward speed on flat ground (m/s)", fontsize=10)
    ax[1, 1].set_title("energy margin at the equilibrium (mm of climb)", fontsize=10)
    for a in ax[1]:
        a.set_xscale("log")
        a.set_xlabel("design velocity v (m/s)")
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    fig.suptitle(f"Flat-ground design ({names[0]}, dashed) vs terrain-aware design ({names[1]}, solid)",
                 fontsize=11)
    fig.tight_layout()
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def findings(rows, settle, walks, names, speed) -> list:
    """The report's bullet points, computed from its tables."""
    slow = [(f, t) for f, t in rows if t["speed"] - f["speed"] > 0.02]
    same = [(f, t) for f, t in rows if abs(t["speed"] - f["speed"]) <= 0.02]
    out = []
    if slow:
        f0, t0 = slow[0]
        slow_vs = ", ".join(f"{f['v']:g}" for f, _ in slow)
        out.append(f"* More energy in reserve, not a different step: where the flat design walks slowly "
                   f"(v = {slow_vs}) the terrain-aware DP keeps a higher TOP "
                   f"rate: at v = {f0['v']:g}, x* {f0['x_star']:.3f} -> {t0['x_star']:.3f} rad/s, a TOP energy climb "
                   f"of {f0['energy_climb'] * 1000:.1f} -> {t0['energy_climb'] * 1000:.1f} mm and a largest "
                   f"survivable step up of {f0['up_step'] * 1000:.1f} -> {t0['up_step'] * 1000:.1f} mm, paid "
                   f"for with more ankle torque ({f0['ankle_torque']:.3f} -> {t0['ankle_torque']:.3f} N m) and "
                   f"a slightly longer step ({f0['step_angle']:.3f} -> {t0['step_angle']:.3f} rad). The step "
                   f"angle and torque laws keep their shape (figure, top row); the laws move to a faster "
                   f"equilibrium.")
    if same:
        out.append(f"* Where the walker already carries more energy than the design ground takes (v >= "
                   f"{same[0][0]['v']:g}: climb >= {same[0][0]['energy_climb'] * 1000:.0f} mm), the two designs "
                   f"agree within 0.02 m/s; no single step of the design ground can stop the walker there.")
    out.append(f"* The cost on flat ground is the speed range: the slowest terrain-aware equilibrium is "
               f"{rows[0][1]['speed']:.3f} m/s against {rows[0][0]['speed']:.3f} m/s (a slower command gets "
               f"the slowest policy); the Fig. 6 schedule settles in "
               f"{', '.join(str(r['steps_to_settle']) for r in settle[1])} steps against "
               f"{', '.join(str(r['steps_to_settle']) for r in settle[0])}.")
    amps = list(next(iter(walks.values())))
    tot = {n: [sum(walks[n][a]) for a in amps] for n in names}
    out.append(f"* On rough ground at {speed:.3f} m/s the terrain-aware set walks "
               + ", ".join(f"{t} / {f}" for f, t in zip(tot[names[0]], tot[names[1]]))
               + f" steps in total (terrain-aware / flat) at a = "
               + ", ".join(f"{a * 1000:.0f}" for a in amps) + " mm.")
    return out


def format_report(flat, terrain, names, rows, settle, walks, speed, design, figure, command, seconds) -> str:
    """The markdown of ``docs/terrain_design.md``."""
    a_mm = design.get("amplitude", float("nan")) * 1000
    L = [f"# Terrain-aware design of the planar walker", "",
         f"Generated by `{command}` in {seconds:.0f} s (2-core machine); deterministic. `{names[0]}`: "
         f"the flat-ground tables (the paper); `{names[1]}`: the same problem designed for random ground, "
         f"each foothold's height change uniform in [-{a_mm:.0f}, {a_mm:.0f}] mm, taken in the Bellman "
         f"update as the {design.get('samples')}-point midpoint rule (`walker_dp solve --model planar "
         f"--terrain-amplitude {design.get('amplitude')} --terrain-samples {design.get('samples')}`; the "
         f"equations: `docs/planar_model.md`, \"Terrain-aware design\").", "",
         f"![laws, speeds and margins]({figure})", "",
         "## Findings", "", *findings(rows, settle, walks, names, speed), "",
         "## Equilibria and energy margin (flat ground)", "",
         "*climb* `l^2 x*^2 / (2 g)`: the rise the TOP kinetic energy alone pays for; *up-step*: the largest "
         "single step up the equilibrium step survives with its ankle torque (`up_step_limit`); *work*: the "
         "ankle's work per step `tau* phi*` (J).", "",
         "| v | speed (m/s) | x* (rad/s) | phi* (rad) | tau* (N m) | climb (mm) | up-step (mm) | work (J) |",
         "|---:|---|---|---|---|---|---|---|"]

    def pair(f, t, key, fmt, scale=1.0):
        return f"{f[key] * scale:{fmt}} / {t[key] * scale:{fmt}}"
    for f, t in rows:
        L.append(f"| {f['v']:g} | {pair(f, t, 'speed', '.3f')} | {pair(f, t, 'x_star', '.3f')} | "
                 f"{pair(f, t, 'step_angle', '.3f')} | {pair(f, t, 'ankle_torque', '.3f')} | "
                 f"{pair(f, t, 'energy_climb', '.1f', 1000)} | {pair(f, t, 'up_step', '.1f', 1000)} | "
                 f"{pair(f, t, 'ankle_work', '.3f')} |")
    L += ["", f"Each cell: `{names[0]}` / `{names[1]}`.", "",
          f"Speed range walked on flat ground: `{names[0]}` {rows[0][0]['speed']:.3f}-"
          f"{max(f['speed'] for f, _ in rows):.3f} m/s, `{names[1]}` {rows[0][1]['speed']:.3f}-"
          f"{max(t['speed'] for _, t in rows):.3f} m/s.", "",
          "## Fig. 6 schedule on flat ground (steps to settle)", ""]
    for name, tab in zip(names, settle):
        L += [f"`{name}`:", "", format_settle_table(tab), ""]
    most = max(max(max(v) for v in w.values()) for w in walks.values())
    L += [f"## Steps before a fall on seeded random ground at {speed:.3f} m/s", "",
          "From standing, on the 1 ms simulator, `Terrain.random(a, seed)`, the policy nearest to the "
          f"command (the controller's `speed_mode:=nearest`), at most {most} steps:", "",
          "| a (mm) | " + " | ".join(f"{n}: steps per seed (total)" for n in names) + " |",
          "|---:|" + "---|" * len(names)]
    amps = list(next(iter(walks.values())))
    for a in amps:
        L.append(f"| {a * 1000:.0f} | " + " | ".join(f"{' '.join(str(s) for s in walks[n][a])} ({sum(walks[n][a])})"
                                                    for n in names) + " |")
    L += ["", "Pushes, noise, mismatch, basins and the terrain limit of every speed, both sets side by side: "
          "`docs/robustness_planar_terrain.md` (`walker_dp robustness --model planar --controllers dp "
          "--compare-policies policies/planar_terrain`)."]
    return "\n".join(L) + "\n"
