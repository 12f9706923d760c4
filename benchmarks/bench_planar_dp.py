"""Planar DP benchmark at the shipped resolution.

Prints: transition-table build time, solve time per policy, total for the 15
policies, peak resident memory, and the speed-up of policy iteration over
plain value iteration (the paper's method, run here as the baseline on one
velocity, in the same process).
"""
from __future__ import annotations

import argparse
import platform
import resource
import time

import numpy as np

from walker_dp_controller.design import design_library
from walker_dp_controller.dp.solver import SolverOptions, solve
from walker_dp_controller.problems.planar import PAPER_VELOCITIES, PlanarProblem


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--baseline-v", type=float, default=2.5,
                    help="velocity for the value-iteration baseline (m/s)")
    ap.add_argument("--no-baseline", action="store_true", help="skip the slow value-iteration baseline")
    args = ap.parse_args(argv)

    problem = PlanarProblem()
    g = problem.grid
    rss0 = peak_rss_mib()
    t0 = time.perf_counter()
    pols, timings = design_library(problem, PAPER_VELOCITIES)
    total = time.perf_counter() - t0
    print(f"# planar DP benchmark  ({platform.processor() or platform.machine()}, "
          f"{time.strftime('%Y-%m-%d')})")
    n_phi, n_tau = (len(a) for a in g.action_axes(problem.params))
    print(f"grid: {g.n_states} states x {n_phi} step angles x {n_tau} torques "
          f"= {g.n_states * n_phi * n_tau:,} state-action pairs")
    print(f"transition table build    : {timings['table_seconds']:8.3f} s")
    per = np.array(timings["solve_seconds"])
    print(f"solve per policy (PI)     : {per.mean():8.3f} s mean, {per.max():.3f} s max, "
          f"{np.mean(timings['iterations']):.1f} iterations mean")
    print(f"15 policies, total        : {total:8.3f} s (table + solves + equilibria)")
    print(f"peak resident memory      : {peak_rss_mib():8.1f} MiB (process start: {rss0:.1f} MiB)")
    if not args.no_baseline:
        table = problem.build_table()
        terms = problem.cost_terms(table)
        cost = problem.cost(terms, args.baseline_v)
        t = time.perf_counter()
        _, pol_vi, sweeps = solve(table, cost, SolverOptions(method="value_iteration", tol=1e-6))
        t_vi = time.perf_counter() - t
        t = time.perf_counter()
        _, pol_pi, iters = solve(table, cost, SolverOptions(method="policy_iteration"))
        t_pi = time.perf_counter() - t
        same = int(np.sum(pol_vi == pol_pi))
        print(f"baseline v={args.baseline_v:g}: value iteration {t_vi:.2f} s ({sweeps} sweeps to 1e-6), "
              f"policy iteration {t_pi:.3f} s ({iters} iterations): speed-up x{t_vi / t_pi:.0f}; "
              f"same action at {same}/{len(pol_pi)} states")


if __name__ == "__main__":
    main()
