"""``walker_dp`` pieces for the walker with a torso (models ``torso`` and ``torso-vertical``).

Pure functions that :mod:`walker_dp_controller.cli` dispatches to; units are
rad, rad/s, N m, s, m/s (angles from vertical, + forward).  Also runnable as
``python -m walker_dp_controller.torso_cli {solve-both,plot}`` to regenerate
the shipped policies and figures.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

MODEL_NAMES = ("torso", "torso-vertical")
STATE_NAMES = ("pitch_rate", "torso_angle")
ACTION_NAMES = ("step_angle", "ankle_torque", "torso_target")
PLANAR_KEYS = ("v", "top_pitch_rate", "step_angle", "ankle_torque", "step_time", "forward_speed")

# The paper's Section V claims, for the report beside ours.
PAPER_MAX_TOP_RATE = {"torso": 2.3, "torso-vertical": 2.0}


def add_torso_models(models: tuple) -> tuple:
    """The CLI's model names with the torso variants added."""
    return tuple(models) + tuple(m for m in MODEL_NAMES if m not in models)


def is_torso_model(model: str) -> bool:
    return model in MODEL_NAMES


def equilibria_rows(lib) -> list:
    """One object per policy (ascending v): the planar keys plus ``torso_angle`` (desired, rad)."""
    rows = []
    for p in sorted(lib.policies, key=lambda p: p.v):
        e = p.equilibrium
        row = {"v": p.v}
        row.update({k: float(e[k]) for k in PLANAR_KEYS[1:]})
        row["torso_angle"] = float(e["torso_angle"])
        rows.append(row)
    return rows


def format_equilibria(rows, model: str) -> str:
    """Plain-text table of :func:`equilibria_rows`."""
    lines = [f"{'v':>6} {'TOP rate':>9} {'step':>6} {'torque':>7} {'torso':>7} {'T':>6} {'speed':>6}"]
    for r in rows:
        lines.append(f"{r['v']:6.2f} {r['top_pitch_rate']:9.3f} {r['step_angle']:6.3f} "
                     f"{r['ankle_torque']:7.3f} {r['torso_angle']:7.3f} {r['step_time']:6.3f} "
                     f"{r['forward_speed']:6.3f}")
    paper = PAPER_MAX_TOP_RATE.get(model)
    in_paper = [r["top_pitch_rate"] for r in rows if r["v"] <= 10.0 + 1e-9]
    if in_paper and paper is not None:
        lines.append(f"max TOP rate over the paper's v <= 10 m/s: {max(in_paper):.3f} rad/s (paper: {paper}); "
                     f"over all v: {max(r['top_pitch_rate'] for r in rows):.3f}")
    return "\n".join(lines)


def stepmap_json(state: dict, action: dict, params=None) -> dict:
    """One TOP-to-TOP step from ``state`` {pitch_rate, torso_angle} (torso at rest at TOP).

    ``action`` is {step_angle, ankle_torque, torso_target}.  Returns
    ``{"next_state": {"pitch_rate", "torso_angle", "torso_rate"}, "step_time",
    "fell", "reason"}`` with None for the numbers of a failed step.
    """
    from walker_sim.models import torso
    p = params or torso.TorsoParams()
    r = torso.step_map(state["pitch_rate"], state["torso_angle"], action["step_angle"],
                       action["ankle_torque"], action["torso_target"], p)
    fell = bool(r.fell)

    def num(a):
        return None if fell else float(a)
    return {"next_state": {"pitch_rate": num(r.next_pitch_rate), "torso_angle": num(r.next_torso_angle),
                           "torso_rate": num(r.next_torso_rate)},
            "step_time": num(r.step_time), "fell": fell, "reason": torso.REASONS[int(r.reason)]}


def solve(model: str, out_dir, velocities=None, grid=None, discount: float = 0.99,
          method: str = "policy_iteration", progress: bool = True):
    """Solve one torso variant and write its policies and index.json to ``out_dir``.

    ``torso-vertical`` integrates only the actions with the torso target 0.
    Returns (policies, timings).
    """
    from .dp.solver import SolverOptions
    from .torso_problem import TORSO_VELOCITIES, TorsoGridSpec, design_torso_library, get_torso_problem
    problem = get_torso_problem(model, grid=grid or TorsoGridSpec())
    opts = SolverOptions(discount=discount, method=method)
    return design_torso_library(problem, velocities or TORSO_VELOCITIES, out_dir, opts, progress=progress)


def solve_both(out_root, velocities=None, grid=None, discount: float = 0.99,
               method: str = "policy_iteration", progress: bool = True):
    """Both variants from one transition table into ``out_root/torso`` and ``out_root/torso_vertical``."""
    from .dp.solver import SolverOptions
    from .torso_problem import TORSO_VELOCITIES, TorsoGridSpec, design_both
    root = Path(out_root)
    opts = SolverOptions(discount=discount, method=method)
    (pt, tt), (pv, tv), table = design_both(grid=grid or TorsoGridSpec(),
                                            velocities=velocities or TORSO_VELOCITIES,
                                            out_torso=root / "torso", out_vertical=root / "torso_vertical",
                                            options=opts, progress=progress)
    return {"torso": (pt, tt), "torso-vertical": (pv, tv), "table": table}


def load_library(model: str, directory=None):
    """PolicyLibrary of a torso variant (default: the shipped policies)."""
    from .paths import default_policy_dir
    from .policy import PolicyLibrary
    return PolicyLibrary.load(Path(directory) if directory else default_policy_dir(model))


def simulate(lib, schedule, hold, initial_pitch_rate: float = 0.0, initial_torso_angle: float = 0.0):
    """Offline closed loop on the 1 ms torso simulator: returns (run, settle-table rows)."""
    from .closed_loop import settle_table
    from .torso_problem import run_torso_schedule
    run = run_torso_schedule(lib, schedule, hold, initial_pitch_rate=initial_pitch_rate,
                             initial_torso_angle=initial_torso_angle)
    return run, settle_table(run)


def run_json(run, rows) -> dict:
    """JSON-ready record of :func:`simulate`: the planar keys plus torso target and TOP torso angle."""
    return {"fell": run.fell, "fall_reason": run.fall_reason, "segments": rows,
            "tops": {"time": run.top_time.tolist(), "pitch_rate": run.top_pitch_rate.tolist(),
                     "desired_pitch_rate": run.desired_pitch_rate.tolist(),
                     "step_angle": run.step_angle.tolist(), "ankle_torque": run.ankle_torque.tolist(),
                     "torso_target": run.torso_target.tolist(), "torso_angle": run.top_torso_angle.tolist()}}


def claims(lib_torso, lib_vertical, run9=None, run11=None, paper_v_max: float = 10.0) -> dict:
    """The paper's Section V claims, each with our number beside the paper's."""
    import numpy as np
    from .torso_problem import torso_use

    def eq(lib, key, vmax=paper_v_max):
        ps = sorted((p for p in lib.policies if p.v <= vmax + 1e-9), key=lambda p: p.v)
        return np.array([p.v for p in ps]), np.array([p.equilibrium[key] for p in ps])

    v, wt = eq(lib_torso, "top_pitch_rate")
    _, wv = eq(lib_vertical, "top_pitch_rate")
    _, psi = eq(lib_torso, "torso_angle")
    _, phit = eq(lib_torso, "step_angle")
    _, phiv = eq(lib_vertical, "step_angle")
    va, wta = eq(lib_torso, "top_pitch_rate", math.inf)
    _, wva = eq(lib_vertical, "top_pitch_rate", math.inf)
    out = {
        "max_top_rate": {"paper": {"torso": 2.3, "vertical": 2.0},
                         "ours": {"torso": float(wt.max()), "vertical": float(wv.max())},
                         "v_range": [float(v.min()), float(v.max())],
                         "torso_faster_at_every_v": bool(np.all(wt >= wv - 1e-9)),
                         "all_v": {"v": va.tolist(), "torso": wta.tolist(), "vertical": wva.tolist()}},
        "torso_leans_forward_with_speed": {
            "torso_angle": psi.tolist(), "top_pitch_rate": wt.tolist(),
            "monotone_non_decreasing": bool(np.all(np.diff(psi) >= -1e-9))},
        "step_angle_fall_reduced": {
            "torso": {"peak": float(phit.max()), "at_v_max": float(phit[-1]),
                      "drop": float(phit.max() - phit[-1])},
            "vertical": {"peak": float(phiv.max()), "at_v_max": float(phiv[-1]),
                         "drop": float(phiv.max() - phiv[-1])}},
    }
    if run9 is not None and run11 is not None:
        out["torso_used_more_in_large_changes"] = {"fig9": torso_use(run9), "fig11": torso_use(run11)}
    return out


def plot(out_dir, torso_dir=None, vertical_dir=None) -> dict:
    """Figs. 9, 10 and 11 as PNG in ``out_dir``; returns the files, settle tables and claims."""
    from .closed_loop import format_settle_table, settle_table
    from .torso_figures import torso_figures
    from .torso_problem import FIG9_HOLD, FIG9_SCHEDULE, FIG11_HOLD, FIG11_SCHEDULE, run_torso_schedule
    lt = load_library("torso", torso_dir)
    lv = load_library("torso-vertical", vertical_dir)
    run9 = run_torso_schedule(lt, FIG9_SCHEDULE, FIG9_HOLD)
    run11 = run_torso_schedule(lt, FIG11_SCHEDULE, FIG11_HOLD)
    files = torso_figures(lt, lv, run9, run11, out_dir)
    t9, t11 = format_settle_table(settle_table(run9)), format_settle_table(settle_table(run11))
    out = Path(out_dir)
    (out / "fig9_torso_settle_table.md").write_text(t9 + "\n")
    (out / "fig11_torso_settle_table.md").write_text(t11 + "\n")
    return {"files": [str(f) for f in files], "fig9_settle": t9, "fig11_settle": t11,
            "fell": {"fig9": run9.fell, "fig11": run11.fell},
            "claims": claims(lt, lv, run9, run11)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m walker_dp_controller.torso_cli", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    s = sub.add_parser("solve-both", help="solve policies/torso and policies/torso_vertical from one table")
    s.add_argument("--out", required=True, help="root folder (writes torso/ and torso_vertical/ in it)")
    s.add_argument("--quiet", action="store_true")
    pl = sub.add_parser("plot", help="Figs. 9-11 and the claims (JSON on stdout)")
    pl.add_argument("--out", required=True, help="output folder for the PNG files")
    pl.add_argument("--policies", help="root folder holding torso/ and torso_vertical/ (default: shipped)")
    args = ap.parse_args(argv)
    if args.command == "solve-both":
        res = solve_both(args.out, progress=not args.quiet)
        tt = res["torso"][1]
        print(f"transition table: {tt['table_seconds']:.1f} s; torso solves {sum(tt['solve_seconds']):.1f} s; "
              f"vertical solves {sum(res['torso-vertical'][1]['solve_seconds']):.1f} s")
        return 0
    root = Path(args.policies) if args.policies else None
    res = plot(args.out, root / "torso" if root else None, root / "torso_vertical" if root else None)
    print(json.dumps(res, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
