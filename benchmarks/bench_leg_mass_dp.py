"""Leg-mass DP benchmark at the shipped resolution (``make bench``).

Prints: the grid sizes; the transition-table build (wall and CPU time, the
worker processes' CPU included: on a shared machine the wall time includes
others' load); the solve and equilibrium time per policy; the total for the
15-policy library against the 10 min target; peak memory; and the cost of
one step-map trajectory in the table against the scalar 1 ms simulator (one
(state, action) at a time, sampled from the same grid, same run).  With
``--masses`` it also designs the library at other leg masses on the same grid
and prints the comparison of ``docs/leg_mass_model.md`` (m = 0 is the shipped
planar library): speed range, equilibrium step angle, ankle torque and hip
work per metre at v = 1, 2.5 and 5 m/s, and steps to settle on the Fig. 6
schedule; ``--figure`` draws the equilibria against v.
"""
from __future__ import annotations

import argparse
import platform
import resource
import time

import numpy as np

from walker_sim.models.leg_mass import LegMassParams
from walker_sim.simulator import simulator_for
from walker_dp_controller.closed_loop import FIG6_SCHEDULE, run_schedule, settle_table
from walker_dp_controller.design import design_library, save_library
from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import PolicyLibrary
from walker_dp_controller.problems import leg_mass as lp

SHOWN_V = (1.0, 2.5, 5.0)


def peak_rss_mib(who=resource.RUSAGE_SELF) -> float:
    return resource.getrusage(who).ru_maxrss / 1024.0


def cpu_seconds() -> float:
    s = resource.getrusage(resource.RUSAGE_SELF)
    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def plain_per_pair_us(grid: lp.LegMassGridSpec, p: LegMassParams, n: int = 20, seed: int = 0) -> float:
    """Microseconds per (state, action) for the scalar 1 ms simulator, one pair at a time."""
    s_ax, t_ax = grid.action_axes(p)
    pts = grid.state_grid(p).points()
    rng = np.random.default_rng(seed)
    t = time.perf_counter()
    for _ in range(n):
        x = pts[rng.integers(0, pts.shape[0])]
        sim = simulator_for("leg_mass", p, initial_pitch_rate=float(x[0]), initial_swing_angle=float(x[1]),
                            initial_swing_rate=float(x[2]))
        sim.set_action(float(rng.choice(s_ax)), float(rng.choice(t_ax)))
        sim.run_to_top(max_time=p.max_step_time)
    return (time.perf_counter() - t) / n * 1e6


def library_row(mass, pols, params=None) -> dict:
    """The comparison row of one library: equilibria and steps to settle on the Fig. 6 schedule."""
    eq = {p.v: p.equilibrium for p in pols}
    run = run_schedule(PolicyLibrary(pols), FIG6_SCHEDULE, params=params)
    settle = settle_table(run)
    speeds = [e["forward_speed"] for e in eq.values()]
    return {"mass": mass, "speed": (min(speeds), max(speeds)), "eq": eq, "fell": run.fell,
            "settle": [r["steps_to_settle"] for r in settle]}


def format_comparison(rows) -> str:
    head = ("| leg mass (kg) | speed range (m/s) | "
            + " | ".join(f"v={v:g}: TOP rate, step, torque, hip J/m" for v in SHOWN_V)
            + " | steps to settle (Fig. 6: " + ", ".join(f"{v:g}" for v in FIG6_SCHEDULE) + ") |")
    lines = [head, "|" + "---|" * (3 + len(SHOWN_V))]
    for r in rows:
        cells = []
        for v in SHOWN_V:
            e = r["eq"][v]
            hip = e.get("hip_work_per_m", 0.0)
            cells.append(f"{e['top_pitch_rate']:.3f}, {e['step_angle']:.3f}, {e['ankle_torque']:.3f}, {hip:.2f}")
        settle = ", ".join("-" if s is None else str(s) for s in r["settle"]) + (" (fell)" if r["fell"] else "")
        lines.append(f"| {r['mass']:g} | {r['speed'][0]:.2f}-{r['speed'][1]:.2f} | " + " | ".join(cells)
                     + f" | {settle} |")
    return "\n".join(lines)


def figure(rows, path):
    """The equilibria against v of every library row (``walker_dp plot``'s figure, one line per leg mass)."""
    from walker_dp_controller.analysis.equilibria import fig_equilibria
    return fig_equilibria([(f"m_leg = {r['mass']:g} kg", r["eq"]) for r in rows], path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--no-baseline", action="store_true", help="skip the per-pair baseline")
    ap.add_argument("--workers", type=int, default=None, help="processes for the table and the solves (default: up to 2)")
    ap.add_argument("--out", help="also write the library there (the shipped one: policies/leg_mass)")
    ap.add_argument("--masses", type=lambda s: [float(x) for x in s.split(",")], default=[],
                    help="also design these leg masses (kg, comma separated) and print the comparison table")
    ap.add_argument("--figure", help="with --masses: PNG of the equilibria against v")
    args = ap.parse_args(argv)
    g = lp.LegMassGridSpec()
    p = LegMassParams()
    s_ax, t_ax = g.action_axes(p)
    sg = g.state_grid(p)
    t0 = time.perf_counter()
    c0 = cpu_seconds()
    table = lp.build_leg_mass_table(p, g, workers=args.workers)
    table_s = time.perf_counter() - t0
    table_cpu = cpu_seconds() - c0
    pols, tm = design_library(lp.LegMassProblem(p, g), lp.VELOCITIES, table=table, workers=args.workers)
    total = time.perf_counter() - t0
    cpu = cpu_seconds() - c0
    pairs = table.profile["pairs"]
    print(f"# leg-mass DP benchmark  ({platform.processor() or platform.machine()}, {time.strftime('%Y-%m-%d')})")
    print(f"state grid: {sg.shape[0]} pitch rates x {sg.shape[1]} swing angles x {sg.shape[2]} swing rates = "
          f"{sg.size} states")
    print(f"actions: {s_ax.size} step angles x {t_ax.size} torques = {s_ax.size * t_ax.size} "
          f"({pairs:,} state-action pairs, each integrated)")
    print(f"transition table build    : {table_s:8.1f} s wall, {table_cpu:.1f} s CPU")
    per = np.array(tm["solve_seconds"])
    print(f"solve per policy          : {per.mean():7.2f} s mean, {per.max():.2f} s max, "
          f"{np.mean(tm['iterations']):.1f} PI iterations mean (all {per.size}: {tm['solves_wall_seconds']:.1f} s "
          f"wall); equilibria {tm['equilibrium_seconds']:.1f} s for all")
    print(f"{len(pols)} policies, total       : {total:8.1f} s wall, {cpu:.1f} s CPU (target <= 600 s)")
    print(f"peak resident memory      : {peak_rss_mib():8.1f} MiB (main), "
          f"{peak_rss_mib(resource.RUSAGE_CHILDREN):.1f} MiB (largest worker)")
    if args.out:
        save_library(pols, args.out)
        print(f"wrote {len(pols)} policies to {args.out}")
    if not args.no_baseline:
        fast = table_cpu / pairs * 1e6
        plain = plain_per_pair_us(g, p)
        print(f"step map: {fast:.0f} us of CPU per (state, action) in the table (vectorised, float32) "
              f"vs {plain:.0f} us per pair on the scalar 1 ms simulator: x{plain / fast:.1f}")
    if args.masses:
        rows = [library_row(0.0, PolicyLibrary.load(default_policy_dir("planar")).policies)]
        for m in args.masses:
            if m == p.leg_mass:
                lib_pols = pols
            else:
                lib_pols, _ = design_library(lp.LegMassProblem(LegMassParams(leg_mass=m), g), lp.VELOCITIES,
                                             workers=args.workers)
            rows.append(library_row(m, lib_pols, LegMassParams(leg_mass=m)))
        print(format_comparison(rows))
        if args.figure:
            figure(rows, args.figure)
            print(f"wrote {args.figure}")


if __name__ == "__main__":
    main()
