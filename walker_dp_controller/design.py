"""Design a policy library offline: one DP solve per desired velocity."""
from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path

from .dp.solver import SolverOptions, solve
from .equilibrium import planar_equilibrium
from .policy import PolicyTable, policy_filename, write_index


def design_policy(problem, table, terms, v: float, options: SolverOptions = SolverOptions()):
    """Solve the DP for desired velocity ``v`` on a prebuilt table; returns (PolicyTable, info)."""
    t0 = time.perf_counter()
    values, policy, iterations = solve(table, problem.cost(terms, v), options)
    seconds = time.perf_counter() - t0
    acts = table.actions[policy]
    pol = PolicyTable(
        model=problem.model, v=float(v), state_names=problem.state_names,
        state_axes=table.state_grid.axes, action_names=problem.action_names,
        actions={n: acts[:, i] for i, n in enumerate(problem.action_names)},
        value=values,
        metadata={"params": problem.params.to_dict(), "weights": problem.weights_dict(),
                  "discount": options.discount, "grid": problem.grid.to_dict(),
                  "solver": {"method": options.method, "iterations": int(iterations)},
                  "fail_cost": options.fail_cost})
    pol.metadata["equilibrium"] = planar_equilibrium(pol, problem.params)
    return pol, {"iterations": int(iterations), "seconds": seconds}


def design_library(problem, velocities, out_dir=None, options: SolverOptions = SolverOptions(),
                   progress: bool = False):
    """Build the transition table once, solve every velocity, optionally save with an index.

    Returns (policies, timings) where timings has ``table_seconds`` and
    ``solve_seconds`` (list per velocity).
    """
    t0 = time.perf_counter()
    table = problem.build_table()
    terms = problem.cost_terms(table)
    timings = {"table_seconds": time.perf_counter() - t0, "solve_seconds": [], "iterations": []}
    vs = list(velocities)
    it = vs
    if progress:
        from tqdm import tqdm
        it = tqdm(vs, desc=f"solving {problem.model}", unit="policy")
    policies = []
    for v in it:
        pol, info = design_policy(problem, table, terms, v, options)
        policies.append(pol)
        timings["solve_seconds"].append(info["seconds"])
        timings["iterations"].append(info["iterations"])
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        saved = [(p, p.save(out / policy_filename(p.v))) for p in policies]
        write_index(out, saved)
    return policies, timings
