"""``walker_dp``: design, inspect and exercise the DP policies offline.

Subcommands (units: rad, rad/s, N m, s, m/s):

* ``solve``       solve policies for desired velocities and write them with an index
* ``equilibria``  closed-loop equilibrium of every policy (JSON with ``--json``)
* ``stepmap``     one TOP-to-TOP step of the model
* ``simulate``    the offline closed loop over a velocity schedule, with the settle table
* ``plot``        the paper's figures (Figs. 3-6) as PNG
* ``plot-bag``    a Fig. 6-style figure from a recorded bag
* ``sweep``       policy libraries over grids of cost weights / model parameters, on Dask
* ``sweep-report`` trade-off figures and a markdown summary of a sweep
* ``robustness``  pushes, terrain, model mismatch, TOP noise and basins of every policy
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from .cli_support import EXIT_BAD_INPUT, EXIT_FAILED, CliError, load_library, write_report  # noqa: F401


def _floats(text: str) -> list:
    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}")
    if not vals or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f"expected finite numbers, got {text!r}")
    return vals


def _assignments(items, allowed, what) -> dict:
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise CliError(f"{what} entries look like NAME=VALUE, got {item!r}; names: {', '.join(allowed)}")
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


from . import torso_cli  # noqa: E402  (pure: imports its heavy parts lazily)

from . import roll_cli  # noqa: E402  (pure: imports its heavy parts lazily)

MODELS = roll_cli.add_roll_models(torso_cli.add_torso_models(("planar",)))


def _check_model(args):
    if args.model not in MODELS:
        raise CliError(f"model {args.model!r} is not available in this build; use --model "
                       f"{' or '.join(MODELS)}")


def _problem(args):
    from .problems import PlanarGridSpec, get_problem
    _check_model(args)
    if args.states < 2 or not (0 < args.step_angle_step < 0.5) or not (0 < args.torque_step <= 1):
        raise CliError("grid options out of range: --states >= 2, 0 < --step-angle-step < 0.5 rad, "
                       "0 < --torque-step <= 1 N m")
    grid = PlanarGridSpec(n_states=args.states, step_angle_step=args.step_angle_step,
                          torque_step=args.torque_step)
    return get_problem(args.model, grid=grid)


def _library(args):
    _check_model(args)
    return load_library(args.model, args.policies)


def cmd_solve(args):
    from .design import design_library
    from .dp.solver import SolverOptions
    from .problems import PAPER_VELOCITIES
    velocities = args.velocities or list(PAPER_VELOCITIES)
    if any(v <= 0 for v in velocities):
        raise CliError("velocities must be positive (m/s)")
    _check_model(args)
    if roll_cli.is_roll_model(args.model):
        pols, timings = roll_cli.solve(args.out, args.velocities, discount=args.discount,
                                       method=args.method, progress=not args.quiet)
        print(f"transition table: {timings['table_seconds']:.1f} s; solves: {sum(timings['solve_seconds']):.1f} s "
              f"for {len(pols)} roll policies; wrote {args.out}")
        return 0
    if torso_cli.is_torso_model(args.model):
        pols, timings = torso_cli.solve(args.model, args.out, args.velocities, discount=args.discount,
                                        method=args.method, progress=not args.quiet)
        print(f"solved {len(pols)} {args.model} policies; wrote {args.out}")
        return 0
    problem = _problem(args)
    opts = SolverOptions(discount=args.discount, method=args.method)
    pols, timings = design_library(problem, velocities, args.out, opts, progress=not args.quiet)
    print(f"transition table: {timings['table_seconds']:.2f} s; "
          f"solves: {sum(timings['solve_seconds']):.2f} s for {len(pols)} policies; wrote {args.out}")
    return 0


def cmd_solve_stand(args):
    from .standing import StandingSpec, design_standing_law, save_standing_law
    import time
    t0 = time.perf_counter()
    table = design_standing_law(StandingSpec())
    save_standing_law(table, args.out)
    print(f"standing law: {time.perf_counter() - t0:.2f} s "
          f"({table.metadata['solver']['iterations']} policy iterations); wrote {args.out}")
    return 0


def _equilibrium_rows(lib):
    rows = []
    for p in sorted(lib.policies, key=lambda p: p.v):
        e = p.equilibrium
        rows.append({"v": p.v, "top_pitch_rate": e["top_pitch_rate"], "step_angle": e["step_angle"],
                     "ankle_torque": e["ankle_torque"], "step_time": e["step_time"],
                     "forward_speed": e["forward_speed"]})
    return rows


def cmd_equilibria(args):
    if roll_cli.is_roll_model(args.model):
        rows = roll_cli.equilibria_rows(_library(args))
        print(json.dumps(rows, indent=2) if args.json else roll_cli.format_equilibria(rows))
        return 0
    if torso_cli.is_torso_model(args.model):
        rows = torso_cli.equilibria_rows(_library(args))
        print(json.dumps(rows, indent=2) if args.json else torso_cli.format_equilibria(rows, args.model))
        return 0
    rows = _equilibrium_rows(_library(args))
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    from .problems import PAPER_PLANAR_EQUILIBRIA, PAPER_VELOCITIES
    paper = dict(zip(PAPER_VELOCITIES, PAPER_PLANAR_EQUILIBRIA)) if args.model == "planar" else {}
    print(f"{'v':>6} {'TOP rate':>9} {'paper':>6} {'step':>6} {'torque':>7} {'T':>6} {'speed':>6}")
    for r in rows:
        pp = paper.get(r["v"])
        print(f"{r['v']:6.2f} {r['top_pitch_rate']:9.3f} {pp if pp is not None else float('nan'):6.2f} "
              f"{r['step_angle']:6.3f} {r['ankle_torque']:7.3f} {r['step_time']:6.3f} {r['forward_speed']:6.3f}")
    return 0


def cmd_stepmap(args):
    from walker_sim.models import planar
    _check_model(args)
    if roll_cli.is_roll_model(args.model):
        st = _assignments(args.state, roll_cli.STATE_NAMES, "state")
        ac = _assignments(args.action, roll_cli.ACTION_NAMES, "action")
        try:
            roll_cli.check_stepmap_input(st, ac)
        except ValueError as e:
            raise CliError(f"{e}; give values inside the model's ranges") from None
        out = roll_cli.stepmap_json(st, ac)
        print(json.dumps(out) if args.json else out)
        return 0
    if torso_cli.is_torso_model(args.model):
        st = _assignments(args.state, torso_cli.STATE_NAMES, "state")
        ac = _assignments(args.action, torso_cli.ACTION_NAMES, "action")
        out = torso_cli.stepmap_json(st, ac)
        print(json.dumps(out) if args.json else out)
        return 0
    st = _assignments(args.state, ("pitch_rate",), "state")
    ac = _assignments(args.action, ("step_angle", "ankle_torque"), "action")
    r = planar.step_map(st["pitch_rate"], ac["step_angle"], ac["ankle_torque"])
    fell = bool(r.fell)
    out = {"next_state": {"pitch_rate": None if fell else float(r.next_pitch_rate)},
           "step_time": None if fell else float(r.step_time),
           "fell": fell, "reason": planar.REASONS[int(r.reason)]}
    if args.json:
        print(json.dumps(out))
    else:
        print(out)
    return 0


def _schedule_run(args):
    from .closed_loop import run_schedule, settle_table
    if roll_cli.is_roll_model(args.model):
        raise CliError("the velocity-schedule closed loop is not available for --model roll; "
                       "`python -m walker_dp_controller.roll_cli check` runs its roll-recovery closed loop")
    lib = _library(args)
    try:
        for v in args.schedule:
            lib.by_v(v)
    except KeyError as e:
        raise CliError(f"{e.args[0]}; the schedule names policies by their design v") from None
    if torso_cli.is_torso_model(args.model):
        run, rows = torso_cli.simulate(lib, args.schedule, args.hold, args.initial_pitch_rate)
        return lib, run, rows
    run = run_schedule(lib, args.schedule, args.hold, initial_pitch_rate=args.initial_pitch_rate)
    return lib, run, settle_table(run)


def cmd_simulate(args):
    from .closed_loop import format_settle_table
    _lib, run, rows = _schedule_run(args)
    if args.json and torso_cli.is_torso_model(args.model):
        print(json.dumps(torso_cli.run_json(run, rows)))
    elif args.json:
        print(json.dumps({"fell": run.fell, "fall_reason": run.fall_reason, "segments": rows,
                          "tops": {"time": run.top_time.tolist(),
                                   "pitch_rate": run.top_pitch_rate.tolist(),
                                   "desired_pitch_rate": run.desired_pitch_rate.tolist(),
                                   "step_angle": run.step_angle.tolist(),
                                   "ankle_torque": run.ankle_torque.tolist()}}))
    else:
        print(format_settle_table(rows))
        if run.fell:
            print(f"the walker fell: {run.fall_reason}")
    return 1 if run.fell else 0


def cmd_plot(args):
    from . import figures
    from .closed_loop import format_settle_table
    _check_model(args)
    if roll_cli.is_roll_model(args.model):
        from .policy import PolicyFileError
        try:
            res = roll_cli.plot(args.out, args.policies)
        except PolicyFileError as e:
            raise CliError(f"cannot load policies: {e}", EXIT_FAILED) from None
        print(json.dumps(res["claims"], indent=2, default=float))
        for f in res["files"]:
            print(f"wrote {f}")
        return 0
    if torso_cli.is_torso_model(args.model):
        # Figs. 9-11 have their own schedules (the paper's); --policies is the root of both sets
        res = torso_cli.plot(args.out, *((Path(args.policies) / "torso", Path(args.policies) / "torso_vertical")
                                         if args.policies else ()))
        print(res["fig9_settle"])
        print(res["fig11_settle"])
        print(json.dumps(res["claims"], indent=2))
        for f in res["files"]:
            print(f"wrote {f}")
        return 0
    lib, run, rows = _schedule_run(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    written = figures.planar_figures(lib, run, out)
    from .standing import load_standing_law, run_walk_stop_stand
    try:
        law = load_standing_law()
    except Exception as e:  # noqa: BLE001 - the figure is optional, say why it is missing
        print(f"no standing law ({e}); skipping the stop/stand figure", file=sys.stderr)
    else:
        ss = run_walk_stop_stand(lib.policies[-1], law, resume_policy=lib.by_v(2.5) if any(
            p.v == 2.5 for p in lib.policies) else lib.policies[0], slow_policy=lib.policies[0],
            walk_for=5.0, stand_for=60.0, walk_again=8.0, record_every=5)
        written.append(figures.fig_stop_stand(ss, out / "fig_stop_stand.png"))
    table = format_settle_table(rows)
    (out / "fig6_settle_table.md").write_text(table + "\n")
    print(table)
    for w in written:
        print(f"wrote {w}")
    return 0


def cmd_compare(args):
    from .compare import compare, format_comparison
    if roll_cli.is_roll_model(args.model):
        raise CliError("compare covers the planar walker; --model roll is not supported")
    lib = _library(args)
    print(format_comparison(compare(lib)))
    return 0


ROBUSTNESS_OUT = {"planar": "docs/robustness.md", "torso": "docs/robustness_torso.md",
                  "torso-vertical": "docs/robustness_torso_vertical.md", "roll": "docs/robustness_roll.md"}


def cmd_robustness(args):
    _check_model(args)
    if args.out is None:
        args.out = ROBUSTNESS_OUT[args.model]
    if args.model == "planar":
        from .robustness import cmd_robustness as run
        return run(args)
    if args.controllers is not None and args.controllers != "dp":
        raise CliError(f"--controllers: the {args.model} walker has DP tables only (the linear laws "
                       f"are for the planar walker); leave it out or give dp")
    return _robustness_report(args)


def _robustness_report(args) -> int:
    """``walker_dp robustness --model torso|torso-vertical|roll``: the DP tables' report."""
    import time
    from dataclasses import replace
    if args.model == "roll":
        from . import robustness_roll as rb
        spec_cls = rb.RollRobustnessSpec
    else:
        from . import robustness_torso as rb
        spec_cls = rb.TorsoRobustnessSpec
    lib = _library(args)
    spec = spec_cls.quick() if args.quick else spec_cls()
    if args.no_sim_check:
        spec = replace(spec, sim_check_v=())
    out = Path(args.out)
    t0 = time.perf_counter()

    def progress(kind, v):
        if not args.quiet:
            at = "" if v is None else f" v={v:g}"     # the torso loop batches every policy at once
            print(f"  {kind}{at} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)

    results = rb.evaluate_library(lib, spec, progress=progress)
    # the held-vertical set is the torso report's other library: its own figure names
    vertical = args.model == "torso-vertical"
    fig_kw = {"prefix": "robustness_torso_vertical"} if vertical else {}
    written = rb.write_figures(results, spec, out.parent / "figures", **fig_kw)
    command = f"walker_dp robustness --model {args.model}" + (" --quick" if args.quick else "")
    text = rb.format_report(results, spec, time.perf_counter() - t0, command,
                            **({"figure_prefix": fig_kw["prefix"]} if vertical else {}))
    return write_report(out, text, written)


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

    def model_arg(sp):
        sp.add_argument("--model", default="planar",
                        help="walker model: planar, torso, torso-vertical (torso held vertical) or roll (3D, with roll)")

    def grid_args(sp):
        sp.add_argument("--states", type=int, default=301,
                        help="pitch-rate grid points over [0, 3] rad/s (default 301)")
        sp.add_argument("--step-angle-step", type=float, default=0.01,
                        help="step-angle resolution in rad over (0, 1) (default 0.01)")
        sp.add_argument("--torque-step", type=float, default=0.05,
                        help="ankle-torque resolution in N m over [-1, 1] (default 0.05)")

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

    s = sub.add_parser("solve", help="solve policies and write them with index.json")
    model_arg(s)
    grid_args(s)
    s.add_argument("--velocities", type=_floats, help="desired velocities v in m/s (default: the paper's 15)")
    s.add_argument("--discount", type=float, default=0.99, help="discount per step (default 0.99)")
    s.add_argument("--method", choices=("policy_iteration", "value_iteration"), default="policy_iteration")
    s.add_argument("--out", required=True, help="output directory")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_solve)

    ss = sub.add_parser("solve-stand", help="solve the 1 ms standing law (planar walker) and write it")
    ss.add_argument("--out", required=True, help="output directory (shipped: policies/planar_stand)")
    ss.set_defaults(func=cmd_solve_stand)

    e = sub.add_parser("equilibria", help="closed-loop equilibria of the policies")
    model_arg(e)
    policies_arg(e)
    e.add_argument("--json", action="store_true", help="print a JSON list")
    e.set_defaults(func=cmd_equilibria)

    m = sub.add_parser("stepmap", help="one TOP-to-TOP step of the model")
    model_arg(m)
    m.add_argument("--state", nargs="+", default=[], metavar="NAME=VALUE",
                   help="pitch_rate=X (rad/s); --model roll adds roll=R (rad, |R| <= 0.25, + hip right "
                        "of the foot) roll_rate=RR (rad/s, |RR| <= 0.5)")
    m.add_argument("--action", nargs="+", default=[], metavar="NAME=VALUE",
                   help="step_angle=P (rad, (0,1)) ankle_torque=T (N m, [-1,1]); --model roll adds "
                        "step_roll=PR (rad, |PR| <= 0.5, + swing foot right of the hip)")
    m.add_argument("--json", action="store_true")
    m.set_defaults(func=cmd_stepmap)

    si = sub.add_parser("simulate", help="offline closed loop over a velocity schedule")
    model_arg(si)
    policies_arg(si)
    schedule_args(si)
    si.add_argument("--json", action="store_true")
    si.set_defaults(func=cmd_simulate)

    pl = sub.add_parser("plot", help="write the paper's figures as PNG")
    model_arg(pl)
    policies_arg(pl)
    schedule_args(pl)
    pl.add_argument("--out", required=True, help="output directory for the PNG files")
    pl.set_defaults(func=cmd_plot)

    cp = sub.add_parser("compare", help="DP tables vs gain-scheduled linear laws vs LQR, same scenarios")
    model_arg(cp)
    policies_arg(cp)
    cp.set_defaults(func=cmd_compare)

    rb = sub.add_parser("robustness", help="basin, pushes, terrain, model mismatch and TOP noise of each "
                                           "policy (planar: DP vs gain-scheduled vs LQR); writes "
                                           "docs/robustness.md (torso, roll: docs/robustness_<model>.md)")
    model_arg(rb)
    policies_arg(rb)
    rb.add_argument("--out", default=None,
                    help="markdown report; figures go to figures/ beside it (default docs/robustness.md "
                         "for planar, docs/robustness_torso.md, docs/robustness_torso_vertical.md, "
                         "docs/robustness_roll.md)")
    rb.add_argument("--controllers", default=None,
                    help="comma-separated controller types (planar; default dp,gain_scheduled,lqr); "
                         "the other walkers have dp only")
    rb.add_argument("--quick", action="store_true", help="coarse scans, 3 seeds, no simulator check (seconds)")
    rb.add_argument("--no-sim-check", action="store_true", help="skip re-running thresholds on the 1 ms simulator")
    rb.add_argument("--quiet", action="store_true", help="no progress lines")
    rb.set_defaults(func=cmd_robustness)

    pb = sub.add_parser("plot-bag", help="Fig. 6-style figure from a recorded bag")
    pb.add_argument("bag", help="bag directory (or .mcap file)")
    pb.add_argument("--out", required=True, help="output PNG path")
    pb.add_argument("--namespace", default="", help="namespace of the walker topics in the bag")
    pb.set_defaults(func=cmd_plot_bag)

    sw = sub.add_parser("sweep", help="solve and measure policy libraries over a grid of cost weights, "
                                      "model parameters and grid resolutions, on Dask")
    model_arg(sw)
    sw.add_argument("--spec", required=True, help="sweep spec YAML (axes, velocities, schedule; "
                                                  "see sweeps/paper_weights.yaml)")
    sw.add_argument("--out", required=True, help="output directory: results.csv (one row per cell and "
                                                 "velocity), timings.csv, spec.json; rerun to resume")
    sw.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://host:8786 "
                                        "(default: an embedded LocalCluster on this machine)")
    sw.add_argument("--workers", type=int, help="worker processes of the embedded cluster (default: cores)")
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    sw.set_defaults(func=cmd_sweep)

    sr = sub.add_parser("sweep-report", help="trade-off figures and a markdown summary of a sweep")
    sr.add_argument("dir", help="sweep output directory (the --out of `walker_dp sweep`)")
    sr.add_argument("--out", help="where to write sweep_*.png and report.md (default: DIR)")
    sr.set_defaults(func=cmd_sweep_report)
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
