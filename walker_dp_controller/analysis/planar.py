"""The paper's figures for the planar walker (Figs. 3-6), drawn with matplotlib (Agg).

:func:`plot` is ``walker_dp plot --model planar``: the closed loop over the
velocity schedule, Figs. 3-6, its settle table and the walk/stop/stand figure
of the standing law.
"""
from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..cli_support import CliError, load_library  # noqa: E402
from ..closed_loop import format_settle_table, run_schedule, settle_table  # noqa: E402
from ..problems.planar import planar_return_map  # noqa: E402


def save_figure(fig, path, dpi: int = 120):
    """Grid every axis of ``fig`` lightly, write it to ``path`` and close it; returns ``path``."""
    for ax in fig.axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _policy_figure(lib, curve, mark, figsize):
    """One curve per policy, its equilibrium marked; the paper's v = 2.5 red dashed, the others on viridis."""
    fig, ax = plt.subplots(figsize=figsize)
    cmap = plt.get_cmap("viridis")
    pols = sorted(lib.policies, key=lambda p: p.v)
    x = np.linspace(0.0, 3.0, 601)
    for i, p in enumerate(pols):
        r, acts = planar_return_map(p, x)
        style = (dict(color="red", ls="--", lw=2) if abs(p.v - 2.5) < 1e-9
                 else dict(color=cmap(i / max(1, len(pols) - 1)), lw=1))
        ax.plot(x, curve(acts, r), label=f"v={p.v:g}", **style)
        e = p.equilibrium
        ax.plot(e["top_pitch_rate"], mark(e), "ko", ms=4)
    return fig, ax


def _law_figure(lib, key, ylabel, title, path):
    fig, ax = _policy_figure(lib, lambda acts, r: acts[key], lambda e: e[key], (7, 4.5))
    ax.set_xlabel("TOP pitch angular velocity (rad/s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=6, ncol=3)
    return save_figure(fig, path)


def fig_return_maps(lib, path):
    fig, ax = _policy_figure(lib, lambda acts, r: r.next_pitch_rate, lambda e: e["top_pitch_rate"], (6, 6))
    ax.plot([0, 3], [0, 3], "k:", lw=1, label="x = y")
    ax.set_xlim(0, 3)
    ax.set_ylim(0, 3)
    ax.set_xlabel("TOP pitch angular velocity, step k (rad/s)")
    ax.set_ylabel("TOP pitch angular velocity, step k+1 (rad/s)")
    ax.set_title("Fig. 5: return maps, planar compass gait")
    ax.legend(fontsize=6, ncol=2)
    return save_figure(fig, path)


def fig_schedule(run, path, title="Fig. 6: velocity switching, planar compass gait", dpi: int = 120):
    """TOP pitch rate (actual, desired) and the commands of a closed-loop run, one panel each.

    A torso run (one with a torso trace) gets a third panel: the torso
    target and the actual torso angle (Figs. 9 and 11).
    """
    torso = getattr(run, "trace_torso", None) is not None
    fig, axes = plt.subplots(3 if torso else 2, 1, figsize=(8, 8 if torso else 6), sharex=True)
    a1, a2 = axes[:2]
    a1.step(run.top_time, run.desired_pitch_rate, "k--", where="post", label="desired")
    a1.plot(run.top_time, run.top_pitch_rate, "r-", marker=".", label="actual")
    a1.set_ylabel("TOP pitch rate (rad/s)")
    a1.set_title(title)
    a2.step(run.top_time, run.step_angle, "r--", where="post", label="step angle (rad)")
    a2.step(run.top_time, run.ankle_torque, "b-", where="post", label="ankle torque (N m)")
    a2.set_ylabel("command")
    if torso:
        axes[2].step(run.top_time, run.torso_target, "k--", where="post", label="desired torso angle")
        axes[2].plot(run.trace_time, run.trace_torso, "r-", lw=1, label="actual torso angle")
        axes[2].set_ylabel("torso angle (rad, + forward)")
    axes[-1].set_xlabel("time (s)")
    for a in axes:
        a.legend(loc="lower right")
        for t0, _t1, _v in run.segments[1:]:
            a.axvline(t0, color="0.7", lw=0.8)
    if run.fell:
        a1.text(0.02, 0.9, f"fell: {run.fall_reason}", transform=a1.transAxes, color="red")
    return save_figure(fig, path, dpi)


def planar_figures(lib, run, out_dir) -> list:
    out = Path(out_dir)
    return [
        _law_figure(lib, "step_angle", "step angle (rad)",
                    "Fig. 3: step angle control laws, planar compass gait", out / "fig3_step_angle.png"),
        _law_figure(lib, "ankle_torque", "ankle torque (N m)",
                    "Fig. 4: ankle torque control laws, planar compass gait", out / "fig4_ankle_torque.png"),
        fig_return_maps(lib, out / "fig5_return_maps.png"),
        fig_schedule(run, out / "fig6_velocity_switching.png"),
    ]


def fig_stop_stand(run, path, title="Walk, stop, stand 60 s, walk again (planar, 1 ms standing law)"):
    """Stance pitch, pitch rate and ankle torque of a walk -> stop -> stand -> walk run."""
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    a1, a2, a3 = axes
    a1.plot(run.t, run.theta, "k-", lw=0.8)
    a1.set_ylabel("stance pitch (rad)")
    a1.set_title(title)
    a2.plot(run.t, run.omega, "r-", lw=0.8)
    if run.tops:
        tt, xx, dd = zip(*run.tops)
        a2.plot(tt, xx, "r.", ms=4, label="TOP pitch rate")
        a2.step(tt, dd, "k--", where="post", lw=1, label="desired TOP rate")
        a2.legend(loc="upper right", fontsize=8)
    a2.set_ylabel("pitch rate (rad/s)")
    a3.plot(run.t, run.torque, "b-", lw=0.8)
    a3.set_ylabel("ankle torque (N m)")
    a3.set_xlabel("time (s)")
    for a in axes:
        for t, c in ((run.stop_time, "orange"), (run.rest_time, "green"), (run.resume_time, "purple")):
            if np.isfinite(t):
                a.axvline(t, color=c, lw=1)
    a1.text(0.01, 0.05, "orange: stopping step, green: at rest, purple: walk again",
            transform=a1.transAxes, fontsize=8)
    return save_figure(fig, path)


def plot(args) -> int:
    """``walker_dp plot --model planar``: Figs. 3-6 (and the stop/stand figure) as PNG in ``args.out``."""
    from ..standing import load_standing_law, run_walk_stop_stand
    lib = load_library(args.model, args.policies)
    try:
        run = run_schedule(lib, args.schedule, args.hold, initial_pitch_rate=args.initial_pitch_rate)
    except KeyError as e:
        raise CliError(f"{e.args[0]}; the schedule names policies by their design v") from None
    rows = settle_table(run)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    written = planar_figures(lib, run, out)
    try:
        law = load_standing_law()
    except Exception as e:  # noqa: BLE001 - the figure is optional, say why it is missing
        print(f"no standing law ({e}); skipping the stop/stand figure", file=sys.stderr)
    else:
        ss = run_walk_stop_stand(lib.policies[-1], law, resume_policy=lib.by_v(2.5) if any(
            p.v == 2.5 for p in lib.policies) else lib.policies[0], slow_policy=lib.policies[0],
            walk_for=5.0, stand_for=60.0, walk_again=8.0, record_every=5)
        written.append(fig_stop_stand(ss, out / "fig_stop_stand.png"))
    table = format_settle_table(rows)
    (out / "fig6_settle_table.md").write_text(table + "\n")
    print(table)
    for w in written:
        print(f"wrote {w}")
    return 0
