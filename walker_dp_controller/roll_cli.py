"""``walker_dp`` pieces for the 3D walker with roll (model ``roll``).

Pure functions that :mod:`walker_dp_controller.cli` dispatches to; units are
rad, rad/s, N m, s, m/s (+ pitch = forward, + roll and + step_roll = right).
Also runnable as ``python -m walker_dp_controller.roll_cli {solve,plot,check}``.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

MODEL_NAMES = ("roll",)
STATE_NAMES = ("pitch_rate", "roll", "roll_rate")
ACTION_NAMES = ("step_angle", "step_roll", "ankle_torque")
PLANAR_KEYS = ("top_pitch_rate", "step_angle", "ankle_torque", "step_time", "forward_speed")


def add_roll_models(models: tuple) -> tuple:
    """The CLI's model names with ``roll`` added."""
    return tuple(models) + tuple(m for m in MODEL_NAMES if m not in models)


def is_roll_model(model: str) -> bool:
    return model in MODEL_NAMES


def stepmap_json(state: dict, action: dict, params=None) -> dict:
    """One TOP-to-TOP step: ``{"next_state": {pitch_rate, roll, roll_rate}, "step_time", "fell", "reason"}``.

    ``state`` = {pitch_rate, roll, roll_rate}; ``action`` = {step_angle,
    step_roll, ankle_torque}.  The numbers of a failed step are None.
    """
    from walker_sim.models import roll
    p = params or roll.RollParams()
    r = roll.step_map(state["pitch_rate"], state["roll"], state["roll_rate"], action["step_angle"],
                      action["step_roll"], action["ankle_torque"], p)
    fell = bool(r.fell)

    def num(a):
        return None if fell else float(a)
    return {"next_state": {"pitch_rate": num(r.next_pitch_rate), "roll": num(r.next_roll),
                           "roll_rate": num(r.next_roll_rate)},
            "step_time": num(r.step_time), "fell": fell, "reason": roll.REASONS[int(r.reason)]}


def check_stepmap_input(state: dict, action: dict, params=None):
    """Raise ValueError naming the first out-of-range value (what the model refuses as INVALID)."""
    from walker_sim.models import roll
    p = params or roll.RollParams()
    limits = [("pitch_rate", state["pitch_rate"], 0.0, p.max_pitch_rate, "rad/s"),
              ("roll", state["roll"], -p.max_roll, p.max_roll, "rad"),
              ("roll_rate", state["roll_rate"], -p.max_roll_rate, p.max_roll_rate, "rad/s"),
              ("step_roll", action["step_roll"], -p.max_step_roll, p.max_step_roll, "rad"),
              ("ankle_torque", action["ankle_torque"], -p.max_ankle_torque, p.max_ankle_torque, "N m")]
    for name, x, lo, hi, unit in limits:
        if not lo - 1e-12 <= x <= hi + 1e-12:
            raise ValueError(f"{name} = {x} is outside [{lo}, {hi}] {unit}")
    if not 0.0 < action["step_angle"] < p.max_step_angle:
        raise ValueError(f"step_angle = {action['step_angle']} is outside (0, {p.max_step_angle}) rad")


def equilibria_rows(lib) -> list:
    """One object per policy (ascending v): the planar keys plus ``step_roll`` and roll stability."""
    rows = []
    for p in sorted(lib.policies, key=lambda p: p.v):
        e = p.equilibrium
        row = {"v": p.v}
        row.update({k: float(e[k]) for k in PLANAR_KEYS})
        row["step_roll"] = float(e["step_roll"])
        row["roll_spectral_radius"] = float(e["roll_spectral_radius"])
        row["stable"] = bool(e["stable"])
        rows.append(row)
    return rows


def format_equilibria(rows) -> str:
    lines = [f"{'v':>6} {'TOP rate':>9} {'step':>6} {'roll':>7} {'torque':>7} {'T':>6} {'speed':>6} {'|eig|roll':>9}"]
    for r in rows:
        lines.append(f"{r['v']:6.2f} {r['top_pitch_rate']:9.3f} {r['step_angle']:6.3f} {r['step_roll']:7.3f} "
                     f"{r['ankle_torque']:7.3f} {r['step_time']:6.3f} {r['forward_speed']:6.3f} "
                     f"{r['roll_spectral_radius']:9.3f}")
    return "\n".join(lines)


def solve(out_dir, velocities=None, discount: float = 0.99, method: str = "policy_iteration",
          progress: bool = True, grid=None, workers=None):
    """Solve the roll library and write it with index.json to ``out_dir``. Returns (policies, timings)."""
    from .dp.solver import SolverOptions
    from .roll_problem import ROLL_VELOCITIES, RollGridSpec, RollProblem, design_roll_library
    problem = RollProblem(grid=grid or RollGridSpec())
    opts = SolverOptions(discount=discount, method=method)
    return design_roll_library(problem, velocities or ROLL_VELOCITIES, out_dir, opts, progress=progress,
                               workers=workers)


def load_library(directory=None):
    from .paths import default_policy_dir
    from .policy import PolicyLibrary
    return PolicyLibrary.load(Path(directory) if directory else default_policy_dir("roll"))


def claims(lib, recovery=None) -> dict:
    """The paper's Section IV claims, measured on the library (and the recovery set when given)."""
    import numpy as np
    from walker_sim.models.roll import RollParams
    from .roll_problem import FIG7_PITCH_RATE, alpha_check, fig7_policy, gain_vs_pitch_rate, plane_fit
    pol = fig7_policy(lib)
    fit = plane_fit(pol, FIG7_PITCH_RATE)
    gains = gain_vs_pitch_rate(pol)
    w = np.array(gains["pitch_rate"])
    k = np.array(gains["k_rate"])
    below = k[(w > 0.3) & (w < 1.0)]
    above = k[(w >= 1.0) & (w <= 2.0)]
    out = {"fig7_policy_v": pol.v, "fig7_policy_equilibrium_pitch_rate": pol.equilibrium["top_pitch_rate"],
           "fig7_plane_fit": fit,
           # the zero-placement line of the plane, roll rate = -(k_roll / k_rate) roll, against alpha
           "zero_placement_alpha": fit["k_roll"] / fit["k_rate"] if fit["k_rate"] else None,
           "alpha_sqrt": RollParams().alpha,
           "fig8_gain_on_roll_rate": gains,
           "gain_mean_below_1": float(below.mean()) if below.size else None,
           "gain_mean_1_to_2": float(above.mean()) if above.size else None,
           "gain_rises_below_1": bool(below.size and above.size and below.mean() > above.mean()),
           "alpha": alpha_check(RollParams()),
           "all_policies_plane_fit_r2": {str(p.v): plane_fit(p, p.equilibrium["top_pitch_rate"])["r2"]
                                         for p in sorted(lib.policies, key=lambda p: p.v)}}
    if recovery is not None:
        rec = recovery["recovered"]
        out["recovery"] = {"policy_v": recovery["policy_v"], "pitch_rate": recovery["pitch_rate"],
                           "recovered": int(rec.sum()), "of": int(rec.size),
                           "rolls": recovery["rolls"].tolist(), "roll_rates": recovery["roll_rates"].tolist(),
                           "map": rec.astype(int).tolist(),
                           "final_pitch_rate_range": [float(np.nanmin(recovery["final_pitch_rate"])),
                                                      float(np.nanmax(recovery["final_pitch_rate"]))],
                           "equilibrium_pitch_rate": recovery["equilibrium_pitch_rate"],
                           "other_initial_pitch_rates": [
                               {"pitch_rate": o["pitch_rate"], "recovered": int(o["recovered"].sum()),
                                "of": int(o["recovered"].size), "map": o["recovered"].astype(int).tolist(),
                                "final_pitch_rate_range": [float(np.nanmin(o["final_pitch_rate"])),
                                                           float(np.nanmax(o["final_pitch_rate"]))]}
                               for o in recovery.get("others", [])]}
    return out


def recovery(lib, n: int = 11, n_steps: int = 30, other_pitch_rates=(0.0, 0.5, 1.5), n_other: int = 7) -> dict:
    """Recovery set of the Fig. 7 policy from (roll, roll rate) over the whole state box.

    At the policy's equilibrium pitch rate on an ``n`` x ``n`` grid (drawn as a
    figure), and at each of ``other_pitch_rates`` on ``n_other`` x ``n_other``
    (stored under ``"others"``).
    """
    import numpy as np
    from walker_sim.models.roll import RollParams
    from .roll_problem import fig7_policy, recovery_set
    p = RollParams()
    pol = fig7_policy(lib)
    w = pol.equilibrium["top_pitch_rate"]

    def one(w0, k):
        res = recovery_set(pol, w0, np.linspace(-p.max_roll, p.max_roll, k),
                           np.linspace(-p.max_roll_rate, p.max_roll_rate, k), n_steps)
        res.update(policy_v=pol.v, pitch_rate=float(w0), equilibrium_pitch_rate=w)
        return res
    res = one(w, n)
    res["others"] = [one(w0, n_other) for w0 in other_pitch_rates]
    return res


def plot(out_dir, policies=None) -> dict:
    """Figs. 7 and 8 (+ gain and recovery plots) as PNG in ``out_dir``; returns files and claims."""
    from .roll_figures import roll_figures
    lib = load_library(policies)
    rec = recovery(lib)
    files = roll_figures(lib, rec, out_dir)
    return {"files": [str(f) for f in files], "claims": claims(lib, rec)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m walker_dp_controller.roll_cli", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    s = sub.add_parser("solve", help="solve the roll library (policies/roll)")
    s.add_argument("--out", required=True, help="output folder")
    s.add_argument("--workers", type=int, default=None, help="processes for the table (default: up to 2)")
    s.add_argument("--quiet", action="store_true")
    pl = sub.add_parser("plot", help="Figs. 7 and 8 and the claims (JSON on stdout)")
    pl.add_argument("--out", required=True, help="output folder for the PNG files")
    pl.add_argument("--policies", help="roll policy folder (default: shipped)")
    c = sub.add_parser("check", help="the claims only (JSON on stdout)")
    c.add_argument("--policies", help="roll policy folder (default: shipped)")
    c.add_argument("--no-recovery", action="store_true", help="skip the closed-loop recovery set")
    args = ap.parse_args(argv)
    if args.command == "solve":
        pols, tm = solve(args.out, progress=not args.quiet, workers=args.workers)
        print(f"transition table: {tm['table_seconds']:.1f} s; solves {sum(tm['solve_seconds']):.1f} s; "
              f"equilibria {sum(tm['equilibrium_seconds']):.1f} s; wrote {len(pols)} policies to {args.out}")
        return 0
    if args.command == "plot":
        print(json.dumps(plot(args.out, args.policies), indent=1, default=float))
        return 0
    lib = load_library(args.policies)
    print(json.dumps(claims(lib, None if args.no_recovery else recovery(lib)), indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
