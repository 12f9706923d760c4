"""Compare controller types (DP tables, gain-scheduled linear laws, LQR) on the same scenarios, for every walker.

Scenarios, all offline:

* the Fig. 6 velocity schedule from standing on the 1 ms simulator (5 s per
  speed for the planar walker, 8 s, Fig. 9's, for the walkers with longer
  steps): steps to settle after each switch, falls, and the accumulated
  (undiscounted) stage cost of the walker (equations (3)-(5)) over the run;
* steady-state error: from each policy's own equilibrium TOP state, 60
  return-map steps, the mean of the last 10 TOP pitch rates against the DP
  equilibrium;
* basin: the initial TOP pitch rates in [0, 3] rad/s (step 0.05; the other
  state coordinates at the equilibrium) from which the closed loop reaches
  within 0.03 rad/s of the equilibrium in 100 steps.

The return-map scenarios run on the walker's step map
(:meth:`~walker_dp_controller.problems.base.Problem.return_step`), every
trajectory of a scenario in one step-map call per step.
"""
from __future__ import annotations

import numpy as np

from ..closed_loop import FIG6_HOLD, FIG6_SCHEDULE, run_schedule, settle_table, steps_to_settle
from ..control_laws import CONTROLLER_TYPES, blend_for_speed
from ..linear_laws import LinearLibrary
from ..problems import get_problem, module_of
from ..problems.base import clip_actions

BASIN_GRID = np.arange(0.0, 3.0001, 0.05)
#: Seconds per schedule speed: the paper's 5 s for the planar walker, Fig. 9's 8 s for the others.
HOLD = {"planar": FIG6_HOLD}
LONG_HOLD = 8.0


def laws_for(library, kind: str, problem=None):
    """The laws of one controller type, by design v: the tables themselves for ``dp``."""
    return library if kind == "dp" else LinearLibrary(library, kind, problem)


def schedule_loop(model: str):
    """The 1 ms closed loop of a velocity schedule: the problem's ``CLOSED_LOOP`` (or ``SCHEDULE_LOOP``)."""
    mod = module_of(model)
    loop = getattr(mod, "CLOSED_LOOP", None) or getattr(mod, "SCHEDULE_LOOP", None)
    if loop is None:
        raise ValueError(f"walker {model!r} has no velocity-schedule closed loop (CLOSED_LOOP)")
    return loop


def rollout(problem, laws, x0, n: int):
    """``n`` return-map steps of many closed loops at once: law ``laws[i]`` from TOP state ``x0[i]``.

    Returns (states (n + 1, N, dims), nan from the step that failed on;
    fell (N,)).  The actions are clipped to what the simulator accepts.
    """
    X = np.array(x0, dtype=float).reshape(len(laws), -1)
    traj = np.full((n + 1,) + X.shape, np.nan)
    traj[0] = X
    alive = np.ones(len(laws), dtype=bool)
    groups = {}
    for i, law in enumerate(laws):
        groups.setdefault(id(law), (law, []))[1].append(i)
    groups = [(law, np.array(ix)) for law, ix in groups.values()]
    names = problem.action_names
    for k in range(n):
        U = np.empty((len(laws), len(names)))
        for law, ix in groups:
            a = law.lookup(X[ix])
            U[ix] = np.stack([np.reshape(a[nm], -1) for nm in names], axis=-1)
        live = np.nonzero(alive)[0]
        if not live.size:
            break
        U = np.stack(clip_actions(names, U[live].T, problem.params), axis=-1)
        nxt, _, fell = problem.return_step(X[live], U)
        alive[live[fell]] = False
        ok = live[~fell]
        X[ok] = nxt[~fell]
        traj[k + 1, ok] = X[ok]
    return traj, ~alive


def _start(problem, law, x0):
    """A full TOP state: ``x0`` itself, or a TOP pitch rate with the other coordinates at the equilibrium."""
    if np.ndim(x0) or len(problem.state_names) == 1:
        return np.atleast_1d(np.asarray(x0, dtype=float))
    x = problem.fixed_point(law.equilibrium)[0]
    x[0] = x0
    return x


def _iterate(law, x0, n, problem=None):
    """TOP pitch rates x0, x1, ... of ``n`` return-map steps under ``law``, and whether it fell.

    ``x0``: a TOP state, or a TOP pitch rate (the other coordinates at the law's equilibrium).
    """
    problem = problem or get_problem(getattr(law, "model", "planar"))
    traj, fell = rollout(problem, [law], [_start(problem, law, x0)], n)
    xs = traj[:, 0, 0]
    return xs[np.isfinite(xs)], bool(fell[0])


def basin(law, x_star, tol=0.03, n=100, grid=BASIN_GRID, problem=None):
    """The initial TOP pitch rates of ``grid`` that reach within ``tol`` of ``x_star`` in ``n`` steps, and their fraction."""
    problem = problem or get_problem(getattr(law, "model", "planar"))
    traj, fell = rollout(problem, [law] * len(grid), [_start(problem, law, float(g)) for g in grid], n)
    ok = ~fell & (np.abs(traj[-1, :, 0] - x_star) <= tol)
    return grid[ok], ok.mean()


def run_cost(run, problem=None):
    """Sum over the run's steps of the walker's stage cost (eq. (3) for planar) with the active v."""
    problem = problem or get_problem("planar")
    t = np.diff(run.top_time)
    acts = {n: getattr(run, n)[:-1] for n in problem.action_names}
    return float(np.sum(problem.cost_from_actions(acts, t, run.v[:-1])))


def compare(library, kinds=CONTROLLER_TYPES, schedule=FIG6_SCHEDULE, hold=None, basin_grid=BASIN_GRID,
            basin_steps: int = 100, sse_steps: int = 60) -> dict:
    """Every scenario for every controller type in ``kinds``: {kind: row} (see :func:`format_comparison`)."""
    problem = get_problem(library.model)
    loop = schedule_loop(library.model)
    hold = hold or HOLD.get(library.model, LONG_HOLD)
    pols = library.policies
    stars = [problem.fixed_point(p.equilibrium)[0] for p in pols]
    x_star = np.array([x[0] for x in stars])
    laws = {kind: laws_for(library, kind, problem) for kind in kinds}
    by_v = [laws[kind].by_v(p.v) for kind in kinds for p in pols]     # kind-major
    # the step-map scenarios of every kind in one batch per step (a step map call costs about the
    # same for one state as for hundreds)
    traj, fell = rollout(problem, by_v, stars * len(kinds), sse_steps)
    sse = np.where(fell, np.inf, np.abs(np.mean(traj[-10:, :, 0], axis=0) - np.tile(x_star, len(kinds))))
    starts = [np.concatenate([[g], x[1:]]) for x in stars for g in basin_grid] * len(kinds)
    traj, fell = rollout(problem, [law for law in by_v for _ in basin_grid], starts, basin_steps)
    ok = ~fell & (np.abs(traj[-1, :, 0] - np.tile(np.repeat(x_star, len(basin_grid)), len(kinds))) <= 0.03)
    ok = ok.reshape(len(kinds), len(pols), len(basin_grid))
    sse = sse.reshape(len(kinds), len(pols))
    out = {}
    for k, kind in enumerate(kinds):
        run = run_schedule(laws[kind], schedule, hold, loop=loop)
        rows = settle_table(run)
        basins = [(float(basin_grid[o].min()), float(basin_grid[o].max())) if o.any() else None for o in ok[k]]
        out[kind] = {"fell": run.fell, "fall_reason": run.fall_reason,
                     "settle": [r["steps_to_settle"] for r in rows],
                     "cost": run_cost(run, problem) if not run.fell else float("nan"),
                     "steady_state_error_max": float(np.max(sse[k])),
                     "basin_fraction_mean": float(np.mean(ok[k])),
                     "basin_fraction_min": float(np.min(ok[k].mean(axis=1))),
                     "basins": dict(zip([p.v for p in pols], basins))}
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


class _OneLaw:
    """A library of one law (what :func:`run_schedule` reads: ``model``, ``by_v``)."""

    def __init__(self, law, model):
        self.law, self.model = law, model

    def by_v(self, v):
        return self.law


def simulated_speed(law, model: str, hold: float = 30.0) -> tuple:
    """The 1 ms simulator from standing under one law (an ActiveLaw) for ``hold`` s.

    Returns (its settle row: steps to settle and ``mean_forward_speed``, the
    hip's forward speed from the settled TOP on; the run).
    """
    run = run_schedule(_OneLaw(law, model), (law.v,), hold, loop=schedule_loop(model))
    return settle_table(run)[0], run


def speed_transitions(library, speeds, hold_steps: int = 25, mode: str = "blend", tol: float = 0.03):
    """Walk through ``speeds`` (m/s) in order, ``hold_steps`` TOPs each, from standing.

    ``mode`` is ``blend`` (:func:`blend_for_speed`) or ``nearest``
    (PolicyLibrary.select).  Returns (rows, fell): per transition the target
    TOP rate, steps to settle (within ``tol`` and staying there) and the
    overshoot beyond the target in rad/s (0 if it approached from one side).
    """
    problem = get_problem(library.model)
    cache = {}
    for s in set(speeds):
        law, eq = blend_for_speed(library, s, problem) if mode == "blend" else \
            (library.select(s)[1], library.select(s)[1].equilibrium)
        cache[s] = (law, eq["top_pitch_rate"])
    x, rows = np.zeros(len(problem.state_names)), []
    for s in speeds:
        law, target = cache[s]
        start = x[0]
        traj, fell = rollout(problem, [law], [x], hold_steps)
        if fell[0]:
            return rows, True
        xs, x = traj[1:, 0, 0], traj[-1, 0]
        settle = steps_to_settle(xs, target, tol)
        sign = np.sign(target - start)
        over = float(max(0.0, np.max(sign * (xs - target)))) if sign != 0 else 0.0
        rows.append({"speed": float(s), "target_top_rate": float(target), "steps_to_settle": settle,
                     "overshoot": over})
    return rows, False
