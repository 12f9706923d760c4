"""``walker_dp``: design, inspect and exercise the DP policies offline.

Subcommands (units: rad, rad/s, N m, s, m/s):

* ``solve``       solve policies for desired velocities and write them with an index
* ``equilibria``  closed-loop equilibrium of every policy (JSON with ``--json``)
* ``stepmap``     one TOP-to-TOP step of the model
* ``simulate``    the offline closed loop over a velocity schedule, with the settle table
* ``plot``        the paper's figures as PNG (planar Figs. 3-6, roll 7-8, torso 9-11)
* ``claims``      the paper's Section IV claims measured on the roll library (JSON)
* ``plot-bag``    a Fig. 6-style figure from a recorded bag
* ``sweep``       policy libraries over grids of cost weights / model parameters, on Dask
* ``sweep-report`` trade-off figures and a markdown summary of a sweep
* ``robustness``  pushes, terrain, model mismatch, TOP noise and basins of every policy

``--model`` names a walker of the registry (:mod:`walker_sim.walkers`); each
subcommand dispatches to the walker's problem module
(:mod:`walker_dp_controller.problems`: its ``problem``, ``stepmap_json``,
``equilibrium_row``, ``CLOSED_LOOP`` ...) or to the analysis module it names.
"""
from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import math
import sys
from pathlib import Path

from walker_sim import walkers
from .cli_support import EXIT_FAILED, CliError, check_model, load_library

TERRAIN_SAMPLES = 9   # default --terrain-samples (the shipped policies/planar_terrain)


def _floats(text: str) -> list:
    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}")
    if not vals or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f"expected finite numbers, got {text!r}")
    return vals


def _name_value(item: str):
    """``NAME=VALUE`` split into (NAME, VALUE text), or None when there is no ``=``."""
    name, sep, text = item.partition("=")
    return (name, text) if sep else None


def _assignments(items, allowed, what) -> dict:
    out = {}
    for item in items:
        pair = _name_value(item)
        if pair is None:
            raise CliError(f"{what} entries look like NAME=VALUE, got {item!r}; names: {', '.join(allowed)}")
        name, value = pair
        if name not in allowed:
            raise CliError(f"unknown {what} {name!r}; this model has: {', '.join(allowed)}")
        try:
            out[name] = float(value)
        except ValueError:
            raise CliError(f"{what} {name} must be a number, got {value!r}") from None
        if not math.isfinite(out[name]):
            raise CliError(f"{what} {name} must be finite, got {value!r}")
    missing = [n for n in allowed if n not in out]
    if missing:
        raise CliError(f"missing {what} value(s): {', '.join(missing)} (give NAME=VALUE)")
    return out


def _module(args):
    """The problem module of ``--model`` (the registry's per-walker hooks)."""
    from .problems import module_of
    check_model(args.model)
    return module_of(args.model)


def _params(args, mod):
    """The walker's parameters with each ``--param NAME=VALUE`` applied, or None without any.

    NAME is any field of the walker's parameters dataclass (``PlanarParams``,
    ``TorsoParams``, ``RollParams``, ...); VALUE is read as
    that field's type and must be finite.
    """
    if not getattr(args, "param", None):
        return None
    base = mod.problem(args.model).params
    fields = [f.name for f in dataclasses.fields(base)]
    changes = {}
    for item in args.param:
        pair = _name_value(item)
        if pair is None:
            raise CliError(f"--param looks like NAME=VALUE, got {item!r}; {args.model} has: {', '.join(fields)}")
        name, text = pair
        if name not in fields:
            raise CliError(f"unknown --param {name!r} for --model {args.model}; its parameters: {', '.join(fields)}")
        kind = type(getattr(base, name))
        try:
            value = kind(text) if kind in (int, float) else None
        except ValueError:
            value = None
        if value is None or not math.isfinite(value):
            raise CliError(f"--param {name} must be a finite {kind.__name__}, got {text!r}")
        changes[name] = value
    try:
        return dataclasses.replace(base, **changes)
    except (TypeError, ValueError) as e:
        raise CliError(f"--param: {e}") from None


def _analysis(args):
    name = _module(args).ANALYSIS
    if name is None:
        raise CliError(f"walker_dp {args.command} has no figures for --model {args.model} yet; "
                       f"see docs/ for its model page and its benchmark's --figure")
    return importlib.import_module(name)


def _terrain_design(args, mod):
    """The TerrainDesign of ``--terrain-amplitude A [--terrain-samples K]``, or None (flat ground)."""
    a, k = args.terrain_amplitude, args.terrain_samples
    if a is None:
        if k is not None:
            raise CliError("--terrain-samples goes with --terrain-amplitude A (m)")
        return None
    from .problems.base import TerrainDesign
    try:
        design = TerrainDesign(a, TERRAIN_SAMPLES if k is None else k)
    except ValueError as e:
        raise CliError(f"--terrain-amplitude / --terrain-samples: {e}") from None
    if not getattr(mod.problem(args.model), "supports_terrain_design", False):
        raise CliError(f"--terrain-amplitude: the terrain-aware design is implemented for --model planar only, "
                       f"not {args.model} (see docs/terrain_design.md)")
    return design


def cmd_solve(args):
    from .design import design_libraries, design_library
    from .dp.solver import SolverOptions
    mod = _module(args)
    velocities = args.velocities or list(mod.VELOCITIES)
    if any(v <= 0 for v in velocities):
        raise CliError("velocities must be positive (m/s)")
    kw = {}
    if hasattr(mod, "grid_from_args"):
        try:
            kw["grid"] = mod.grid_from_args(args)
        except ValueError as e:
            raise CliError(str(e)) from None
    params = _params(args, mod)
    if params is not None:
        kw["params"] = params
    terrain = _terrain_design(args, mod)
    if terrain is not None:
        kw["terrain"] = terrain
    opts = SolverOptions(discount=args.discount, method=args.method)
    problem = mod.problem(args.model, **kw)
    if args.refine:
        try:
            problem = problem.refined(_refinements(args.refine, problem))
        except ValueError as e:
            raise CliError(str(e)) from None
    if args.vertical_out:
        if args.model != "torso":
            raise CliError("--vertical-out goes with --model torso (torso-vertical solves on its table)")
        kw["grid"] = problem.grid          # the vertical set solves on the (refined) torso table
        done, _ = design_libraries([problem, mod.problem("torso-vertical", **kw)], velocities,
                                   [args.out, args.vertical_out], opts, progress=not args.quiet)
    else:
        done = [design_library(problem, velocities, args.out, opts, progress=not args.quiet)]
    for (pols, timings), out in zip(done, (args.out, args.vertical_out)):
        print(f"transition table: {timings['table_seconds']:.2f} s; "
              f"solves: {sum(timings['solve_seconds']):.2f} s for {len(pols)} {pols[0].model} policies; "
              f"wrote {out}")
    return 0


def _refinements(items, problem) -> list:
    """``--refine AXIS=K`` entries as (axis, K) pairs (CliError naming the valid axes on bad input)."""
    valid = ", ".join(problem.refinable_axes())
    out = []
    for item in items:
        name, text = _name_value(item) or (item, "")
        try:
            k = int(text)
        except ValueError:
            k = None
        if k is None or k < 1:
            raise CliError(f"--refine looks like AXIS=K with an integer K >= 1, got {item!r}; "
                           f"axes of --model {problem.model}: {valid}")
        out.append((name, k))
    return out


def cmd_solve_stand(args):
    from .standing import (STOP_DIR, StandingLaw, design_standing_law, design_stopping_table, save_standing_law,
                           save_stopping_table, spec_class)
    import time
    body = walkers.body_of(args.model)
    try:
        spec = spec_class(body)()
    except ValueError as e:
        raise CliError(f"{e}; stopping and standing are designed for those bodies only") from None
    t0 = time.perf_counter()
    table = design_standing_law(spec)
    save_standing_law(table, args.out)
    shape = " x ".join(str(a.size) for a in table.state_axes)
    print(f"standing law ({spec.model}, {shape} grid): {time.perf_counter() - t0:.2f} s "
          f"({table.metadata['solver']['iterations']} policy iterations); wrote {args.out}")
    t0 = time.perf_counter()
    stop = design_stopping_table(StandingLaw(table))
    save_stopping_table(stop, Path(args.out))
    print(f"stopping table ({' x '.join(str(a.size) for a in stop.state_axes)} TOP states, "
          f"{stop.metadata['stopping']['reachable_nodes']} reach the basin): {time.perf_counter() - t0:.2f} s; "
          f"wrote {Path(args.out) / STOP_DIR}")
    return 0


def cmd_equilibria(args):
    mod = _module(args)
    policies = sorted(load_library(args.model, args.policies).policies, key=lambda p: p.v)
    params = _params(args, mod)
    if params is not None:      # each policy's closed-loop equilibrium on the walker with those parameters
        problem = mod.problem(args.model, params=params)
        policies = [dataclasses.replace(p, metadata=dict(p.metadata, equilibrium=problem.equilibrium(p)))
                    for p in policies]
    rows = [mod.equilibrium_row(p) for p in policies]
    print(json.dumps(rows, indent=2) if args.json else mod.format_equilibria(rows, args.model))
    return 0


def cmd_stepmap(args):
    mod = _module(args)
    st = _assignments(args.state, mod.STATE_NAMES, "state")
    ac = _assignments(args.action, mod.ACTION_NAMES, "action")
    params = _params(args, mod)
    if hasattr(mod, "check_stepmap_input"):
        try:
            mod.check_stepmap_input(st, ac, params)
        except ValueError as e:
            raise CliError(f"{e}; give values inside the model's ranges") from None
    out = mod.stepmap_json(st, ac, params)
    print(json.dumps(out) if args.json else out)
    return 0


def _schedule_run(args):
    from .closed_loop import loop_of, run_schedule, settle_table
    try:
        loop = loop_of(check_model(args.model).name)
    except ValueError as e:
        raise CliError(f"{e}; `walker_dp claims --model {args.model}` runs its roll-recovery closed loop") from None
    lib = load_library(args.model, args.policies)
    try:
        run = run_schedule(lib, args.schedule, args.hold, initial_pitch_rate=args.initial_pitch_rate, loop=loop)
    except KeyError as e:
        raise CliError(f"{e.args[0]}; the schedule names policies by their design v") from None
    return loop, run, settle_table(run)


def cmd_simulate(args):
    from .closed_loop import format_settle_table, run_json
    loop, run, rows = _schedule_run(args)
    if args.json:
        print(json.dumps(run_json(run, rows, loop)))
    else:
        print(format_settle_table(rows))
        if run.fell:
            print(f"the walker fell: {run.fall_reason}")
    return 1 if run.fell else 0


def cmd_plot(args):
    return _analysis(args).plot(args)


def cmd_claims(args):
    mod = _analysis(args)
    if not hasattr(mod, "claims_command"):
        raise CliError(f"claims covers the roll walker; --model {args.model} is not supported "
                       f"(`walker_dp plot --model {args.model}` prints its claims)")
    return mod.claims_command(args)


def cmd_compare(args):
    from .analysis.compare import compare, format_comparison
    check_model(args.model)
    print(format_comparison(compare(load_library(args.model, args.policies))))
    return 0


def cmd_robustness(args):
    from .analysis.robustness import run_command
    return run_command(args)


def cmd_terrain_design(args):
    """Flat vs terrain-aware planar policies: laws, equilibria, margins, settling, steps on rough ground."""
    import time
    from .analysis import terrain_design as td
    from .cli_support import write_report
    from .closed_loop import run_schedule, settle_table
    from .paths import default_policy_dir
    t0 = time.perf_counter()
    first = args.policies or str(default_policy_dir("planar"))
    second = args.compare_policies or str(default_policy_dir("planar").parent / "planar_terrain")
    libs = [load_library("planar", d) for d in (first, second)]
    names = [Path(d).resolve().name for d in (first, second)]
    if names[0] == names[1]:
        raise CliError("--policies and --compare-policies name the same set; give two different folders")
    design = libs[1].policies[0].metadata.get("terrain_design")
    if design is None:
        raise CliError(f"{second} has no terrain_design in its metadata: give a set solved with "
                       f"`walker_dp solve --terrain-amplitude A` as --compare-policies")
    if not (args.speed > 0 and math.isfinite(args.speed)):
        raise CliError("--speed must be a positive speed command (m/s)")
    if args.seeds < 1 or args.steps < 1:
        raise CliError("--seeds and --steps must be integers >= 1")
    try:
        rows = td.strategy_rows(*libs)
    except ValueError as e:
        raise CliError(str(e)) from None
    settle = [settle_table(run_schedule(lib)) for lib in libs]
    walks = td.walk_table(dict(zip(names, libs)), args.speed, seeds=range(args.seeds), steps=args.steps)
    out = Path(args.out)
    fig = td.plot(libs[0], libs[1], rows, out.parent / "figures" / "terrain_design.png", names)
    shown = [args.policies or "policies/planar", args.compare_policies or "policies/planar_terrain"]
    command = (f"walker_dp terrain-design --policies {shown[0]} --compare-policies {shown[1]} "
               f"--speed {args.speed:g} --seeds {args.seeds} --steps {args.steps}")
    text = td.format_report(libs[0], libs[1], names, rows, settle, walks, args.speed, design,
                            f"figures/{fig.name}", command, time.perf_counter() - t0)
    return write_report(out, text, [fig])


def cmd_sweep(args):
    from .sweep import SweepError, load_spec, run_sweep
    try:
        spec = load_spec(args.spec)
        if spec["model"] != args.model:
            raise SweepError(f"--model {args.model} but the spec says model: {spec['model']}; make them agree")
        if args.workers is not None and args.workers < 1:
            raise SweepError("--workers must be at least 1")
        if args.scheduler and args.workers is not None:
            raise SweepError("--workers sizes the embedded cluster; with --scheduler, start workers "
                             "with `dask worker ADDRESS` instead")
        res = run_sweep(spec, args.out, scheduler=args.scheduler, n_workers=args.workers,
                        progress=not args.quiet)
    except SweepError as e:
        raise CliError(str(e)) from None
    except KeyboardInterrupt:
        print(f"walker_dp: interrupted; finished cells are kept in {args.out}, rerun the same "
              f"command to resume", file=sys.stderr)
        return 130
    print(json.dumps(res))
    return 0


def cmd_sweep_report(args):
    from .sweep import SweepError
    from .sweep_report import write_report
    try:
        res = write_report(args.dir, args.out)
    except SweepError as e:
        raise CliError(str(e)) from None
    print(res["text"])
    for f in res["figures"]:
        print(f"wrote {f}")
    print(f"wrote {res['markdown']}")
    return 0


def cmd_plot_bag(args):
    try:
        from walker_sim.bagplot import plot_bag
    except ImportError as e:  # pragma: no cover - packaging error
        raise CliError(f"bag plotting is unavailable: {e}", EXIT_FAILED) from None
    if not Path(args.bag).exists():
        raise CliError(f"no such bag: {args.bag}")
    summary = plot_bag(args.bag, args.out, namespace=args.namespace)
    print(json.dumps(summary, indent=2, default=str))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="walker_dp", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)

    def command(name, func, summary, *parts):
        """A subcommand running ``func``, with the shared options ``parts`` (model_arg, ...) first."""
        sp = sub.add_parser(name, help=summary)
        for part in parts:
            part(sp)
        sp.set_defaults(func=func)
        return sp

    def model_arg(sp):
        sp.add_argument("--model", default="planar",
                        help="walker model: " + "; ".join(f"{w.name} ({w.summary})" for w in walkers.WALKERS.values()))

    def grid_args(sp):
        sp.add_argument("--states", type=int, default=301,
                        help="pitch-rate grid points over [0, 3] rad/s (default 301)")
        sp.add_argument("--step-angle-step", type=float, default=0.01,
                        help="step-angle resolution in rad over (0, 1) (default 0.01)")
        sp.add_argument("--torque-step", type=float, default=0.05,
                        help="ankle-torque resolution in N m over [-1, 1] (default 0.05)")

    def param_arg(sp):
        sp.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                        help="set a field of the walker's parameters (repeatable), e.g. --param leg_mass=0.05 "
                             "or --param mass=1.2; the names are the model's parameters dataclass fields")

    def policies_arg(sp):
        sp.add_argument("--policies", help="policy directory (default: the shipped policies/<model>)")

    def schedule_args(sp):
        from .closed_loop import FIG6_HOLD, FIG6_SCHEDULE
        sp.add_argument("--schedule", type=_floats, default=list(FIG6_SCHEDULE),
                        help="design velocities v (m/s) of the policies to switch through, "
                             "comma-separated (default: the paper's Fig. 6: 2.5,1,5,0.75,10,2.5)")
        sp.add_argument("--hold", type=float, default=FIG6_HOLD, help="seconds per schedule entry (default 5)")
        sp.add_argument("--initial-pitch-rate", type=float, default=0.0,
                        help="TOP pitch rate at t = 0 in rad/s, [0, 3] (default 0: standing)")

    s = command("solve", cmd_solve, "solve policies and write them with index.json", model_arg, grid_args,
                param_arg)
    s.add_argument("--velocities", type=_floats, help="desired velocities v in m/s (default: the paper's 15)")
    s.add_argument("--discount", type=float, default=0.99, help="discount per step (default 0.99)")
    s.add_argument("--method", choices=("policy_iteration", "value_iteration"), default="policy_iteration")
    s.add_argument("--terrain-amplitude", type=float, metavar="A",
                   help="design for random ground: each step's foothold height change uniform in [-A, A] m "
                        "(planar only; the Bellman update takes the expectation; default: flat ground)")
    s.add_argument("--terrain-samples", type=int, metavar="K",
                   help=f"height-change samples per (state, action) (midpoint rule; default {TERRAIN_SAMPLES})")
    s.add_argument("--out", required=True, help="output directory")
    s.add_argument("--vertical-out", metavar="DIR",
                   help="with --model torso: also solve torso-vertical into DIR from the same transition "
                        "table (how the shipped torso and torso_vertical sets are made)")
    s.add_argument("--refine", action="append", default=[], metavar="AXIS=K",
                   help="solve with one state or action axis K times finer (repeatable), AXIS a name of the "
                        "model's step-map contract, e.g. --refine step_angle=2 --refine pitch_rate=2 "
                        "(a count of n points becomes (n-1)K+1, a step becomes step/K)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")

    ss = command("solve-stand", cmd_solve_stand, "solve the 1 ms standing law (planar or torso walker) "
                 "and its stopping table, and write them")
    from .problems import standing_bodies
    ss.add_argument("--model", choices=standing_bodies(), default="planar",
                    help="the walker that stands (default planar; torso: the 4-D law with the torso servo)")
    ss.add_argument("--out", required=True, help="output directory (shipped: policies/planar_stand, "
                                                 "policies/torso_stand)")

    e = command("equilibria", cmd_equilibria, "closed-loop equilibria of the policies (with --param: "
                "recomputed on the walker with those parameters)", model_arg, policies_arg, param_arg)
    e.add_argument("--json", action="store_true", help="print a JSON list")

    m = command("stepmap", cmd_stepmap, "one TOP-to-TOP step of the model", model_arg, param_arg)
    m.add_argument("--state", nargs="+", default=[], metavar="NAME=VALUE",
                   help="pitch_rate=X (rad/s); --model roll adds roll=R (rad, |R| <= 0.25, + hip right "
                        "of the foot) roll_rate=RR (rad/s, |RR| <= 0.5)")
    m.add_argument("--action", nargs="+", default=[], metavar="NAME=VALUE",
                   help="step_angle=P (rad, (0,1)) ankle_torque=T (N m, [-1,1]); --model roll adds "
                        "step_roll=PR (rad, |PR| <= 0.5, + swing foot right of the hip)")
    m.add_argument("--json", action="store_true")

    si = command("simulate", cmd_simulate, "offline closed loop over a velocity schedule",
                 model_arg, policies_arg, schedule_args)
    si.add_argument("--json", action="store_true")

    pl = command("plot", cmd_plot, "write the paper's figures as PNG", model_arg, policies_arg, schedule_args)
    pl.add_argument("--out", required=True, help="output directory for the PNG files")

    cl = command("claims", cmd_claims, "the paper's Section IV claims on the roll library (JSON): plane fit, "
                                       "gains, alpha, recovery set",
                 model_arg, policies_arg)
    cl.add_argument("--no-recovery", action="store_true", help="skip the closed-loop recovery set")

    command("compare", cmd_compare, "DP tables vs gain-scheduled linear laws vs LQR, same scenarios",
            model_arg, policies_arg)

    rb = command("robustness", cmd_robustness, "basin, pushes, terrain, model mismatch and TOP noise of each "
                                               "policy and controller type (DP vs gain-scheduled vs LQR); writes "
                                               "docs/robustness.md (torso, roll: docs/robustness_<model>.md)",
                 model_arg, policies_arg)
    rb.add_argument("--out", default=None,
                    help="markdown report; figures go to figures/ beside it (default docs/robustness.md "
                         "for planar, docs/robustness_torso.md, docs/robustness_torso_vertical.md, "
                         "docs/robustness_roll.md)")
    rb.add_argument("--controllers", default=None,
                    help="comma-separated controller types of dp,gain_scheduled,lqr (default: all three for "
                         "planar, dp for the other walkers)")
    rb.add_argument("--compare-policies", metavar="DIR",
                    help="a second policy set (e.g. policies/planar_terrain): every controller runs on both, "
                         "side by side (labels <controller>@<folder>); report and figures "
                         "robustness_<folder> (default docs/robustness_<folder>.md)")
    rb.add_argument("--quick", action="store_true", help="coarse scans, 3 seeds, no simulator check (seconds)")
    rb.add_argument("--no-sim-check", action="store_true", help="skip re-running thresholds on the 1 ms simulator")
    rb.add_argument("--quiet", action="store_true", help="no progress lines")

    td = command("terrain-design", cmd_terrain_design, "flat vs terrain-aware planar policies: laws, "
                                                       "equilibria, energy margins, settling, steps on rough "
                                                       "ground (docs/terrain_design.md)")
    td.add_argument("--policies", help="the flat-ground set (default: policies/planar)")
    td.add_argument("--compare-policies", metavar="DIR",
                    help="the terrain-aware set (default: policies/planar_terrain)")
    td.add_argument("--speed", type=float, default=0.855, help="commanded speed on rough ground (m/s; default "
                                                                "0.855, the flat v = 1.5 equilibrium)")
    td.add_argument("--seeds", type=int, default=10, help="terrain seeds 0..N-1 (default 10)")
    td.add_argument("--steps", type=int, default=100, help="steps per walk (default 100)")
    td.add_argument("--out", default="docs/terrain_design.md", help="markdown report; the figure goes to "
                                                                    "figures/ beside it")

    pb = command("plot-bag", cmd_plot_bag, "Fig. 6-style figure from a recorded bag")
    pb.add_argument("bag", help="bag directory (or .mcap file)")
    pb.add_argument("--out", required=True, help="output PNG path")
    pb.add_argument("--namespace", default="", help="namespace of the walker topics in the bag")

    sw = command("sweep", cmd_sweep, "solve and measure policy libraries over a grid of cost weights, "
                                     "model parameters and grid resolutions, on Dask", model_arg)
    sw.add_argument("--spec", required=True, help="sweep spec YAML (axes, velocities, schedule; "
                                                  "see sweeps/paper_weights.yaml)")
    sw.add_argument("--out", required=True, help="output directory: results.csv (one row per cell and "
                                                 "velocity), timings.csv, spec.json; rerun to resume")
    sw.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://host:8786 "
                                        "(default: an embedded LocalCluster on this machine)")
    sw.add_argument("--workers", type=int, help="worker processes of the embedded cluster (default: cores)")
    sw.add_argument("--quiet", action="store_true", help="no progress bar")

    sr = command("sweep-report", cmd_sweep_report, "trade-off figures and a markdown summary of a sweep")
    sr.add_argument("dir", help="sweep output directory (the --out of `walker_dp sweep`)")
    sr.add_argument("--out", help="where to write sweep_*.png and report.md (default: DIR)")
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CliError as e:
        print(f"walker_dp: error: {e}", file=sys.stderr)
        return e.code


if __name__ == "__main__":
    sys.exit(main())
