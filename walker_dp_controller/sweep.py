"""Sweeps over cost weights, model parameters and grid resolution, run on Dask.

The paper (Section VI) doubts its own cost function and proposes "a more
exhaustive search of the space of possible optimization criteria".  A sweep
is that search: a grid of *cells*, each a full policy library (one DP solve
per desired velocity) followed by metrics, with the cells run as independent
``dask.distributed`` tasks on an embedded :class:`~distributed.LocalCluster`
or on a user's scheduler.

Spec (YAML, see ``sweeps/paper_weights.yaml``)::

    model: planar                    # a registered walker with a sweep (SWEEP_MODELS)
    velocities: [0.75, 1.0, 2.5, 5.0, 10.0]   # desired v (m/s) solved in every cell
    schedule:                        # closed-loop settle test (default: Fig. 6)
      velocities: [2.5, 1.0, 5.0, 0.75, 10.0, 2.5]   # each must be in `velocities`
      hold: 5.0                      # s per entry
    fixed: {n_states: 151}           # settings held at one value (others: defaults)
    axes:                            # settings swept: the cells are the product
      torque: [5, 10, 20]
      swing: [0.5, 1, 2]
    solver: {discount: 0.99, method: policy_iteration}
    metrics: [equilibria, settle, energy, falls]   # the default; add `push` for push recovery

The settings of the planar model are :data:`PLANAR_SETTINGS` (name, unit,
valid range, meaning); only ratios of the weights shape a policy, so
``velocity`` is best held fixed while ``torque`` and ``swing`` are swept.
The sweepable models are the registered walkers (:mod:`walker_sim.walkers`)
whose body has a :class:`SweepModel` factory in ``SWEEP_BODIES``; a metric
is a :class:`Metric` of the model's ``metrics`` (it declares its columns, so
the table header is known before any cell runs).

Engine and results (``DIR/results.csv``, one row per (cell, velocity),
floats as ``repr``, appended as cells finish and sorted at the end;
``DIR/timings.csv``; ``DIR/spec.json``), the metrics' definitions and how
to extend the sweep: ``docs/sweep.md``.
"""
from __future__ import annotations

import csv
import hashlib
import importlib.util
import io
import itertools
import json
import math
import os
import threading
import time
import uuid
from collections import OrderedDict
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Callable

import numpy as np

from walker_sim import walkers

RESULTS_NAME = "results.csv"
TIMINGS_NAME = "timings.csv"
SPEC_NAME = "spec.json"
FORMAT_VERSION = 1


class SweepError(Exception):
    """A sweep cannot run as asked; the message says what to change."""


# --- settings and metrics ---------------------------------------------------

@dataclass(frozen=True)
class Setting:
    """One named, bounded knob of a model's sweep (a cost weight, parameter or grid step)."""

    name: str
    group: str              # "weights", "params" or "grid"
    field: str              # the dataclass field it sets
    unit: str
    lo: float
    hi: float
    lo_open: bool = False   # lo excluded
    integer: bool = False
    description: str = ""

    def check(self, value):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SweepError(f"setting {self.name!r} must be a number ({self.unit or 'no unit'}), got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise SweepError(f"setting {self.name!r} must be finite, got {value!r}")
        if self.integer:
            if value != int(value):
                raise SweepError(f"setting {self.name!r} must be an integer, got {value!r}")
            value = int(value)
        bad_lo = value <= self.lo if self.lo_open else value < self.lo
        if bad_lo or value > self.hi:
            left = "(" if self.lo_open else "["
            raise SweepError(f"setting {self.name!r} = {value!r} is out of range {left}{self.lo:g}, "
                             f"{self.hi:g}] {self.unit}: {self.description}")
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
    """What a metric sees: the cell's config, its policies and the model objects."""

    cell: dict
    params: object
    policies: dict          # v -> PolicyTable
    fell_from_standing: dict  # v -> bool
    schedule: tuple
    hold: float
    cache: dict = field(default_factory=dict)  # shared between metrics of one cell (e.g. the closed-loop run)


@dataclass
class SweepModel:
    """A model that can be swept: its settings and how a cell is built, solved and measured.

    make(values) -> problem; group_of(values) -> hashable key of what the
    transition table depends on; defaults() -> {setting: value};
    design(problem, table, terms, v, options) -> (policy, fell_from_standing).
    """

    name: str
    settings: dict            # name -> Setting
    metrics: list             # Metric, in column order
    make: Callable
    group_of: Callable
    defaults: Callable
    design: Callable
    default_metrics: tuple = ()   # names computed when a spec does not list `metrics`
    unused: dict = field(default_factory=dict)  # setting names this model does not use -> why (the error says)

    def metric(self, name: str) -> Metric:
        for m in self.metrics:
            if m.name == name:
                return m
        raise SweepError(f"unknown metric {name!r} for model {self.name}; metrics: "
                         f"{', '.join(m.name for m in self.metrics)}")

    def columns(self, metric_names=None) -> list:
        ms = [self.metric(n) for n in (metric_names or self.default_metrics)]
        cols = ["cell_id", "cell_index", "model", *self.settings, "v"]
        for m in ms:
            cols += list(m.velocity_columns)
        for m in ms:
            cols += list(m.cell_columns)
        return cols


# --- the planar model -------------------------------------------------------

PLANAR_SETTINGS = {s.name: s for s in (
    Setting("torque", "weights", "torque", "", 0.0, 1e6, description="w_torque of eq. (3) (paper 10)"),
    Setting("swing", "weights", "swing", "", 0.0, 1e6, description="w_swing of eq. (3) (paper 1)"),
    Setting("velocity", "weights", "velocity", "", 0.0, 1e6, lo_open=True,
            description="w_velocity of eq. (3) (paper 10)"),
    Setting("mass", "params", "mass", "kg", 0.0, 1e3, lo_open=True, description="hip point mass (paper 1 kg)"),
    Setting("leg_length", "params", "leg_length", "m", 0.0, 10.0, lo_open=True,
            description="leg length (paper 1 m)"),
    Setting("torque_limit", "params", "max_ankle_torque", "N m", 0.0, 10.0, lo_open=True,
            description="ankle torque bound |tau| (paper 1 N m)"),
    Setting("n_states", "grid", "n_states", "", 5, 2001, integer=True,
            description="pitch-rate grid points over [0, 3] rad/s (shipped 301)"),
    Setting("step_angle_step", "grid", "step_angle_step", "rad", 0.0, 0.25, lo_open=True,
            description="step-angle resolution (shipped 0.01 rad)"),
    Setting("torque_step", "grid", "torque_step", "N m", 0.0, 1.0, lo_open=True,
            description="ankle-torque resolution (shipped 0.05 N m)"),
)}
# settings the planar cost does not use (named so the error can say why)
PLANAR_UNUSED = {"torso": "the torso weight (eq. 5) does not enter the planar cost (eq. 3); "
                          "sweep it with a torso model"}


def _split(values: dict, settings: dict) -> dict:
    out = {"weights": {}, "params": {}, "grid": {}}
    for name, val in values.items():
        s = settings[name]
        out[s.group][s.field] = val
    return out


def _planar_make(walker, values: dict):
    from .dp.costs import CostWeights
    from .problems import module_of
    problems = module_of(walker.name)
    g = _split(values, PLANAR_SETTINGS)
    return problems.PlanarProblem(params=walker.model_module().PlanarParams(**g["params"]),
                                  grid=problems.PlanarGridSpec(**g["grid"]), weights=CostWeights(**g["weights"]))


def _planar_group(walker, values: dict):
    g = _split(values, PLANAR_SETTINGS)
    return (walker.name, tuple(sorted(g["params"].items())), tuple(sorted(g["grid"].items())))


def _planar_defaults(walker) -> dict:
    from .dp.costs import CostWeights
    from .problems import module_of
    objs = {"weights": CostWeights(), "params": walker.model_module().PlanarParams(),
            "grid": module_of(walker.name).PlanarGridSpec()}
    return {s.name: getattr(objs[s.group], s.field) for s in PLANAR_SETTINGS.values()}


def _design(problem, table, terms, v, options):
    """One v of :func:`walker_dp_controller.design.design_library`, from the cell's table and cost terms,
    except that a policy falling walking from standing is kept and flagged (its equilibrium is nan)."""
    from .design import solve_all
    from .policy import PolicyTable
    ((values, pi, iterations, _),) = solve_all(table, problem, terms, [v], options)
    ((values, acts, info),) = problem.refine(table, [v], [(values, pi)], options)
    pol = PolicyTable(
        model=problem.model, v=float(v), state_names=problem.state_names,
        state_axes=table.state_grid.axes, action_names=problem.action_names,
        actions={n: acts[:, i] for i, n in enumerate(problem.action_names)}, value=values,
        metadata=dict(problem.metadata(options), **problem.policy_metadata(table, pi),
                      solver={"method": options.method, "iterations": iterations, **info}))
    try:
        pol.metadata["equilibrium"] = problem.equilibria([pol], table, [(values, pi)])[0]
        return pol, False
    except RuntimeError:
        nan = dict.fromkeys(("top_pitch_rate", "forward_speed", "step_angle", "ankle_torque", "step_time"),
                            float("nan"))
        pol.metadata["equilibrium"] = {**nan, "stable": False}
        return pol, True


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


def _metric_equilibria(ctx: CellContext):
    """Steady state of each policy reached from standing, and the cell's speed range."""
    per_v = {}
    speeds = []
    for v, pol in ctx.policies.items():
        e = pol.equilibrium
        if ctx.fell_from_standing[v]:
            per_v[v] = {**dict.fromkeys(PLANAR_METRICS[0].velocity_columns), "fell_from_standing": 1}
            continue
        speeds.append(e["forward_speed"])
        per_v[v] = {"fell_from_standing": 0, "top_pitch_rate": e["top_pitch_rate"],
                    "forward_speed": e["forward_speed"], "step_angle": e["step_angle"],
                    "ankle_torque": e["ankle_torque"], "step_time": e["step_time"],
                    "stable": int(e["stable"]),
                    "energy_per_metre": energy_per_metre(e["step_angle"], e["ankle_torque"],
                                                         ctx.params.leg_length)}
    cell = {"speed_min": min(speeds) if speeds else None, "speed_max": max(speeds) if speeds else None,
            "speed_range": (max(speeds) - min(speeds)) if speeds else None,
            "policies_falling": sum(int(f) for f in ctx.fell_from_standing.values())}
    return cell, per_v


def _schedule_run(ctx: CellContext):
    if "run" not in ctx.cache:
        from .closed_loop import run_schedule
        from .policy import PolicyLibrary
        lib = PolicyLibrary(list(ctx.policies.values()))
        ctx.cache["run"] = run_schedule(lib, ctx.schedule, ctx.hold, params=ctx.params)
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
    total = sum(n for n in done if n is not None)
    penalised = sum(r["steps_in_segment"] + 1 if n is None else n for r, n in zip(rows, done))
    cell = {"settle_steps_total": None if unsettled else total, "settle_steps_penalised": penalised,
            "unsettled_segments": unsettled,
            "schedule_fell": int(run.fell)}
    return cell, per_v


def _metric_energy(ctx: CellContext):
    """Ankle work per metre over the whole closed-loop schedule (see energy_per_metre)."""
    run = _schedule_run(ctx)
    n = len(run.top_time)
    if run.fell or n < 2:
        return {"schedule_energy_per_metre": None, "schedule_distance": None}, {}
    # action k acts from TOP k to TOP k+1: the completed steps are 0 .. n-2
    e = energy_per_metre(run.step_angle[:-1], run.ankle_torque[:-1], ctx.params.leg_length)
    return {"schedule_energy_per_metre": e,
            "schedule_distance": float(run.hip_x[-1] - run.hip_x[0])}, {}


def _metric_falls(ctx: CellContext):
    """Falls: policies that fall walking from standing, plus a fall in the schedule run."""
    run = _schedule_run(ctx)
    n = sum(int(f) for f in ctx.fell_from_standing.values()) + int(run.fell)
    return {"falls": n}, {}


def _metric_push(ctx: CellContext):
    """Largest hip push recovered from each policy's equilibrium (analysis.robustness.planar.max_push).

    A horizontal impulse (N s) at mid-stance of the first step, forward and
    backward; recovered = no fall and back within 0.03 rad/s of x* after 30
    steps (the protocol of ``walker_dp robustness``).  Per cell: the weakest
    policy's value.
    """
    from .analysis.robustness import planar as robustness
    rspec = robustness.RobustnessSpec()
    per_v, fwd, back = {}, [], []
    for v, pol in ctx.policies.items():
        if ctx.fell_from_standing[v]:
            per_v[v] = {"push_forward": None, "push_backward": None}
            continue
        x_star = pol.equilibrium["top_pitch_rate"]
        f, _ = robustness.max_push(pol, x_star, +1, rspec, ctx.params)
        b, _ = robustness.max_push(pol, x_star, -1, rspec, ctx.params)
        per_v[v] = {"push_forward": f, "push_backward": b}
        fwd.append(f)
        back.append(b)
    return ({"push_forward_min": min(fwd) if fwd else None, "push_backward_min": min(back) if back else None},
            per_v)


PLANAR_METRICS = [
    Metric("equilibria", ("fell_from_standing", "top_pitch_rate", "forward_speed", "step_angle",
                          "ankle_torque", "step_time", "stable", "energy_per_metre"),
           ("speed_min", "speed_max", "speed_range", "policies_falling"), _metric_equilibria),
    Metric("settle", ("settle_steps", "schedule_segments"),
           ("settle_steps_total", "settle_steps_penalised", "unsettled_segments", "schedule_fell"),
           _metric_settle),
    Metric("energy", (), ("schedule_energy_per_metre", "schedule_distance"), _metric_energy),
    Metric("falls", (), ("falls",), _metric_falls),
    Metric("push", ("push_forward", "push_backward"), ("push_forward_min", "push_backward_min"),
           _metric_push),
]


def _planar_model(walker) -> SweepModel:
    """The sweep of a walker on the planar body (its params and problem modules from the registry)."""
    return SweepModel(walker.name, PLANAR_SETTINGS, PLANAR_METRICS, partial(_planar_make, walker),
                      partial(_planar_group, walker), partial(_planar_defaults, walker), _design,
                      default_metrics=("equilibria", "settle", "energy", "falls"), unused=PLANAR_UNUSED)


#: body (walker_sim model) -> SweepModel factory of a walker on it; the bodies that can be swept
SWEEP_BODIES = {"planar": _planar_model}
#: the sweepable walkers, in registry order
SWEEP_MODELS = {w.name: SWEEP_BODIES[w.body](w) for w in walkers.WALKERS.values() if w.body in SWEEP_BODIES}


def get_model(name: str) -> SweepModel:
    if name not in SWEEP_MODELS:
        raise SweepError(f"model {name!r} cannot be swept in this build; sweepable models: "
                         f"{', '.join(SWEEP_MODELS)}")
    return SWEEP_MODELS[name]


# --- spec -------------------------------------------------------------------

SPEC_KEYS = ("model", "velocities", "schedule", "fixed", "axes", "solver", "metrics")


def _num_list(value, what, positive=True):
    if not isinstance(value, (list, tuple)) or not value:
        raise SweepError(f"{what} must be a non-empty list of numbers, got {value!r}")
    out = []
    for x in value:
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise SweepError(f"{what} must hold finite numbers, got {x!r}")
        if positive and x <= 0:
            raise SweepError(f"{what} must be positive (m/s), got {x!r}")
        out.append(float(x))
    return out


def _check_keys(raw: dict, allowed, what: str):
    extra = [k for k in raw if k not in allowed]
    if extra:
        raise SweepError(f"unknown {what} key(s) {', '.join(map(str, extra))}; allowed: {', '.join(allowed)}")


def _check_setting_name(model: SweepModel, name, where):
    if name in model.settings:
        return
    why = model.unused.get(name)
    if why:
        raise SweepError(f"{where} {name!r}: {why}")
    raise SweepError(f"unknown {where} {name!r} for model {model.name}; settings: {', '.join(model.settings)}")


def normalise_spec(raw) -> dict:
    """Validate a spec (a dict, e.g. from YAML) and return it with every default filled in."""
    from .closed_loop import FIG6_HOLD, FIG6_SCHEDULE
    if not isinstance(raw, dict):
        raise SweepError(f"a sweep spec is a mapping with keys {', '.join(SPEC_KEYS)}; got {type(raw).__name__}")
    _check_keys(raw, SPEC_KEYS, "spec")
    model = get_model(raw.get("model", next(iter(SWEEP_MODELS))))
    if "velocities" not in raw:
        raise SweepError("the spec needs `velocities:`, the desired velocities v (m/s) solved in every cell")
    vs = _num_list(raw["velocities"], "velocities")
    if len(set(vs)) != len(vs):
        raise SweepError(f"velocities must be distinct, got {vs}")
    vs = sorted(vs)
    sched = raw.get("schedule") or {}
    if not isinstance(sched, dict):
        raise SweepError("schedule must be a mapping with `velocities` (list, m/s) and `hold` (s)")
    _check_keys(sched, ("velocities", "hold"), "schedule")
    sv = _num_list(sched.get("velocities", list(FIG6_SCHEDULE)), "schedule.velocities")
    missing = [v for v in sv if v not in vs]
    if missing:
        raise SweepError(f"schedule velocities {missing} are not among the cell velocities {vs}: the schedule "
                         f"names policies by design v, so add them to `velocities` or change the schedule")
    hold = sched.get("hold", FIG6_HOLD)
    if isinstance(hold, bool) or not isinstance(hold, (int, float)) or not (0.5 <= hold <= 60):
        raise SweepError(f"schedule.hold must be a number of seconds in [0.5, 60], got {hold!r}")
    fixed_raw = raw.get("fixed") or {}
    axes_raw = raw.get("axes") or {}
    if not isinstance(fixed_raw, dict) or not isinstance(axes_raw, dict):
        raise SweepError("`fixed` maps a setting to one number and `axes` maps a setting to a list of numbers")
    fixed = {}
    for name, val in fixed_raw.items():
        _check_setting_name(model, name, "fixed setting")
        fixed[name] = model.settings[name].check(val)
    axes = {}
    for name, vals in axes_raw.items():
        _check_setting_name(model, name, "axis")
        if name in fixed:
            raise SweepError(f"setting {name!r} is both fixed and an axis; keep one")
        if not isinstance(vals, (list, tuple)) or not vals:
            raise SweepError(f"axis {name!r} must be a non-empty list of numbers, got {vals!r}")
        checked = [model.settings[name].check(v) for v in vals]
        if len(set(checked)) != len(checked):
            raise SweepError(f"axis {name!r} repeats a value: {checked}")
        axes[name] = checked
    solver_raw = raw.get("solver") or {}
    if not isinstance(solver_raw, dict):
        raise SweepError("solver must be a mapping with `discount` and `method`")
    _check_keys(solver_raw, ("discount", "method"), "solver")
    discount = solver_raw.get("discount", 0.99)
    if isinstance(discount, bool) or not isinstance(discount, (int, float)) or not (0 < discount < 1):
        raise SweepError(f"solver.discount must be in (0, 1), got {discount!r}")
    method = solver_raw.get("method", "policy_iteration")
    if method not in ("policy_iteration", "value_iteration"):
        raise SweepError(f"solver.method must be policy_iteration or value_iteration, got {method!r}")
    metrics = raw.get("metrics", list(model.default_metrics))
    if not isinstance(metrics, (list, tuple)) or not metrics or not all(isinstance(m, str) for m in metrics):
        raise SweepError(f"metrics must be a list of metric names, got {metrics!r}")
    if len(set(metrics)) != len(metrics):
        raise SweepError(f"metrics repeats a name: {metrics}")
    for m in metrics:
        model.metric(m)
    spec = {"format_version": FORMAT_VERSION, "model": model.name, "velocities": vs,
            "metrics": list(metrics),
            "schedule": {"velocities": sv, "hold": float(hold)},
            "fixed": fixed, "axes": axes, "solver": {"discount": float(discount), "method": method}}
    cells = expand_cells(spec)
    for c in cells:  # every cell must make a valid problem (e.g. grid steps that fit the bounds)
        _check_cell(model, c)
    return spec


def _check_cell(model, cell):
    try:
        problem = model.make(cell["values"])
        phi, tau = problem.grid.action_axes(problem.params)
    except (TypeError, ValueError) as e:
        raise SweepError(f"cell {cell['values']} is not a valid problem: {e}") from None
    for name, span, step in (("step_angle_step", problem.params.max_step_angle, problem.grid.step_angle_step),
                             ("torque_step", 2 * problem.params.max_ankle_torque, problem.grid.torque_step)):
        n = span / step
        if abs(n - round(n)) > 1e-6:
            raise SweepError(f"cell {cell['values']}: {name} = {step:g} does not divide its range {span:g} "
                             f"(the {'step angles (0, 1) rad' if name == 'step_angle_step' else 'torques [-limit, limit] N m'}); "
                             f"pick a step that does")
    if len(phi) < 2 or len(tau) < 2:
        raise SweepError(f"cell {cell['values']}: the grid steps leave fewer than 2 step angles or torques; "
                         f"use a smaller step_angle_step / torque_step")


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
    base = dict(model.defaults())
    base.update(spec["fixed"])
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

_TABLES: "OrderedDict" = OrderedDict()
_TABLES_LOCK = threading.Lock()
TABLE_CACHE_SIZE = 4  # transition tables kept per worker process (a shipped-grid table is ~100 MiB)


def _table_for(model: SweepModel, problem, values):
    """The (cached) transition table and cost terms of a cell's (parameters, grid) group."""
    key = model.group_of(values)
    with _TABLES_LOCK:
        if key in _TABLES:
            _TABLES.move_to_end(key)
            return _TABLES[key], False
        table = problem.build_table()
        terms = problem.cost_terms(table)
        _TABLES[key] = (table, terms)
        while len(_TABLES) > TABLE_CACHE_SIZE:
            _TABLES.popitem(last=False)
        return _TABLES[key], True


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
    (table, terms), built = _table_for(model, problem, values)
    opts = SolverOptions(discount=cell["solver"]["discount"], method=cell["solver"]["method"])
    policies, fell = {}, {}
    for v in cell["velocities"]:
        policies[v], fell[v] = model.design(problem, table, terms, v, opts)
    ctx = CellContext(cell=cell, params=problem.params, policies=policies, fell_from_standing=fell,
                      schedule=tuple(cell["schedule"]["velocities"]), hold=cell["schedule"]["hold"])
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


def format_rows(rows, columns) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    for r in rows:
        w.writerow([_fmt(r.get(c)) for c in columns])
    return buf.getvalue()


def read_results(path) -> list:
    """Rows of a results.csv as dicts of strings (empty string = missing)."""
    path = Path(path)
    if not path.is_file():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _load_done(out: Path, columns, cells) -> set:
    """Keep the complete cells already in results.csv (rewriting it without partial ones); return their ids."""
    path = out / RESULTS_NAME
    if not path.is_file():
        path.write_text(",".join(columns) + "\n")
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
            if cid in by_id and len(rs) == len(by_id[cid]["velocities"])
            and sorted(float(x[columns.index("v")]) for x in rs) == by_id[cid]["velocities"]}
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
        rows = list(csv.DictReader(f))
    rows.sort(key=lambda r: (int(r["cell_index"]), float(r["v"])))
    _rewrite(path, columns, [[r[c] for c in columns] for r in rows])


def _append(path: Path, text: str):
    with path.open("a") as f:
        f.write(text)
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
        tim_path.write_text("cell_id,cell_index,seconds,table_built,worker_pid\n")
    log(f"sweep: {len(cells)} cells x {len(spec['velocities'])} velocities; "
        f"{len(done)} already in {res_path}, {len(todo)} to run")
    t0 = time.perf_counter()
    if todo:
        own = client is None
        cluster = None
        if own:
            client, cluster = make_client(scheduler, n_workers=n_workers or min(len(todo), os.cpu_count() or 1))
        try:
            log(dashboard_line(client, embedded=cluster is not None))
            # A fresh token per run: cancelling an interrupted run's futures is asynchronous,
            # and a rerun on the same client under the same keys would be cancelled with them.
            run = uuid.uuid4().hex[:8]
            keys = [f"walker-sweep-{c['cell_id']}-{run}" for c in todo]
            futures = client.map(evaluate_cell, todo, key=keys, pure=False)
            bar = None
            if progress:
                from tqdm import tqdm
                bar = tqdm(total=len(cells), initial=len(done), desc="sweep", unit="cell")
            n_done = len(done)
            try:
                for fut in as_completed(futures):
                    try:
                        res = fut.result()
                    except Exception as e:  # noqa: BLE001 - say which cell failed
                        raise SweepError(f"a cell failed ({type(e).__name__}: {e}); the finished cells "
                                         f"are kept in {res_path}, rerun to resume") from e
                    _append(res_path, format_rows(res["rows"], columns))
                    r0 = res["rows"][0]
                    _append(tim_path, f"{r0['cell_id']},{r0['cell_index']},{res['seconds']:.4f},"
                                      f"{int(res['table_built'])},{res['pid']}\n")
                    n_done += 1
                    if bar is not None:
                        bar.update(1)
                    if on_cell is not None:
                        on_cell(res, n_done, len(cells))
            finally:
                if bar is not None:
                    bar.close()
                for f in futures:
                    f.cancel()
        finally:
            if own:
                client.close()
                if cluster is not None:
                    cluster.close()
    _finalise(out, columns)
    secs = time.perf_counter() - t0
    log(f"sweep: done in {secs:.1f} s; {len(cells) * len(spec['velocities'])} rows in {res_path}")
    return {"cells": len(cells), "computed": len(todo), "skipped": len(done), "seconds": secs,
            "out": str(out)}
