"""Terrain-aware planar DP benchmark: the stochastic table with K height-change samples.

At the shipped resolution (301 x 99 x 41): the table build and the policy-
iteration solve of three design velocities for K = 1 (flat ground, the
deterministic table) and K terrain samples (default 3 and 9, the shipped
policies/planar_terrain), the policy-iteration iterations and seconds per
iteration, and the peak resident memory.  ``--states`` shrinks the grid for
a quick run.
"""
from __future__ import annotations

import argparse
import platform
import resource
import time

import numpy as np

from walker_dp_controller.dp.solver import SolverOptions, solve
from walker_dp_controller.problems.base import TerrainDesign
from walker_dp_controller.problems.planar import PlanarGridSpec, PlanarProblem


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--samples", default="3,9", help="comma-separated K values (default 3,9)")
    ap.add_argument("--amplitude", type=float, default=0.025, help="design amplitude (m; default 0.025)")
    ap.add_argument("--velocities", default="0.5,1.5,5", help="design velocities solved (m/s)")
    ap.add_argument("--states", type=int, default=301, help="pitch-rate grid points (default 301)")
    args = ap.parse_args(argv)
    vs = [float(v) for v in args.velocities.split(",")]
    grid = PlanarGridSpec(n_states=args.states)
    print(f"# terrain-aware planar DP benchmark  ({platform.processor() or platform.machine()}, "
          f"{time.strftime('%Y-%m-%d')}), grid {grid.n_states} x 99 x 41, a = {args.amplitude * 1000:g} mm")
    for k in [0] + [int(s) for s in args.samples.split(",")]:
        pr = PlanarProblem(grid=grid) if k == 0 else PlanarProblem(grid=grid,
                                                                   terrain=TerrainDesign(args.amplitude, k))
        t = time.perf_counter()
        table = pr.build_table()
        build = time.perf_counter() - t
        terms = pr.cost_terms(table)
        solves, its = [], []
        for v in vs:
            t = time.perf_counter()
            _, _, n = solve(table, pr.cost(terms, v), SolverOptions())
            solves.append(time.perf_counter() - t)
            its.append(n)
        label = "flat (deterministic)" if k == 0 else f"K = {k}"
        print(f"{label:22s}: table {build:7.2f} s, stencil {table.index.shape[-1]:3d} entries; PI solve "
              f"{np.mean(solves):6.2f} s mean over v = {args.velocities} ({np.mean(its):.1f} iterations, "
              f"{np.sum(solves) / np.sum(its):.3f} s per iteration); peak RSS {peak_rss_mib():.0f} MiB", flush=True)
        del table, terms


if __name__ == "__main__":
    main()
