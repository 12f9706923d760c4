"""Compare controller types (DP tables, gain-scheduled linear laws, LQR) on the same scenarios.

Scenarios, all offline on the 1 ms simulator (planar walker):

* Fig. 6 schedule from standing: steps to settle after each switch, falls,
  and the accumulated (undiscounted) cost of equation (3) over the run;
* steady-state error: from each policy's own equilibrium, 60 steps, the mean
  of the last 10 TOP pitch rates against the DP equilibrium;
* basin: the initial TOP pitch rates in [0, 3] rad/s (step 0.05) from which
  the closed loop reaches within 0.03 rad/s of the equilibrium in 100 steps.
"""
from __future__ import annotations

import numpy as np

from walker_sim.models import planar
from ..closed_loop import FIG6_SCHEDULE, run_schedule, settle_table, steps_to_settle
from ..control_laws import CONTROLLER_TYPES
from ..dp import costs
from ..linear_laws import LinearLibrary


def laws_for(library, kind: str):
    """The laws of one controller type, by design v: the tables themselves for ``dp``."""
    return library if kind == "dp" else LinearLibrary(library, kind)


def _iterate(law, x0, n, p=planar.PlanarParams()):
    """TOP pitch rates x0, x1, ... of ``n`` return-map steps under ``law``, and whether it fell."""
    xs = [x0]
    for _ in range(n):
        r = planar.step_map(xs[-1], *law.action(xs[-1]), p)
        if r.fell:
            return np.array(xs), True
        xs.append(float(r.next_pitch_rate))
    return np.array(xs), False


def basin(law, x_star, tol=0.03, n=100, grid=np.arange(0.0, 3.0001, 0.05)):
    ok = np.array([not fell and abs(xs[-1] - x_star) <= tol
                   for xs, fell in (_iterate(law, float(x0), n) for x0 in grid)])
    return grid[ok], ok.mean()


def run_cost(run, weights=costs.CostWeights()):
    """Sum over the run's steps of the equation (3) cost with the active v."""
    t = np.diff(run.top_time)
    return float(np.sum(costs.planar_cost(run.step_angle[:-1], run.ankle_torque[:-1], t, run.v[:-1], weights)))


def compare(library, kinds=CONTROLLER_TYPES, schedule=FIG6_SCHEDULE) -> dict:
    out = {}
    for kind in kinds:
        laws = laws_for(library, kind)
        run = run_schedule(laws, schedule)
        rows = settle_table(run)
        sse, basins, fractions = [], [], []
        for p in library.policies:
            law = laws.by_v(p.v)
            x_star = p.equilibrium["top_pitch_rate"]
            xs, fell = _iterate(law, x_star, 60)
            sse.append(np.inf if fell else abs(np.mean(xs[-10:]) - x_star))
            b, frac = basin(law, x_star)
            basins.append((float(b.min()), float(b.max())) if b.size else None)
            fractions.append(frac)
        out[kind] = {"fell": run.fell, "fall_reason": run.fall_reason,
                     "settle": [r["steps_to_settle"] for r in rows],
                     "cost": run_cost(run) if not run.fell else float("nan"),
                     "steady_state_error_max": float(np.max(sse)),
                     "basin_fraction_mean": float(np.mean(fractions)),
                     "basin_fraction_min": float(np.min(fractions)),
                     "basins": dict(zip([p.v for p in library.policies], basins))}
    return out


def format_comparison(result: dict) -> str:
    lines = ["| controller | falls in Fig. 6 run | steps to settle per switch | accumulated eq. (3) cost | "
             "max steady-state error (rad/s) | converging initial TOP rates (mean / worst fraction of [0, 3]) |",
             "|---|---|---|---:|---:|---|"]
    for kind, r in result.items():
        settle = ", ".join("-" if s is None else str(s) for s in r["settle"])
        fell = f"yes ({r['fall_reason']})" if r["fell"] else "no"
        lines.append(f"| {kind} | {fell} | {settle} | {r['cost']:.1f} | {r['steady_state_error_max']:.4f} | "
                     f"{r['basin_fraction_mean']:.2f} / {r['basin_fraction_min']:.2f} |")
    return "\n".join(lines)


def speed_transitions(library, speeds, hold_steps: int = 25, mode: str = "blend", tol: float = 0.03):
    """Walk through ``speeds`` (m/s) in order, ``hold_steps`` TOPs each, from standing.

    ``mode`` is ``blend`` (PolicyLibrary.blend) or ``nearest`` (PolicyLibrary.select).
    Returns (rows, fell): per transition the target TOP rate, steps to settle
    (within ``tol`` and staying there) and the overshoot beyond the target in
    rad/s (0 if it approached from one side).
    """
    from ..problems.planar import planar_equilibrium
    cache = {}
    for s in set(speeds):
        law = library.blend(s) if mode == "blend" else library.select(s)[1]
        eq = law.equilibrium if mode == "nearest" else planar_equilibrium(law)
        cache[s] = (law, eq["top_pitch_rate"])
    laws = [cache[s] for s in speeds]
    x, rows = 0.0, []
    for (law, target), s in zip(laws, speeds):
        start = x
        xs, fell = _iterate(law, x, hold_steps)
        if fell:
            return rows, True
        xs, x = xs[1:], xs[-1]
        settle = steps_to_settle(xs, target, tol)
        sign = np.sign(target - start)
        over = float(max(0.0, np.max(sign * (xs - target)))) if sign != 0 else 0.0
        rows.append({"speed": float(s), "target_top_rate": float(target), "steps_to_settle": settle,
                     "overshoot": over})
    return rows, False
