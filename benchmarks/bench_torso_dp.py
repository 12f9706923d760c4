"""Torso DP benchmark at the shipped resolution (``make bench``).

Prints: the transition-table build (and how it splits between the phase
before touchdown, shared by every step angle, and the phase after it), the
solve time per policy and the local action refinement for the torso and the
torso-vertical sets, the equilibria, the total for the whole library (wall
and CPU time: on a shared machine the wall time includes others' load), peak
resident memory, and the
speed of the vectorised step map against a plain per-trajectory 1 ms
integration (the scalar simulator core, one (state, action) at a time),
measured in the same run on the same inputs.
"""
from __future__ import annotations

import argparse
import platform
import resource
import time

import numpy as np

from walker_sim.models import torso
from walker_sim.models.torso import TorsoParams
from walker_sim.simulator import TorsoSimulator
from walker_dp_controller.design import design_libraries
from walker_dp_controller.problems.torso import VELOCITIES, TorsoGridSpec, TorsoProblem, build_torso_table


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def cpu_seconds() -> float:
    """CPU seconds of this process and its (forked table, solve and refinement) workers."""
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def plain_per_pair_us(n: int = 30, seed: int = 0) -> float:
    """Microseconds per (state, action) for a plain per-trajectory 1 ms integration.

    Each sampled (state, action) of the shipped grid is integrated on its own
    through both phases by the scalar simulator core (float64, RK4, Newton
    crossings): no phase shared between step angles, no vectorisation.
    """
    g = TorsoGridSpec()
    p = TorsoParams()
    phi, tau_axis, psid_axis = g.action_axes(p)
    rng = np.random.default_rng(seed)
    sg = g.state_grid(p).points()
    states = sg[rng.integers(0, sg.shape[0], n)]
    tau = rng.choice(tau_axis, n)
    psid = rng.choice(psid_axis, n)
    phis = phi[::4]
    t = time.perf_counter()
    for i in range(n):
        for ph in phis:
            sim = TorsoSimulator(p, initial_pitch_rate=states[i, 0], initial_torso_angle=states[i, 1])
            sim.set_action(float(ph), float(tau[i]), float(psid[i]))
            sim.run_to_top(max_time=p.max_step_time)
    return (time.perf_counter() - t) / (n * phis.size) * 1e6


def _with_workers(problem, n):
    """``problem`` whose solves and refinement use ``n`` processes."""
    class Fixed(type(problem)):
        def solve_workers(self):
            return n

        def refine(self, table, velocities, solved, options, workers=None):
            return super().refine(table, velocities, solved, options, workers=n)
    return Fixed(**{f: getattr(problem, f) for f in problem.__dataclass_fields__})


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--no-baseline", action="store_true", help="skip the per-trajectory baseline")
    ap.add_argument("--workers", type=int, default=None,
                    help="processes for the table, the solves and the refinement (default: 2 on 2 cores)")
    args = ap.parse_args(argv)
    g = TorsoGridSpec()
    p = TorsoParams()
    phi, tau, psid = g.action_axes(p)
    sg = g.state_grid(p)
    rss0 = peak_rss_mib()
    torso.reset_profile()
    t0 = time.perf_counter()
    c0 = cpu_seconds()
    table = build_torso_table(p, g, workers=args.workers)   # what design_libraries does, the table timed alone
    table_s = time.perf_counter() - t0
    prof = dict(torso.PROFILE)
    problems = [TorsoProblem(p, g), TorsoProblem(p, g, vertical=True)]
    if args.workers is not None:
        problems = [_with_workers(pr, args.workers) for pr in problems]
    ((pt, tt), (pv, tv)), _ = design_libraries(problems, VELOCITIES, table=table)
    tt["table_seconds"] = table_s
    total = time.perf_counter() - t0
    cpu = cpu_seconds() - c0
    print(f"# torso DP benchmark  ({platform.processor() or platform.machine()}, {time.strftime('%Y-%m-%d')}, "
          f"{args.workers or 'default'} workers)")
    print(f"state grid: {sg.shape[0]} pitch rates x {sg.shape[1]} torso angles = {sg.size} states")
    print(f"actions: {phi.size} step angles x {tau.size} torques x {psid.size} torso targets = "
          f"{phi.size * tau.size * psid.size} ({sg.size * phi.size * tau.size * psid.size:,} state-action pairs)")
    print(f"transition table build    : {tt['table_seconds']:8.2f} s "
          f"(phase 1: {prof['phase1_s']:.2f} s for {prof['groups']:,} shared trajectories; "
          f"phase 2: {prof['phase2_s']:.2f} s for {prof['phase2_trajectories']:,} trajectories)")
    for name, tm in (("torso", tt), ("torso-vertical", tv)):
        per = np.array(tm["solve_seconds"])
        print(f"solve per policy ({name:14s}): {per.mean():7.3f} s mean, {per.max():.3f} s max, "
              f"{np.mean(tm['iterations']):.1f} PI iterations mean; local refinement "
              f"{tm['refine_seconds']:.2f} s for all {per.size} ({tm['refine_seconds'] / per.size:.2f} s per policy); "
              f"equilibria {tm['equilibrium_seconds']:.2f} s")
    print(f"{len(pt)} + {len(pv)} policies, total  : {total:8.2f} s wall, {cpu:.2f} s CPU "
          f"(one table, both sets, refinement, equilibria)")
    print(f"peak resident memory      : {peak_rss_mib():8.1f} MiB (process start: {rss0:.1f} MiB)")
    if not args.no_baseline:
        fast = tt["table_seconds"] / (sg.size * phi.size * tau.size * psid.size) * 1e6
        plain = plain_per_pair_us()
        print(f"step map: {fast:.1f} us per (state, action) in the table build (vectorised, shared "
              f"phase 1, float32) vs {plain:.0f} us plain per-trajectory (scalar 1 ms RK4, sampled "
              f"from the same grid): x{plain / fast:.0f}")


if __name__ == "__main__":
    main()
