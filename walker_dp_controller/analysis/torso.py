"""The paper's figures and Section V claims for the walker with a torso (Figs. 9-11, matplotlib Agg).

:func:`plot` is ``walker_dp plot --model torso`` (and ``torso-vertical``):
the closed loops of Figs. 9 and 11 on the torso set, Fig. 10 from both sets,
the settle tables and the claims beside the paper's.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..cli_support import load_library  # noqa: E402
from ..closed_loop import format_settle_table, run_schedule, settle_table  # noqa: E402
from .planar import fig_schedule, save_figure  # noqa: E402
from ..problems.torso import FIG9_HOLD, FIG9_SCHEDULE, FIG11_HOLD, FIG11_SCHEDULE  # noqa: E402


def _eq_arrays(lib):
    pols = sorted(lib.policies, key=lambda p: p.v)
    keys = ("top_pitch_rate", "ankle_torque", "step_angle", "torso_angle", "forward_speed")
    return {k: np.array([p.equilibrium[k] for p in pols]) for k in keys} | {"v": np.array([p.v for p in pols])}


def fig_steady_commands(lib_torso, lib_vertical, path, paper_v_max: float = 10.0):
    """Fig. 10: steady-state commands against steady TOP pitch rate, torso used vs held vertical.

    Policies designed for v above ``paper_v_max`` (beyond the paper's set)
    are drawn with open markers.
    """
    t, vv = _eq_arrays(lib_torso), _eq_arrays(lib_vertical)
    fig, ax = plt.subplots(figsize=(7.5, 5))
    ax.plot(t["top_pitch_rate"], t["ankle_torque"], "r-", lw=3, label="ankle torque (N m), torso used")
    ax.plot(t["top_pitch_rate"], t["step_angle"], "b-.", lw=3, label="step angle (rad), torso used")
    ax.plot(t["top_pitch_rate"], t["torso_angle"], "g--", lw=3, label="torso angle (rad), torso used")
    ax.plot(vv["top_pitch_rate"], vv["ankle_torque"], "m-", lw=1, label="ankle torque (N m), torso vertical")
    ax.plot(vv["top_pitch_rate"], vv["step_angle"], "k-.", lw=1, label="step angle (rad), torso vertical")
    for d, ms in ((t, 7), (vv, 4)):
        extra = d["v"] > paper_v_max + 1e-9
        for key, c in (("ankle_torque", "r" if d is t else "m"), ("step_angle", "b" if d is t else "k"),
                       ("torso_angle", "g")):
            if d is vv and key == "torso_angle":
                continue
            ax.plot(d["top_pitch_rate"][~extra], d[key][~extra], "o", color=c, ms=ms * 0.6)
            ax.plot(d["top_pitch_rate"][extra], d[key][extra], "o", mfc="none", color=c, ms=ms)
    ax.set_xlabel("steady-state TOP pitch angular velocity (rad/s)")
    ax.set_ylabel("command")
    ax.set_title("Fig. 10: steady-state commands, torso used (thick) vs held vertical (thin)")
    ax.legend(fontsize=7, loc="upper left")
    ax.text(0.99, 0.02, f"open markers: v > {paper_v_max:g} m/s (beyond the paper's set)",
            transform=ax.transAxes, ha="right", fontsize=7)
    return save_figure(fig, path, 110)


def torso_figures(lib_torso, lib_vertical, run9, run11, out_dir) -> list:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [
        fig_schedule(run9, out / "fig9_torso_velocity_switching.png",
                     "Fig. 9: velocity switching, walker with torso", dpi=110),
        fig_steady_commands(lib_torso, lib_vertical, out / "fig10_torso_steady_commands.png"),
        fig_schedule(run11, out / "fig11_torso_large_changes.png",
                     "Fig. 11: large velocity changes, walker with torso", dpi=110),
    ]


def torso_use(run) -> dict:
    """How much the torso target moves away from the active policy's equilibrium target.

    ``peak`` and ``rms`` of (torso target - equilibrium torso target) over
    the TOPs, and ``range`` of the actual torso angle (rad).
    """
    d = run.torso_target - run.desired_torso
    return {"peak": float(np.max(np.abs(d))), "rms": float(np.sqrt(np.mean(d ** 2))),
            "range": float(np.ptp(run.trace_torso)) if run.trace_torso.size else 0.0,
            "steps": int(d.size)}


def claims(lib_torso, lib_vertical, run9=None, run11=None, paper_v_max: float = 10.0) -> dict:
    """The paper's Section V claims, each with our number beside the paper's."""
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
            name: {"peak": float(phi.max()), "at_v_max": float(phi[-1]), "drop": float(phi.max() - phi[-1])}
            for name, phi in (("torso", phit), ("vertical", phiv))},
    }
    if run9 is not None and run11 is not None:
        out["torso_used_more_in_large_changes"] = {"fig9": torso_use(run9), "fig11": torso_use(run11)}
    return out


def figures_and_claims(out_dir, torso_dir=None, vertical_dir=None) -> dict:
    """Figs. 9, 10 and 11 as PNG in ``out_dir``; returns the files, settle tables and claims."""
    lt = load_library("torso", torso_dir)
    lv = load_library("torso-vertical", vertical_dir)
    run9 = run_schedule(lt, FIG9_SCHEDULE, FIG9_HOLD)
    run11 = run_schedule(lt, FIG11_SCHEDULE, FIG11_HOLD)
    files = torso_figures(lt, lv, run9, run11, out_dir)
    t9, t11 = format_settle_table(settle_table(run9)), format_settle_table(settle_table(run11))
    out = Path(out_dir)
    (out / "fig9_torso_settle_table.md").write_text(t9 + "\n")
    (out / "fig11_torso_settle_table.md").write_text(t11 + "\n")
    return {"files": [str(f) for f in files], "fig9_settle": t9, "fig11_settle": t11,
            "fell": {"fig9": run9.fell, "fig11": run11.fell},
            "claims": claims(lt, lv, run9, run11)}


def plot(args) -> int:
    """``walker_dp plot --model torso``: Figs. 9-11 have the paper's own schedules;
    ``--policies`` is the root folder of both sets (``torso/`` and ``torso_vertical/``)."""
    root = Path(args.policies) if args.policies else None
    res = figures_and_claims(args.out, *((root / "torso", root / "torso_vertical") if root else ()))
    print(res["fig9_settle"])
    print(res["fig11_settle"])
    print(json.dumps(res["claims"], indent=2))
    for f in res["files"]:
        print(f"wrote {f}")
    return 0
