"""Roll DP benchmark at the shipped resolution (``make bench``).

Prints: the grid sizes; the transition-table build split into phase 1 (TOP to
touchdown, shared by every hip-angle pair), the touchdown read-off and phase 2
(touchdown to TOP, per pair), how many pairs the mirror symmetry saved; the
solve and equilibrium time per policy; the total for the 15-policy library
(wall and CPU time, the worker processes' CPU included: on a shared machine
the wall time includes others' load); peak memory; and the speed of the
fast path against a plain per-pair integration (the scalar 1 ms simulator,
one (state, action) at a time, sampled from the same grid, same run).
With ``--refinement`` it also solves three policies on the coarse and
medium grids and prints how the equilibrium and the Fig. 7 law converge.
"""
from __future__ import annotations

import argparse
import platform
import resource
import time

import numpy as np

from walker_sim.models.roll import RollParams
from walker_sim.simulator import RollSimulator
from walker_dp_controller.analysis.roll import FIG7_PITCH_RATE, plane_fit
from walker_dp_controller.design import design_library, save_library
from walker_dp_controller.problems import roll as rp


def peak_rss_mib(who=resource.RUSAGE_SELF) -> float:
    return resource.getrusage(who).ru_maxrss / 1024.0


def cpu_seconds() -> float:
    s = resource.getrusage(resource.RUSAGE_SELF)
    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def plain_per_pair_us(grid: rp.RollGridSpec, n: int = 40, seed: int = 0) -> float:
    """Microseconds per (state, action) for the plain per-pair scalar 1 ms integration."""
    p = RollParams()
    s_ax, r_ax, t_ax = grid.action_axes(p)
    pts = grid.state_grid(p).points()
    rng = np.random.default_rng(seed)
    t = time.perf_counter()
    for _ in range(n):
        x = pts[rng.integers(0, pts.shape[0])]
        sim = RollSimulator(p, *map(float, x))
        sim.set_action(float(rng.choice(s_ax)), float(rng.choice(t_ax)), float(rng.choice(r_ax)))
        sim.run_to_top(max_time=p.max_step_time)
    return (time.perf_counter() - t) / n * 1e6


def refinement(shipped_pols, velocities=(2.0, 2.5, 5.0)):
    rows = []
    by_v = {p.v: p for p in shipped_pols}
    for name, grid in (("coarse", rp.COARSE_GRID), ("medium", rp.MEDIUM_GRID), ("shipped", None)):
        t = time.perf_counter()
        if grid is None:
            pols = [by_v[v] for v in velocities]
            g = rp.RollGridSpec()
        else:
            pols, _ = design_library(rp.RollProblem(grid=grid), velocities)
            g = grid
        sec = time.perf_counter() - t
        sg = g.state_grid(RollParams())
        s, r, tq = g.action_axes(RollParams())
        for pol in pols:
            fit = plane_fit(pol, FIG7_PITCH_RATE)
            e = pol.equilibrium
            rows.append((name, f"{sg.shape[0]}x{sg.shape[1]}x{sg.shape[2]}", f"{s.size}x{r.size}x{tq.size}",
                         pol.v, e["top_pitch_rate"], e["step_angle"], e["roll_spectral_radius"],
                         fit["k_roll"], fit["k_rate"], fit["r2"], sec))
    print("| grid | states | actions | v | eq. TOP rate | eq. step | roll |eig| | k_roll | k_rate | R^2 | s |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r_ in rows:
        print(f"| {r_[0]} | {r_[1]} | {r_[2]} | {r_[3]} | {r_[4]:.3f} | {r_[5]:.3f} | {r_[6]:.3f} | "
              f"{r_[7]:.3f} | {r_[8]:.3f} | {r_[9]:.3f} | {r_[10]:.1f} |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--no-baseline", action="store_true", help="skip the per-pair baseline")
    ap.add_argument("--refinement", action="store_true", help="also the grid-refinement study")
    ap.add_argument("--workers", type=int, default=None, help="processes for the table and the solves (default: up to 2)")
    ap.add_argument("--out", help="also write the library there (the shipped one: policies/roll)")
    args = ap.parse_args(argv)
    g = rp.RollGridSpec()
    p = RollParams()
    s_ax, r_ax, t_ax = g.action_axes(p)
    sg = g.state_grid(p)
    t0 = time.perf_counter()
    c0 = cpu_seconds()
    table = rp.build_roll_table(p, g, workers=args.workers)
    table_s = time.perf_counter() - t0
    table_cpu = cpu_seconds() - c0
    pols, tm = design_library(rp.RollProblem(p, g), rp.VELOCITIES, table=table, workers=args.workers)
    total = time.perf_counter() - t0
    cpu = cpu_seconds() - c0
    prof = table.profile
    pairs = sg.size * s_ax.size * r_ax.size * t_ax.size
    print(f"# roll DP benchmark  ({platform.processor() or platform.machine()}, {time.strftime('%Y-%m-%d')})")
    print(f"state grid: {sg.shape[0]} pitch rates x {sg.shape[1]} rolls x {sg.shape[2]} roll rates = {sg.size} states")
    print(f"actions: {s_ax.size} step angles x {r_ax.size} step rolls x {t_ax.size} torques = "
          f"{s_ax.size * r_ax.size * t_ax.size} ({pairs:,} state-action pairs; "
          f"{table.integrated_pairs:,} integrated, the rest mirrored)")
    print(f"transition table build    : {table_s:8.1f} s wall, {table_cpu:.1f} s CPU "
          f"(worker time, summed: phase 1 {prof['phase1_s']:.1f} s for {prof['groups']:,} shared trajectories; "
          f"read-off {prof['readoff_s']:.1f} s; phase 2 {prof['phase2_s']:.1f} s for "
          f"{prof['phase2_trajectories']:,} trajectories)")
    per = np.array(tm["solve_seconds"])
    print(f"solve per policy          : {per.mean():7.2f} s mean, {per.max():.2f} s max, "
          f"{np.mean(tm['iterations']):.1f} PI iterations mean (all {per.size}: {tm['solves_wall_seconds']:.1f} s "
          f"wall in parallel); equilibrium {tm['equilibrium_seconds'] / per.size:.2f} s per policy")
    if g.refine_levels > 0:
        cands = [pol.metadata["solver"].get("refine_candidates", 0) for pol in pols]
        print(f"action search             : {tm['refine_seconds']:8.1f} s wall ({g.refine_levels} levels, up to "
              f"{g.refine_rounds} rounds, {g.refine_starts} starts; {np.mean(cands) / sg.size:.0f} candidates "
              f"per state and policy, mean)")
    print(f"{len(pols)} policies, total       : {total:8.1f} s wall, {cpu:.1f} s CPU (target <= 600 s)")
    print(f"peak resident memory      : {peak_rss_mib():8.1f} MiB (main), "
          f"{peak_rss_mib(resource.RUSAGE_CHILDREN):.1f} MiB (largest worker)")
    if args.out:
        save_library(pols, args.out)
        print(f"wrote {len(pols)} policies to {args.out}")
    if not args.no_baseline:
        fast = (prof["phase1_s"] + prof["readoff_s"] + prof["phase2_s"]) / pairs * 1e6
        plain = plain_per_pair_us(g)
        print(f"step map: {fast:.1f} us of worker time per (state, action) in the table (shared phase 1, mirror, float32) "
              f"vs {plain:.0f} us plain per pair (scalar 1 ms RK4, sampled from the same grid): x{plain / fast:.0f}")
    if args.refinement:
        refinement(pols)


if __name__ == "__main__":
    main()
