"""Sweeps over cost weights, model parameters and grid resolution, run on Dask.

The paper (Section VI) doubts its own cost function and proposes "a more
exhaustive search of the space of possible optimization criteria".  A sweep
is that search: a grid of *cells*, each a full policy library (one DP solve
per desired velocity) followed by metrics, with the cells run as independent
``dask.distributed`` tasks on an embedded :class:`~distributed.LocalCluster`
or on a user's scheduler.

A spec (YAML: ``sweeps/tiny.yaml`` and the tests' tiny specs of the other walkers,
``sweeps/*_tiny.yaml``, every key explained in ``docs/sweep.md``) names the ``model`` (a walker of ``SWEEP_MODELS``: every
registered walker, the one with leg mass included), the ``velocities`` v
solved in every cell, the closed-loop ``schedule`` (its ``velocities``, each one of those, and
``hold``; default: the walker's own, :attr:`SweepModel.schedule`), the settings held ``fixed`` and
those swept as ``axes`` (the cells are their product), the ``solver`` (``discount``, ``method``)
and the ``metrics`` (default: equilibria, settle, energy, falls).

Each walker's settings (name, unit, valid range, meaning), grid checks and metrics are its
problem module's ``sweep_model(walker)`` hook, which builds its :class:`SweepModel` from this
module's pieces (:class:`Setting`, :func:`weight_settings`, :func:`common_metrics`, the checks);
only ratios of the weights shape a policy, so ``velocity`` is best held fixed while the others are
swept.  The sweepable models are the registered walkers (:mod:`walker_sim.walkers`) whose problem
module has that hook (:func:`sweep_models`, also ``SWEEP_MODELS``); a metric is a :class:`Metric`
of the model's ``metrics`` (it declares its columns, so the table header is known before any cell
runs).  The metrics are one set of functions for every walker: :func:`equilibria_metric` builds a
walker's from its state and action names, and the closed loop is the walker's schedule loop.

Engine and results (``DIR/results.csv``, one row per (cell, velocity),
floats as ``repr``, appended as cells finish and sorted at the end;
``DIR/timings.csv``; ``DIR/spec.json``), the metrics' definitions and how
to extend the sweep: ``docs/sweep.md``.
"""
from __future__ import annotations

import csv
import hashlib
import importlib.util
import itertools
import json
import math
import os
import threading
import time
import uuid
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from functools import lru_cache, partial
from pathlib import Path
from typing import Callable

import numpy as np

from walker_sim import walkers

from .closed_loop import FIG6_HOLD, FIG6_SCHEDULE
from .problems import module_of
from .problems.base import PLANAR_KEYS

RESULTS_NAME = "results.csv"
TIMINGS_NAME = "timings.csv"
SPEC_NAME = "spec.json"
FORMAT_VERSION = 1


class SweepError(Exception):
    """A sweep cannot run as asked; the message says what to change."""


# --- settings and metrics ---------------------------------------------------

def _is_number(x) -> bool:
    """A number as YAML gives it (a bool is not one)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool)


@dataclass(frozen=True)
class Setting:
    """One named, bounded knob of a model's sweep (a cost weight, parameter or grid step)."""

    name: str
    group: str              # the problem's dataclass it is a field of: "weights", "params" or "grid"
    field: str              # its field in that dataclass
    unit: str
    lo: float
    hi: float
    lo_open: bool = False   # lo excluded
    integer: bool = False
    description: str = ""

    def check(self, value):
        if not _is_number(value):
            raise SweepError(f"setting {self.name!r} must be a number ({self.unit or 'no unit'}), got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise SweepError(f"setting {self.name!r} must be finite, got {value!r}")
        if self.integer:
            if value != int(value):
                raise SweepError(f"setting {self.name!r} must be an integer, got {value!r}")
            value = int(value)
        if (value <= self.lo if self.lo_open else value < self.lo) or value > self.hi:
            raise SweepError(f"setting {self.name!r} = {value!r} is out of range {'(' if self.lo_open else '['}"
                             f"{self.lo:g}, {self.hi:g}] {self.unit}: {self.description}")
        return value


@dataclass(frozen=True)
class Metric:
    """A metric: its per-velocity and per-cell columns and ``fn(ctx) -> (cell: dict, per_v: {v: dict})``."""

    name: str
    velocity_columns: tuple
    cell_columns: tuple
    fn: Callable


@dataclass
class CellContext:
    """What a metric sees: the cell's config, its problem and policies, and the walks from standing."""

    cell: dict
    params: object
    policies: dict          # v -> PolicyTable
    fell_from_standing: dict  # v -> bool
    schedule: tuple
    hold: float
    problem: object = None  # the cell's Problem (its state and action names, fixed_point)
    walks: dict = field(default_factory=dict)   # v -> the 1 ms run walking from standing (SweepModel.walk_s)
    cache: dict = field(default_factory=dict)  # shared between metrics of one cell (e.g. the closed-loop run)


@dataclass(frozen=True)
class SweepModel:
    """A registered walker that can be swept: its settings, its metrics and a check of a cell's problem.

    A cell's problem is the walker's default one (``problem(name)`` of its
    problem module, :func:`walker_dp_controller.problems.module_of`) with the
    cell's settings replaced in its ``weights``, ``params`` and ``grid``;
    ``check(problem, where)`` raises SweepError for one the solver cannot
    take, ``where`` naming the cell.  ``schedule`` is the default closed-loop
    schedule (velocities, hold in s); ``walk_s`` > 0 walks every policy from
    standing for that long on the 1 ms simulator (falls, the cycle it ends on;
    0: the walker's equilibrium hook already walks from standing, the planar
    one); ``near_walk``: each fixed point is found from where that walk ends
    (``Problem.equilibrium_near``, one policy at a time) rather than by the
    design pipeline's ``Problem.equilibria`` (the roll walker's is a search
    from a fixed guess, per policy, at about twice the step-map calls);
    ``build(problem)`` makes a cell's transition table (None:
    ``problem.build_table()``); ``report_columns`` are (cell column, header)
    pairs the report's tables add for this walker.
    """

    walker: walkers.Walker
    settings: dict            # name -> Setting
    metrics: list             # Metric, in column order
    check: Callable
    default_metrics: tuple = ("equilibria", "settle", "energy", "falls")  # when a spec lists no `metrics`
    unused: dict = field(default_factory=dict)  # setting names this model does not use -> why (the error says)
    schedule: tuple = (FIG6_SCHEDULE, FIG6_HOLD)
    walk_s: float = 0.0
    near_walk: bool = False
    build: Callable | None = None
    report_columns: tuple = ()

    @property
    def name(self) -> str:
        return self.walker.name

    def make(self, values: dict):
        """The problem of a cell's setting values (the walker's defaults for the others)."""
        base = module_of(self.name).problem(self.name)
        groups = {"weights": {}, "params": {}, "grid": {}}
        for name, val in values.items():
            groups[self.settings[name].group][self.settings[name].field] = val
        return replace(base, **{g: replace(getattr(base, g), **kw) for g, kw in groups.items()})

    def build_table(self, problem):
        """The transition table of a cell's problem, as the design pipeline solves on it."""
        table = self.build(problem) if self.build else problem.build_table()
        return problem.prepare_table(table)

    def group_of(self, values: dict) -> tuple:
        """What a cell's transition table and (unweighted) cost terms depend on: the walker, its
        params and grid settings."""
        return self.name, tuple(sorted((n, x) for n, x in values.items() if self.settings[n].group != "weights"))

    def defaults(self) -> dict:
        """{setting: value} of the walker's default problem (the paper's weights and model, the shipped grid)."""
        base = self.make({})
        return {s.name: getattr(getattr(base, s.group), s.field) for s in self.settings.values()}

    def setting(self, name, where: str) -> Setting:
        """The setting ``name``; SweepError, saying ``where`` it was asked for, if the model has none."""
        if name in self.settings:
            return self.settings[name]
        if self.unused.get(name):
            raise SweepError(f"{where} {name!r}: {self.unused[name]}")
        raise SweepError(f"unknown {where} {name!r} for model {self.name}; settings: {', '.join(self.settings)}")

    def metric(self, name: str) -> Metric:
        for m in self.metrics:
            if m.name == name:
                return m
        raise SweepError(f"unknown metric {name!r} for model {self.name}; metrics: "
                         f"{', '.join(m.name for m in self.metrics)}")

    def columns(self, metric_names=None) -> list:
        ms = [self.metric(n) for n in (metric_names or self.default_metrics)]
        return ["cell_id", "cell_index", "model", *self.settings, "v",
                *(c for m in ms for c in m.velocity_columns), *(c for m in ms for c in m.cell_columns)]


def design_policies(problem, table, terms, velocities, options, equilibria: bool = True) -> tuple:
    """({v: policy}, {v: fell_from_standing}): :func:`walker_dp_controller.design.design_library` on the
    cell's table and cost terms (every v solved, refined and its equilibrium found together, as the
    pipeline does), except that a policy whose equilibrium search falls walking from standing is kept
    and flagged (its equilibrium is nan).  ``equilibria=False`` leaves every equilibrium nan, for the
    caller to find (:func:`near_walk_equilibria`)."""
    from .design import solve_all
    from .policy import PolicyTable
    vs = list(velocities)
    solves = solve_all(table, problem, terms, vs, options)
    solved = [(values, pi) for values, pi, _, _ in solves]
    refined = problem.refine(table, vs, solved, options)
    meta = problem.metadata(options)
    pols = [PolicyTable(
        model=problem.model, v=float(v), state_names=problem.state_names, state_axes=table.state_grid.axes,
        action_names=problem.action_names, actions={n: acts[:, i] for i, n in enumerate(problem.action_names)},
        value=values, metadata=dict(meta, **problem.policy_metadata(table, pi),
                                    solver={"method": options.method, "iterations": its, **info}))
        for v, (_, pi), (values, acts, info), (_, _, its, _) in zip(vs, solved, refined, solves)]
    nan_eq = {**dict.fromkeys(PLANAR_KEYS, float("nan")), "stable": False}
    try:
        eqs = problem.equilibria(pols, table, solved) if equilibria else [dict(nan_eq) for _ in pols]
        fell = [False] * len(vs)
    except RuntimeError:   # one of them falls: find which, one by one
        eqs, fell = [], []
        for pol, s in zip(pols, solved):
            try:
                eqs.append(problem.equilibria([pol], table, [s])[0])
                fell.append(False)
            except RuntimeError:
                eqs.append(dict(nan_eq))
                fell.append(True)
    for pol, eq in zip(pols, eqs):
        pol.metadata["equilibrium"] = eq
    return dict(zip(vs, pols)), dict(zip(vs, fell))


def standing_walks(model: "SweepModel", policies: dict, params) -> dict:
    """{v: the 1 ms closed-loop run of policy v alone from standing, ``model.walk_s`` seconds}: the
    walker's schedule loop (:func:`walker_dp_controller.analysis.compare.schedule_loop`) with a
    one-entry schedule."""
    from .analysis.compare import schedule_loop
    from .closed_loop import run_schedule
    from .policy import PolicyLibrary
    loop, lib = schedule_loop(model.name), PolicyLibrary(list(policies.values()))
    return {v: run_schedule(lib, (v,), model.walk_s, params=params, loop=loop) for v in policies}


def walk_guess(run, problem) -> dict:
    """The last TOP of a walk as an equilibrium-shaped guess: ``top_<state>`` and the actions taken
    there, for those the run logs."""
    names = ["top_" + n for n in problem.state_names] + list(problem.action_names)
    return {n: float(getattr(run, n)[-1]) for n in names if getattr(run, n, None) is not None and len(getattr(run, n))}


def near_walk_equilibria(problem, policies: dict, walks: dict) -> None:
    """Each standing policy's fixed point from where its walk from standing ends (``equilibrium_near``)."""
    for v, pol in policies.items():
        if not walks[v].fell:
            pol.metadata["equilibrium"] = problem.equilibrium_near(pol, walk_guess(walks[v], problem))


# --- settings and checks ------------------------------------------------------

def weight_settings(cost: str, torso: bool = False) -> tuple:
    """The cost weights of ``cost`` (an equation) as settings; ``torso``: with eq. (5)'s torso weight."""
    out = [Setting("torque", "weights", "torque", "", 0.0, 1e6, description=f"w_torque of {cost} (paper 10)"),
           Setting("swing", "weights", "swing", "", 0.0, 1e6, description=f"w_swing of {cost} (paper 1)"),
           Setting("velocity", "weights", "velocity", "", 0.0, 1e6, lo_open=True,
                   description=f"w_velocity of {cost} (paper 10)")]
    if torso:
        out.append(Setting("torso", "weights", "torso", "", 0.0, 1e6,
                           description="w_torso of eq. (5), on the squared torso target (paper 100)"))
    return tuple(out)


def limit_setting(name: str, field_: str, hi: float, what: str) -> Setting:
    return Setting(name, "params", field_, "N m" if "torque" in name else "rad", 0.0, hi, lo_open=True,
                   description=what)


def check_divides(where: str, steps) -> None:
    """SweepError unless each (name, step, span, what) step divides its span."""
    for name, step, span, what in steps:
        if abs(span / step - round(span / step)) > 1e-6:
            raise SweepError(f"{where}: {name} = {step:g} does not divide its range {span:g} ({what}); "
                             f"pick a step that does")


def check_two_or_more(where: str, axes, names: str) -> None:
    if min(len(a) for a in axes) < 2:
        raise SweepError(f"{where}: the grid steps leave fewer than 2 values on an axis; use a smaller {names}")


def check_step_angle_span(where: str, grid, p) -> None:
    if not 0 < grid.step_angle_min < grid.step_angle_max < p.max_step_angle:
        raise SweepError(f"{where}: the step angles need 0 < step_angle_min < step_angle_max < "
                         f"{p.max_step_angle:g} rad; got {grid.step_angle_min:g} .. {grid.step_angle_max:g}")


def pitch_rates_setting(shipped: int) -> Setting:
    """``n_pitch_rates``: the TOP pitch-rate grid of the walkers whose grid spec names it so."""
    return Setting("n_pitch_rates", "grid", "n_pitch_rates", "", 3, 1001, integer=True,
                   description=f"pitch-rate grid points over [0, 3] rad/s (shipped {shipped})")


def step_angle_settings(lo: float, hi: float, step: float) -> tuple:
    """``step_angle_min``, ``step_angle_max``, ``step_angle_step`` of an action grid (the shipped values)."""
    return (Setting("step_angle_min", "grid", "step_angle_min", "rad", 0.0, 1.0, lo_open=True,
                    description=f"smallest step angle of the action grid (shipped {lo:g} rad)"),
            Setting("step_angle_max", "grid", "step_angle_max", "rad", 0.0, 1.0, lo_open=True,
                    description=f"largest step angle of the action grid, < 1 rad (shipped {hi:g} rad)"),
            Setting("step_angle_step", "grid", "step_angle_step", "rad", 0.0, 0.5, lo_open=True,
                    description=f"step-angle resolution (shipped {step:g} rad)"))


def torque_step_setting(shipped: float) -> Setting:
    """``torque_step``: the ankle-torque resolution of an action grid (the shipped value)."""
    return Setting("torque_step", "grid", "torque_step", "N m", 0.0, 1.0, lo_open=True,
                   description=f"ankle-torque resolution (shipped {shipped:g} N m)")


def refine_levels_setting(shipped: int) -> Setting:
    """``refine_levels``: the coarse-to-fine action search of the walkers whose grid spec has one."""
    return Setting("refine_levels", "grid", "refine_levels", "", 0, 6, integer=True,
                   description="levels of the coarse-to-fine action search after the grid solve, the step "
                               f"halved at each (shipped {shipped}; 0: none)")


def leg_length_setting() -> Setting:
    """``leg_length`` of the walkers whose params name it so (the paper's 1 m legs)."""
    return Setting("leg_length", "params", "leg_length", "m", 0.0, 10.0, lo_open=True,
                   description="leg length (paper 1 m)")


def settings_table(*settings) -> dict:
    """{name: Setting} in the given order (a SweepModel's ``settings``)."""
    return {s.name: s for s in settings}


# --- metrics --------------------------------------------------------------------

#: a policy's walk from standing ends on a cycle when its last CYCLE_TOPS TOP pitch rates spread over
#: more than CYCLE_TOL (rad/s)
CYCLE_TOPS = 10
CYCLE_TOL = 0.01


def energy_per_metre(step_angle, ankle_torque, leg_length):
    """Ankle work per metre walked over TOP-to-TOP steps (J/m), ``sum |tau dtheta| / sum dx``.

    ``dtheta`` is the stance-leg rotation over one TOP-to-TOP step: phi/2 on
    the old stance leg up to touchdown, then phi/2 on the new one back to the
    vertical, so ``dtheta = phi`` (step_angle, rad).  The torque ``tau``
    (ankle_torque, N m) is held through the whole step and omega > 0 on a
    completed step, so ``|tau dtheta| = |integral tau omega dt|``.  ``dx`` is
    the hip's advance, the foot spacing ``2 l sin(phi / 2)`` (m).
    Arrays over steps; nan when no distance is walked.
    """
    phi = np.asarray(step_angle, dtype=float)
    tau = np.asarray(ankle_torque, dtype=float)
    dist = np.sum(2.0 * leg_length * np.sin(0.5 * phi))
    if not dist > 0:
        return float("nan")
    return float(np.sum(np.abs(tau * phi)) / dist)


def walk_end(run) -> dict:
    """Where a walk from standing ends: ``cycle_amplitude``, the spread (max - min) of its last
    CYCLE_TOPS TOP pitch rates (rad/s), and ``on_cycle`` (1 when that spread exceeds CYCLE_TOL)."""
    tail = np.asarray(run.top_pitch_rate[-CYCLE_TOPS:], dtype=float)
    amp = float(np.ptp(tail)) if tail.size else float("nan")
    return {"cycle_amplitude": amp, "on_cycle": int(not amp <= CYCLE_TOL)}


def _metric_equilibria(ctx: CellContext, extras=(), cell_extras=()):
    """Fixed point of each policy (TOP state ``top_<state>`` and actions by name, ``Problem.fixed_point``),
    where its walk from standing ends, and the cell's speed range."""
    problem = ctx.problem
    states = ["top_" + n for n in problem.state_names]
    per_v = {}
    for v, pol in ctx.policies.items():
        if ctx.fell_from_standing[v]:
            per_v[v] = {"fell_from_standing": 1}          # the other columns blank
            continue
        e = pol.equilibrium
        x, u = problem.fixed_point(e)
        d = {"fell_from_standing": 0, **dict(zip(states, x)), "forward_speed": e["forward_speed"],
             **dict(zip(problem.action_names, u)), "step_time": e["step_time"], "stable": int(e["stable"]),
             **{k: e[k] for k in extras}}
        if v in ctx.walks:
            d.update(walk_end(ctx.walks[v]))
        d["energy_per_metre"] = energy_per_metre(d["step_angle"], d["ankle_torque"], ctx.params.leg_length)
        per_v[v] = d
    ok = [d for d in per_v.values() if not d["fell_from_standing"]]
    speeds = [d["forward_speed"] for d in ok]
    lo, hi = (min(speeds), max(speeds)) if speeds else (None, None)
    cell = {"speed_min": lo, "speed_max": hi, "speed_range": hi - lo if speeds else None,
            "policies_falling": sum(int(f) for f in ctx.fell_from_standing.values())}
    if ctx.walks:
        cell["policies_on_cycle"] = sum(d["on_cycle"] for d in ok)
    for name, col, reduce in cell_extras:
        cell[name] = reduce(d[col] for d in ok) if ok else None
    return cell, per_v


def equilibria_metric(walker, extras=(), walk=False, cell_extras=()) -> Metric:
    """The ``equilibria`` metric of a walker: per v ``fell_from_standing``, ``top_<state>`` of its
    state names, ``forward_speed``, its actions, ``step_time``, ``stable``, the equilibrium's own
    ``extras``, with ``walk`` the walk's ``cycle_amplitude`` and ``on_cycle``, and
    ``energy_per_metre``; per cell the speed range, ``policies_falling``, with ``walk``
    ``policies_on_cycle``, and ``cell_extras`` (name, per-v column, reduction over the policies)."""
    per_v = ("fell_from_standing", *("top_" + n for n in walker.state_names), "forward_speed",
             *walker.action_names, "step_time", "stable", *extras,
             *(("cycle_amplitude", "on_cycle") if walk else ()), "energy_per_metre")
    cell = ("speed_min", "speed_max", "speed_range", "policies_falling",
            *(("policies_on_cycle",) if walk else ()), *(name for name, _, _ in cell_extras))
    return Metric("equilibria", per_v, cell, partial(_metric_equilibria, extras=extras, cell_extras=cell_extras))


def _schedule_run(ctx: CellContext):
    if "run" not in ctx.cache:
        from .analysis.compare import schedule_loop
        from .closed_loop import run_schedule
        from .policy import PolicyLibrary
        lib = PolicyLibrary(list(ctx.policies.values()))
        ctx.cache["run"] = run_schedule(lib, ctx.schedule, ctx.hold, params=ctx.params,
                                        loop=schedule_loop(ctx.cell["model"]))
    return ctx.cache["run"]


def _metric_settle(ctx: CellContext):
    """Steps to settle in each segment of the closed-loop schedule (closed_loop.settle_table).

    Per velocity: the most steps any segment entering that v took (blank if one
    never settles, or v is not in the schedule).  Per cell: the total over the
    segments (blank if one never settles) and a penalised total in which a
    segment that never settles counts as its step count + 1, so that cells
    whose policies end in a small limit cycle still rank.
    """
    from .closed_loop import settle_table
    run = _schedule_run(ctx)
    rows = settle_table(run)
    steps = {v: [] for v in ctx.policies}     # steps to settle (None: never) of the segments entering v
    for r in rows:
        steps[min(ctx.policies, key=lambda u: abs(u - r["v"]))].append(r["steps_to_settle"])
    per_v = {v: {"settle_steps": max(s) if s and None not in s else None, "schedule_segments": len(s)}
             for v, s in steps.items()}
    done = [r["steps_to_settle"] for r in rows]
    unsettled = done.count(None)
    penalised = sum(r["steps_in_segment"] + 1 if n is None else n for r, n in zip(rows, done))
    return {"settle_steps_total": None if unsettled else sum(done), "settle_steps_penalised": penalised,
            "unsettled_segments": unsettled, "schedule_fell": int(run.fell)}, per_v


def _metric_energy(ctx: CellContext):
    """Ankle work per metre over the whole closed-loop schedule (see energy_per_metre)."""
    run = _schedule_run(ctx)
    if run.fell or len(run.top_time) < 2:
        return {"schedule_energy_per_metre": None, "schedule_distance": None}, {}
    # action k acts from TOP k to TOP k+1: the completed steps are 0 .. n-2
    e = energy_per_metre(run.step_angle[:-1], run.ankle_torque[:-1], ctx.params.leg_length)
    return {"schedule_energy_per_metre": e, "schedule_distance": float(run.hip_x[-1] - run.hip_x[0])}, {}


def _metric_falls(ctx: CellContext):
    """Falls: policies that fall walking from standing, plus a fall in the schedule run."""
    falls = sum(int(f) for f in ctx.fell_from_standing.values()) + int(_schedule_run(ctx).fell)
    return {"falls": falls}, {}


def common_metrics(walker, **equilibria) -> list:
    """The metrics every walker has: its equilibria, then settle, energy and falls."""
    return [equilibria_metric(walker, **equilibria),
            Metric("settle", ("settle_steps", "schedule_segments"),
                   ("settle_steps_total", "settle_steps_penalised", "unsettled_segments", "schedule_fell"),
                   _metric_settle),
            Metric("energy", (), ("schedule_energy_per_metre", "schedule_distance"), _metric_energy),
            Metric("falls", (), ("falls",), _metric_falls)]


#: seconds each policy of a walker with ``walk_s`` walks from standing on the 1 ms simulator (all but planar)
WALK_S = 15.0
#: the report's column of the walkers that walk from standing: how many policies end on a cycle
ON_CYCLE = ("policies_on_cycle", "on a cycle")


@lru_cache(maxsize=1)
def sweep_models() -> dict:
    """{walker name: SweepModel}: the registered walkers whose problem module has ``sweep_model(walker)``,
    in registry order (each module's hook builds its settings, checks and metrics from this module's
    pieces)."""
    out = {}
    for w in walkers.WALKERS.values():
        hook = getattr(module_of(w.name), "sweep_model", None)
        if hook is not None:
            out[w.name] = hook(w)
    return out


def __getattr__(name):
    if name == "SWEEP_MODELS":       # built on first use: the problem modules' hooks import this module
        return sweep_models()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def get_model(name: str) -> SweepModel:
    models = sweep_models()
    if name not in models:
        raise SweepError(f"model {name!r} cannot be swept in this build; sweepable models: "
                         f"{', '.join(models)}")
    return models[name]


# --- spec -------------------------------------------------------------------

SPEC_KEYS = ("model", "velocities", "schedule", "fixed", "axes", "solver", "metrics")


def _velocities(value, what) -> list:
    if not isinstance(value, (list, tuple)) or not value:
        raise SweepError(f"{what} must be a non-empty list of numbers, got {value!r}")
    for x in value:
        if not _is_number(x) or not math.isfinite(x):
            raise SweepError(f"{what} must hold finite numbers, got {x!r}")
        if x <= 0:
            raise SweepError(f"{what} must be positive (m/s), got {x!r}")
    return [float(x) for x in value]


def _check_keys(raw: dict, allowed, what: str):
    extra = [k for k in raw if k not in allowed]
    if extra:
        raise SweepError(f"unknown {what} key(s) {', '.join(map(str, extra))}; allowed: {', '.join(allowed)}")


def _section(raw: dict, key: str, message: str, allowed=None) -> dict:
    """``raw[key]`` ({} if absent or empty): a mapping (else SweepError ``message``) with keys in ``allowed``."""
    got = raw.get(key) or {}
    if not isinstance(got, dict):
        raise SweepError(message)
    if allowed:
        _check_keys(got, allowed, key)
    return got


def normalise_spec(raw) -> dict:
    """Validate a spec (a dict, e.g. from YAML) and return it with every default filled in."""
    if not isinstance(raw, dict):
        raise SweepError(f"a sweep spec is a mapping with keys {', '.join(SPEC_KEYS)}; got {type(raw).__name__}")
    _check_keys(raw, SPEC_KEYS, "spec")
    model = get_model(raw.get("model", next(iter(sweep_models()))))
    if "velocities" not in raw:
        raise SweepError("the spec needs `velocities:`, the desired velocities v (m/s) solved in every cell")
    vs = _velocities(raw["velocities"], "velocities")
    if len(set(vs)) != len(vs):
        raise SweepError(f"velocities must be distinct, got {vs}")
    vs = sorted(vs)
    sched = _section(raw, "schedule", "schedule must be a mapping with `velocities` (list, m/s) and `hold` (s)",
                     ("velocities", "hold"))
    default_velocities, default_hold = model.schedule
    sv = _velocities(sched.get("velocities", list(default_velocities)), "schedule.velocities")
    missing = [v for v in sv if v not in vs]
    if missing:
        raise SweepError(f"schedule velocities {missing} are not among the cell velocities {vs}: the schedule "
                         f"names policies by design v, so add them to `velocities` or change the schedule")
    hold = sched.get("hold", default_hold)
    if not _is_number(hold) or not 0.5 <= hold <= 60:
        raise SweepError(f"schedule.hold must be a number of seconds in [0.5, 60], got {hold!r}")
    both = "`fixed` maps a setting to one number and `axes` maps a setting to a list of numbers"
    fixed_raw, axes_raw = _section(raw, "fixed", both), _section(raw, "axes", both)
    fixed = {name: model.setting(name, "fixed setting").check(val) for name, val in fixed_raw.items()}
    axes = {}
    for name, vals in axes_raw.items():
        setting = model.setting(name, "axis")
        if name in fixed:
            raise SweepError(f"setting {name!r} is both fixed and an axis; keep one")
        if not isinstance(vals, (list, tuple)) or not vals:
            raise SweepError(f"axis {name!r} must be a non-empty list of numbers, got {vals!r}")
        axes[name] = [setting.check(v) for v in vals]
        if len(set(axes[name])) != len(axes[name]):
            raise SweepError(f"axis {name!r} repeats a value: {axes[name]}")
    solver = _section(raw, "solver", "solver must be a mapping with `discount` and `method`",
                      ("discount", "method"))
    discount = solver.get("discount", 0.99)
    if not _is_number(discount) or not 0 < discount < 1:
        raise SweepError(f"solver.discount must be in (0, 1), got {discount!r}")
    method = solver.get("method", "policy_iteration")
    if method not in ("policy_iteration", "value_iteration"):
        raise SweepError(f"solver.method must be policy_iteration or value_iteration, got {method!r}")
    metrics = raw.get("metrics", list(model.default_metrics))
    if not isinstance(metrics, (list, tuple)) or not metrics or not all(isinstance(m, str) for m in metrics):
        raise SweepError(f"metrics must be a list of metric names, got {metrics!r}")
    if len(set(metrics)) != len(metrics):
        raise SweepError(f"metrics repeats a name: {metrics}")
    for m in metrics:
        model.metric(m)
    spec = {"format_version": FORMAT_VERSION, "model": model.name, "velocities": vs, "metrics": list(metrics),
            "schedule": {"velocities": sv, "hold": float(hold)},
            "fixed": fixed, "axes": axes, "solver": {"discount": float(discount), "method": method}}
    for c in expand_cells(spec):  # every cell must make a valid problem (e.g. grid steps that fit the bounds)
        try:
            problem = model.make(c["values"])
        except (TypeError, ValueError) as e:
            raise SweepError(f"cell {c['values']} is not a valid problem: {e}") from None
        model.check(problem, f"cell {c['values']}")
    return spec


def load_spec(path) -> dict:
    import yaml
    path = Path(path)
    if not path.is_file():
        raise SweepError(f"no such spec file: {path}")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise SweepError(f"{path} is not valid YAML: {e}") from None
    try:
        return normalise_spec(raw)
    except SweepError as e:
        raise SweepError(f"{path}: {e}") from None


def expand_cells(spec: dict) -> list:
    """The cells of a normalised spec: dicts with cell_index, cell_id and all setting values."""
    model = get_model(spec["model"])
    base = {**model.defaults(), **spec["fixed"]}
    names = list(spec["axes"])
    metrics = spec.get("metrics", list(model.default_metrics))
    cells = []
    for i, combo in enumerate(itertools.product(*(spec["axes"][n] for n in names))):
        cell = {"model": model.name, "values": {**base, **dict(zip(names, combo))},
                "velocities": spec["velocities"], "schedule": spec["schedule"], "solver": spec["solver"],
                "metrics": metrics}
        ident = json.dumps({**cell, "format_version": FORMAT_VERSION}, sort_keys=True)
        cells.append({"cell_index": i, "cell_id": hashlib.sha256(ident.encode()).hexdigest()[:16], **cell})
    return cells


# --- one cell (runs on a worker) ---------------------------------------------

TABLE_CACHE_SIZE = 4  # transition tables kept per worker process (a shipped-grid table is ~100 MiB)
_TABLE_LOCK = threading.Lock()


@lru_cache(maxsize=TABLE_CACHE_SIZE)
def _table(group: tuple):
    """The transition table and cost terms of a (parameters, grid) group, :meth:`SweepModel.group_of`."""
    name, settings = group
    model = get_model(name)
    problem = model.make(dict(settings))
    table = model.build_table(problem)
    return table, problem.cost_terms(table)


def evaluate_cell(cell: dict) -> dict:
    """Solve a cell's policies and measure them; returns {"rows": [...], "seconds", "table_built", "pid"}.

    Pure function of ``cell``: the same cell gives bit-identical rows on any
    worker, cached table or not.
    """
    from .dp.solver import SolverOptions
    t0 = time.perf_counter()
    model = get_model(cell["model"])
    values = cell["values"]
    problem = model.make(values)
    with _TABLE_LOCK:   # one build at a time, so that `built` says whether this cell built its table
        misses = _table.cache_info().misses
        table, terms = _table(model.group_of(values))
        built = _table.cache_info().misses > misses
    opts = SolverOptions(discount=cell["solver"]["discount"], method=cell["solver"]["method"])
    policies, fell = design_policies(problem, table, terms, cell["velocities"], opts,
                                     equilibria=not model.near_walk)
    walks = standing_walks(model, policies, problem.params) if model.walk_s > 0 else {}
    fell = {v: f or (v in walks and walks[v].fell) for v, f in fell.items()}
    if model.near_walk:
        near_walk_equilibria(problem, policies, walks)
    ctx = CellContext(cell=cell, params=problem.params, policies=policies, fell_from_standing=fell,
                      schedule=tuple(cell["schedule"]["velocities"]), hold=cell["schedule"]["hold"],
                      problem=problem, walks=walks)
    cell_cols, per_v = {}, {v: {} for v in cell["velocities"]}
    for m in (model.metric(n) for n in cell["metrics"]):
        c, pv = m.fn(ctx)
        cell_cols.update(c)
        for v, d in pv.items():
            per_v[v].update(d)
    rows = [{"cell_id": cell["cell_id"], "cell_index": cell["cell_index"], "model": cell["model"], **values,
             "v": v, **per_v[v], **cell_cols} for v in cell["velocities"]]
    return {"rows": rows, "seconds": time.perf_counter() - t0, "table_built": built, "pid": os.getpid()}


# --- the tidy table ----------------------------------------------------------

def _fmt(x) -> str:
    if x is None:
        return ""
    if isinstance(x, (bool, np.bool_, int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return "" if math.isnan(x) else repr(x)
    return str(x)


def format_rows(rows, columns) -> list:
    """The csv fields of ``rows`` (dicts) in ``columns`` order: floats as repr, missing as empty."""
    return [[_fmt(r.get(c)) for c in columns] for r in rows]


def read_results(path) -> list:
    """Rows of a sweep's csv (results.csv, timings.csv) as dicts of strings (empty string = missing)."""
    path = Path(path)
    if not path.is_file():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _load_done(out: Path, columns, cells) -> set:
    """Keep the complete cells already in results.csv (rewriting it without partial ones); return their ids."""
    path = out / RESULTS_NAME
    if not path.is_file():
        _append(path, [columns])
        return set()
    with path.open(newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header != columns:
            raise SweepError(f"{path} has other columns than this build writes; use a new --out directory")
        rows = [r for r in reader if len(r) == len(columns)]
    by_id = {c["cell_id"]: c for c in cells}
    groups: dict = {}
    for r in rows:
        groups.setdefault(r[0], []).append(r)
    foreign = [cid for cid in groups if cid not in by_id]
    if foreign:
        raise SweepError(f"{path} holds {len(foreign)} cell(s) that this spec does not define (written by "
                         f"another build?); use a new --out directory")
    keep = {cid for cid, rs in groups.items()
            if sorted(float(x[columns.index("v")]) for x in rs) == by_id[cid]["velocities"]}
    _rewrite(path, columns, [r for r in rows if r[0] in keep])
    return keep


def _rewrite(path: Path, columns, rows):
    """Replace the csv at ``path`` by the header ``columns`` and ``rows`` (lists of cells), atomically."""
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(columns)
        w.writerows(rows)
    os.replace(tmp, path)


def _finalise(out: Path, columns):
    """Rewrite results.csv sorted by (cell_index, v): the same bytes whatever the scheduling."""
    path = out / RESULTS_NAME
    with path.open(newline="") as f:
        rows = list(csv.reader(f))[1:]
    ic, iv = columns.index("cell_index"), columns.index("v")
    _rewrite(path, columns, sorted(rows, key=lambda r: (int(r[ic]), float(r[iv]))))


def _append(path: Path, rows):
    with path.open("a", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows(rows)
        f.flush()
        os.fsync(f.fileno())


def prepare_out(spec: dict, out) -> tuple:
    """Create or check DIR against the spec; returns (out, cells, columns, done_ids)."""
    model = get_model(spec["model"])
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    spec_path = out / SPEC_NAME
    text = json.dumps(spec, indent=2) + "\n"  # insertion order: the axes as the spec lists them
    if spec_path.is_file():
        if json.loads(spec_path.read_text()) != json.loads(text):
            raise SweepError(f"{out} holds a sweep of a different spec; use a new --out directory "
                             f"(or delete {out} to start over)")
    else:
        spec_path.write_text(text)
    cells = expand_cells(spec)
    columns = model.columns(spec.get("metrics"))
    done = _load_done(out, columns, cells)
    return out, cells, columns, done


# --- the engine --------------------------------------------------------------

WAIT_FOR_WORKERS_S = 60.0  # s a user's scheduler may take to get its first worker


def make_client(scheduler=None, n_workers=None):
    """(client, cluster-or-None): connect to ``scheduler`` or start an embedded LocalCluster.

    The embedded cluster runs ``n_workers`` worker *processes* (default: the
    machine's cores) with one thread each: the DP is numpy-bound and holds
    the GIL in places, so processes, not threads, give the parallel speed-up.
    Its dashboard binds a free port on 127.0.0.1.
    """
    import logging
    from distributed import Client, LocalCluster
    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError) as e:
            raise SweepError(f"cannot reach the Dask scheduler at {scheduler} ({e}); start one with "
                             f"`dask scheduler` and workers with `dask worker {scheduler}`, "
                             f"or leave out --scheduler for an embedded cluster") from None
        try:
            client.wait_for_workers(1, timeout=WAIT_FOR_WORKERS_S)
        except TimeoutError:
            client.close()
            raise SweepError(f"the Dask scheduler at {scheduler} has no workers after {WAIT_FOR_WORKERS_S:g} s; "
                             f"start some with `dask worker {scheduler}`") from None
        return client, None
    n = n_workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address="127.0.0.1:0", host="127.0.0.1",
                           silence_logs=logging.ERROR)
    return Client(cluster), cluster


def dashboard_line(client, embedded: bool) -> str:
    """Where the Dask dashboard is (the live view of tasks, workers and memory)."""
    services = client.scheduler_info().get("services", {})
    if "dashboard" not in services:
        return "Dask dashboard: not served by this scheduler; progress is shown below"
    line = f"Dask dashboard: {client.dashboard_link}"
    if embedded and importlib.util.find_spec("bokeh") is None:
        line += ("  (bokeh is not installed, so that page only says so: `pip install bokeh` "
                 "for the live task view; progress is shown below)")
    return line


def run_sweep(spec: dict, out, scheduler=None, n_workers=None, progress=True, on_cell=None,
              log=print, client=None) -> dict:
    """Run (or resume) a sweep; returns {"cells", "computed", "skipped", "seconds", "out"}.

    ``on_cell(result, n_done, n_total)`` is called after each finished cell's
    rows are on disk (a test hook; raising from it interrupts the sweep,
    which a rerun then resumes).  ``client`` reuses an existing Dask client.
    """
    from distributed import as_completed
    out, cells, columns, done = prepare_out(spec, out)
    todo = [c for c in cells if c["cell_id"] not in done]
    res_path, tim_path = out / RESULTS_NAME, out / TIMINGS_NAME
    if not tim_path.is_file():
        _append(tim_path, [["cell_id", "cell_index", "seconds", "table_built", "worker_pid"]])
    log(f"sweep: {len(cells)} cells x {len(spec['velocities'])} velocities; "
        f"{len(done)} already in {res_path}, {len(todo)} to run")
    t0 = time.perf_counter()
    if todo:
        from tqdm import tqdm
        with ExitStack() as stack:
            cluster = None
            if client is None:
                client, cluster = make_client(scheduler, n_workers or min(len(todo), os.cpu_count() or 1))
                if cluster is not None:
                    stack.callback(cluster.close)
                stack.callback(client.close)
            log(dashboard_line(client, embedded=cluster is not None))
            # A fresh token per run: cancelling an interrupted run's futures is asynchronous,
            # and a rerun on the same client under the same keys would be cancelled with them.
            run = uuid.uuid4().hex[:8]
            futures = client.map(evaluate_cell, todo, key=[f"walker-sweep-{c['cell_id']}-{run}" for c in todo],
                                 pure=False)
            stack.callback(client.cancel, futures)
            bar = stack.enter_context(tqdm(total=len(cells), initial=len(done), desc="sweep", unit="cell",
                                           disable=not progress))
            for n_done, fut in enumerate(as_completed(futures), start=len(done) + 1):
                try:
                    res = fut.result()
                except Exception as e:  # noqa: BLE001 - say which cell failed
                    raise SweepError(f"a cell failed ({type(e).__name__}: {e}); the finished cells "
                                     f"are kept in {res_path}, rerun to resume") from e
                _append(res_path, format_rows(res["rows"], columns))
                r0 = res["rows"][0]
                _append(tim_path, [[r0["cell_id"], r0["cell_index"], f"{res['seconds']:.4f}",
                                    int(res["table_built"]), res["pid"]]])
                bar.update(1)
                if on_cell is not None:
                    on_cell(res, n_done, len(cells))
    _finalise(out, columns)
    secs = time.perf_counter() - t0
    log(f"sweep: done in {secs:.1f} s; {len(cells) * len(spec['velocities'])} rows in {res_path}")
    return {"cells": len(cells), "computed": len(todo), "skipped": len(done), "seconds": secs,
            "out": str(out)}
