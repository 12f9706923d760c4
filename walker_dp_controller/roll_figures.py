"""The paper's figures for the walker with roll (Figs. 7 and 8), drawn with matplotlib (Agg).

* ``fig7_roll_slice.png``: lateral foot placement (step roll, rad, + right) over
  roll and roll rate at pitch velocity 0.95 rad/s, with the alpha direction
  (roll rate = -alpha roll, alpha = sqrt(m g l / I)) and, dashed, the
  direction the paper's printed alpha = m g l / I would give;
* ``fig8_roll_slice.png``: step roll over pitch velocity and roll rate at roll = 0;
* ``fig8_roll_gain.png``: the slope of step roll on roll rate against pitch velocity;
* ``fig7_roll_recovery.png``: which initial (roll, roll rate) recover in closed loop.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from walker_sim.models.roll import RollParams  # noqa: E402
from .roll_problem import FIG7_PITCH_RATE, fig7_policy, gain_vs_pitch_rate, slice_at_pitch_rate  # noqa: E402


def fig7(policy, path, pitch_rate: float = FIG7_PITCH_RATE, params: RollParams = RollParams()):
    rolls, rates, z = slice_at_pitch_rate(policy, pitch_rate)
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    cs = ax.contour(rolls, rates, z.T, levels=np.arange(-0.5, 0.51, 0.05), cmap="coolwarm")
    ax.clabel(cs, fmt="%.2f", fontsize=7)
    a = params.alpha
    x = np.linspace(-params.max_roll, params.max_roll, 50)
    m = np.abs(-a * x) <= params.max_roll_rate
    ax.plot(x[m], -a * x[m], "k-", lw=2, label=f"alpha direction (1, -alpha), alpha = sqrt(mgl/I) = {a:.2f}")
    a2 = a * a
    m2 = np.abs(-a2 * x) <= params.max_roll_rate
    ax.plot(x[m2], -a2 * x[m2], "k:", lw=1, label=f"alpha = mgl/I = {a2:.2f} (as printed)")
    ax.set_xlabel("roll (rad, + hip right of the stance foot)")
    ax.set_ylabel("roll velocity (rad/s)")
    ax.set_title(f"Fig. 7: lateral foot placement (rad, + right) at pitch velocity {pitch_rate} rad/s\n"
                 f"policy v = {policy.v} m/s")
    ax.set_xlim(rolls[0], rolls[-1])
    ax.set_ylim(rates[0], rates[-1])
    ax.legend(loc="lower left", fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig8(policy, path):
    ax_ = policy.state_axes
    ws = np.linspace(ax_[0][0], ax_[0][-1], 61)
    rates = np.linspace(ax_[2][0], ax_[2][-1], 41)
    W, RR = np.meshgrid(ws, rates, indexing="ij")
    pts = np.stack([W.ravel(), np.zeros(W.size), RR.ravel()], axis=-1)
    z = policy.lookup(pts)["step_roll"].reshape(W.shape)
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    cs = ax.contour(ws, rates, z.T, levels=np.arange(-0.5, 0.51, 0.05), cmap="coolwarm")
    ax.clabel(cs, fmt="%.2f", fontsize=7)
    ax.axvline(1.0, color="0.6", lw=0.8)
    ax.set_xlabel("pitch velocity at TOP (rad/s)")
    ax.set_ylabel("roll velocity (rad/s)")
    ax.set_title(f"Fig. 8: lateral foot placement (rad, + right) at roll = 0\npolicy v = {policy.v} m/s")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig8_gain(library, path):
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for pol in sorted(library.policies, key=lambda p: p.v):
        if pol.v not in (1.0, 2.0, 2.5, 5.0, 10.0):
            continue
        g = gain_vs_pitch_rate(pol)
        ax.plot(g["pitch_rate"], g["k_rate"], marker=".", label=f"v = {pol.v} m/s "
                f"(eq. {pol.equilibrium['top_pitch_rate']:.2f} rad/s)")
    ax.axvline(1.0, color="0.6", lw=0.8)
    ax.set_xlabel("pitch velocity at TOP (rad/s)")
    ax.set_ylabel("d step_roll / d roll_rate at roll = 0 (s)")
    ax.set_title("Gain of lateral foot placement on roll velocity")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig7_recovery(rec, path):
    """Recovery maps: from the equilibrium pitch rate and from each other start pitch rate."""
    sets = [rec] + list(rec.get("others", []))
    fig, axes = plt.subplots(1, len(sets), figsize=(4.2 * len(sets), 4.4), squeeze=False)
    for ax, r in zip(axes[0], sets):
        R, RR = np.meshgrid(r["rolls"], r["roll_rates"], indexing="ij")
        ok = r["recovered"]
        ax.scatter(R[ok], RR[ok], c="g", marker="o", s=18, label="recovers")
        ax.scatter(R[~ok], RR[~ok], c="r", marker="x", s=18, label="does not")
        ax.set_xlabel("initial roll (rad)")
        ax.set_title(f"start pitch rate {r['pitch_rate']:.2f} rad/s\n{int(ok.sum())} of {ok.size} recover",
                     fontsize=9)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("initial roll velocity (rad/s)")
    axes[0][0].legend(fontsize=7, loc="lower left")
    fig.suptitle(f"Closed loop from roll perturbations, policy v = {rec['policy_v']} m/s "
                 f"(equilibrium {rec['equilibrium_pitch_rate']:.2f} rad/s), 30 steps", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def roll_figures(library, recovery, out_dir) -> list:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    pol = fig7_policy(library)
    files = [fig7(pol, out / "fig7_roll_slice.png"), fig8(pol, out / "fig8_roll_slice.png"),
             fig8_gain(library, out / "fig8_roll_gain.png")]
    if recovery is not None:
        files.append(fig7_recovery(recovery, out / "fig7_roll_recovery.png"))
    return files
