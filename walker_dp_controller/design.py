"""Design a policy library offline: one pipeline for every walker.

Build the transition table once (or take one built for a sibling walker),
solve the DP for every desired velocity, let the problem refine the actions,
compute the closed-loop equilibria, and save the files with their index.
What differs between walkers is in the problem's hooks
(:class:`walker_dp_controller.problems.base.Problem`).
"""
from __future__ import annotations

import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from .dp.solver import SolverOptions, solve
from .policy import PolicyTable, policy_filename, write_index

_SOLVE_CTX: dict = {}   # the table and costs, inherited by forked solver processes


def _solve_job(v):
    table, problem, terms, options = _SOLVE_CTX["args"]
    t = time.perf_counter()
    values, pi, iterations = solve(table, problem.cost(terms, v), options)
    return values, pi, int(iterations), time.perf_counter() - t


def solve_all(table, problem, terms, velocities, options: SolverOptions, workers: int = 1, progress=False):
    """One DP solve per v: (values, policy index, iterations, seconds) each.

    With ``workers`` > 1 the solves run in forked processes sharing the table
    (copy on write); a solver callback keeps them in this process.
    """
    vs = list(velocities)
    _SOLVE_CTX["args"] = (table, problem, terms, options)
    try:
        if workers <= 1 or len(vs) < 2 or options.callback is not None:
            it = vs
            if progress:
                from tqdm import tqdm
                it = tqdm(vs, desc=f"solving {problem.model}", unit="policy")
            return [_solve_job(v) for v in it]
        import multiprocessing as mp
        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("fork")) as ex:
            return list(ex.map(_solve_job, vs))
    finally:
        _SOLVE_CTX.clear()


def design_library(problem, velocities, out_dir=None, options: SolverOptions = SolverOptions(),
                   progress: bool = False, table=None, workers: int | None = None):
    """Build (or reuse) the table, solve every v, compute the equilibria, optionally save with an index.

    Returns (policies, timings) with ``table_seconds``, ``solve_seconds`` and
    ``iterations`` (per v), ``refine_seconds``, ``equilibrium_seconds`` and
    the table's ``profile`` where it has one.
    """
    t0 = time.perf_counter()
    if table is None:
        table = problem.build_table()
    table = problem.prepare_table(table)
    timings = {"table_seconds": time.perf_counter() - t0, "profile": getattr(table, "profile", {})}
    terms = problem.cost_terms(table)
    vs = list(velocities)
    t = time.perf_counter()
    solved = solve_all(table, problem, terms, vs, options,
                       problem.solve_workers() if workers is None else workers, progress)
    timings.update(solves_wall_seconds=time.perf_counter() - t, solve_seconds=[s[3] for s in solved],
                   iterations=[s[2] for s in solved])
    solved = [(values, pi) for values, pi, _, _ in solved]
    t = time.perf_counter()
    refined = problem.refine(table, vs, solved, options)
    timings["refine_seconds"] = time.perf_counter() - t
    meta = problem.metadata(options)
    policies = []
    for v, (_, pi), (values, acts, info), its in zip(vs, solved, refined, timings["iterations"]):
        m = dict(meta, solver={"method": options.method, "iterations": int(its), **info},
                 **problem.policy_metadata(table, pi))
        policies.append(PolicyTable(model=problem.model, v=float(v), state_names=problem.state_names,
                                    state_axes=table.state_grid.axes, action_names=problem.action_names,
                                    actions={n: acts[:, i] for i, n in enumerate(problem.action_names)},
                                    value=values, metadata=m))
    t = time.perf_counter()
    for pol, e in zip(policies, problem.equilibria(policies, table, solved)):
        pol.metadata["equilibrium"] = e
    timings["equilibrium_seconds"] = time.perf_counter() - t
    if out_dir is not None:
        save_library(policies, out_dir)
    return policies, timings


def design_libraries(problems, velocities, out_dirs=None, options: SolverOptions = SolverOptions(),
                     progress: bool = False, table=None):
    """Several walkers' libraries from one transition table (built by the first problem).

    ``torso`` and ``torso-vertical`` share a body: the vertical set solves on
    the torso table's zero-target slice.  Returns ((policies, timings) per
    problem, table); the table time is counted once, on the first.
    """
    t0 = time.perf_counter()
    if table is None:
        table = problems[0].build_table()
    table_s = time.perf_counter() - t0
    out = []
    for k, (pr, d) in enumerate(zip(problems, out_dirs or [None] * len(problems))):
        pols, tm = design_library(pr, velocities, d, options, progress, table)
        tm["table_seconds"] = table_s if k == 0 else 0.0
        out.append((pols, tm))
    return out, table


def save_library(policies, out_dir) -> Path:
    """Write every policy file and the ``index.json`` of ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    saved = [(p, p.save(out / policy_filename(p.v))) for p in policies]
    return write_index(out, saved)
