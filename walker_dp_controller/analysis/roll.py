"""The paper's figures for the walker with roll (Figs. 7 and 8), drawn with matplotlib (Agg).

* ``fig7_roll_slice.png``: lateral foot placement (step roll, rad, + right) over
  roll and roll rate at pitch velocity 0.95 rad/s, with the alpha direction
  (roll rate = -alpha roll, alpha = sqrt(m g l / I)) and, dashed, the
  direction the paper's printed alpha = m g l / I would give;
* ``fig8_roll_slice.png``: step roll over pitch velocity and roll rate at roll = 0;
* ``fig8_roll_gain.png``: the slope of step roll on roll rate against pitch velocity;
* ``fig7_roll_recovery.png``: which initial (roll, roll rate) recover in closed loop.

and the analysis behind them, the paper's Section IV claims measured on the
library: the plane fit of the lateral placement law, its gain on roll rate
against pitch velocity, which alpha is the no-effort direction, and the
closed-loop recovery set.  :func:`plot` is ``walker_dp plot --model roll``,
:func:`claims_command` is ``walker_dp claims --model roll``.
"""
from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from walker_sim.models import roll  # noqa: E402
from walker_sim.models.roll import RollParams  # noqa: E402
from ..cli_support import load_library  # noqa: E402
from .planar import save_figure  # noqa: E402
from ..problems.roll import run_roll  # noqa: E402

FIG7_PITCH_RATE = 0.95  # rad/s, the slice of the paper's Fig. 7


# --- analysis of the lateral placement law (the paper's claims) ----------------

def recovery_set(policy, pitch_rate: float, rolls, roll_rates, n_steps: int = 30,
                 params: RollParams = RollParams(), tol_roll: float = 0.02, tol_rate: float = 0.05):
    """Which initial (roll, roll rate) at TOP pitch rate ``pitch_rate`` recover under ``policy``.

    Recovered: no fall in ``n_steps`` steps, |roll| and |roll rate| stay inside
    the state box, and the last 5 TOPs have |roll| < tol_roll, |rate| < tol_rate.
    Returns a dict of arrays over the (roll, roll_rate) grid plus per-start
    peaks and the final pitch rates.
    """
    rolls = np.asarray(rolls, dtype=float)
    rates = np.asarray(roll_rates, dtype=float)
    runs = [[run_roll(policy, pitch_rate, r0, rr0, n_steps, params) for rr0 in rates] for r0 in rolls]

    def over_grid(f, dtype=float):
        values = [[f(run) for run in row] for row in runs]
        return np.array(values, dtype=dtype).reshape(rolls.size, rates.size)

    def recovered(run):
        return bool(not run.fell and run.roll.size >= n_steps
                    and np.all(np.abs(run.roll) <= params.max_roll + 1e-9)
                    and np.all(np.abs(run.roll_rate) <= params.max_roll_rate + 1e-9)
                    and np.all(np.abs(run.roll[-5:]) < tol_roll)
                    and np.all(np.abs(run.roll_rate[-5:]) < tol_rate))
    return {"rolls": rolls, "roll_rates": rates, "recovered": over_grid(recovered, bool),
            "peak_roll": over_grid(lambda run: np.max(np.abs(run.roll))),
            "final_pitch_rate": over_grid(lambda run: run.pitch_rate[-1]),
            "final_roll": over_grid(lambda run: run.roll[-1]),
            "fall_reasons": over_grid(lambda run: run.fall_reason, object)}


def slice_at_pitch_rate(policy, pitch_rate: float, n: int = 41):
    """step_roll over (roll, roll rate) at a fixed pitch rate: (rolls, rates, table (n_roll, n_rate))."""
    ax = policy.state_axes
    rolls = np.linspace(ax[1][0], ax[1][-1], n)
    rates = np.linspace(ax[2][0], ax[2][-1], n)
    R, RR = np.meshgrid(rolls, rates, indexing="ij")
    pts = np.stack([np.full(R.size, pitch_rate), R.ravel(), RR.ravel()], axis=-1)
    return rolls, rates, policy.lookup(pts)["step_roll"].reshape(R.shape)


def _linear_fit(X, y):
    """Least-squares coefficients of y ~ X and the fit's R^2 (nan for a constant y)."""
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    res = y - X @ coef
    ss_tot = np.sum((y - y.mean()) ** 2)
    return coef, (float(1.0 - np.sum(res ** 2) / ss_tot) if ss_tot > 0 else float("nan"))


def plane_fit(policy, pitch_rate: float):
    """Least-squares plane step_roll = k_roll roll + k_rate roll_rate + c on the grid nodes of the slice.

    Uses the table's own nodes at the nearest tabulated pitch rate when it is
    on the grid, else the interpolated slice at the nodes.  Returns
    {k_roll, k_rate, c, r2}.
    """
    ax = policy.state_axes
    R, RR = np.meshgrid(ax[1], ax[2], indexing="ij")
    pts = np.stack([np.full(R.size, pitch_rate), R.ravel(), RR.ravel()], axis=-1)
    y = policy.lookup(pts)["step_roll"]
    coef, r2 = _linear_fit(np.column_stack([R.ravel(), RR.ravel(), np.ones(R.size)]), y)
    return {"k_roll": float(coef[0]), "k_rate": float(coef[1]), "c": float(coef[2]), "r2": r2}


def gain_vs_pitch_rate(policy, pitch_rates=None):
    """Slope of step_roll against roll rate at roll = 0, per pitch rate (a line fit over the rate axis).

    Returns {pitch_rate: [...], k_rate: [...], r2: [...]} (rad per rad/s).
    """
    ax = policy.state_axes
    ws = ax[0][(ax[0] > 0.15) & (ax[0] <= 2.5)] if pitch_rates is None else np.asarray(pitch_rates, float)
    rates = ax[2]
    ks, r2s = [], []
    for w in ws:
        pts = np.stack([np.full(rates.size, w), np.zeros(rates.size), rates], axis=-1)
        y = policy.lookup(pts)["step_roll"]
        coef, r2 = _linear_fit(np.column_stack([rates, np.ones(rates.size)]), y)
        ks.append(float(coef[0]))
        r2s.append(r2)
    return {"pitch_rate": [float(w) for w in ws], "k_rate": ks, "r2": r2s}


def alpha_check(p: RollParams = RollParams(), roll0: float = 0.05, horizon: float = 3.0) -> dict:
    """Which alpha gives the no-effort direction: start upright in pitch at (roll0, -alpha roll0).

    Integrates the stance dynamics (pitch held at TOP with zero pitch rate and
    torque) for each candidate alpha and reports the smallest |roll| reached
    and the final |roll|: the right alpha returns to vertical (roll -> 0).
    Also the eigenvalues of the linearised roll dynamics.
    """
    k = p.mass * p.gravity * p.leg_length / p.inertia
    out = {"linearised_eigenvalues": [-np.sqrt(k), np.sqrt(k)], "candidates": {}}
    for name, a in (("m*l*g/I (as printed)", k), ("sqrt(m*l*g/I)", np.sqrt(k))):
        th, ph, om, rh = (np.zeros(1), np.array([roll0]), np.zeros(1), np.array([-a * roll0]))
        ath, aph = roll._accel(np.sin(th), np.cos(th), np.sin(ph), np.cos(ph), om, rh, 0.0, p)
        n = int(horizon / p.dt)
        mn, t_min = abs(roll0), 0.0
        for i in range(n):
            th, ph, om, rh, ath, aph = roll._rk4(th, ph, om, rh, ath, aph, 0.0, p.dt, p)
            if abs(ph[0]) < mn:
                mn, t_min = abs(ph[0]), (i + 1) * p.dt
            if abs(ph[0]) > 1.0:
                break
        out["candidates"][name] = {"alpha": float(a), "min_abs_roll": float(mn), "t_min": t_min,
                                   "final_roll": float(ph[0]), "crossed_vertical": bool(np.sign(ph[0]) != np.sign(roll0))}
    return out


def fig7_policy(library, pitch_rate: float = FIG7_PITCH_RATE):
    """The library policy whose equilibrium TOP pitch rate is closest to ``pitch_rate``."""
    return min(library.policies, key=lambda p: abs(p.equilibrium["top_pitch_rate"] - pitch_rate))


# --- figures -------------------------------------------------------------------

def _placement_contours(x, y, z, xlabel, title):
    """Contours of the step roll z (len(x), len(y)) over x and the roll rate y."""
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    cs = ax.contour(x, y, z.T, levels=np.arange(-0.5, 0.51, 0.05), cmap="coolwarm")
    ax.clabel(cs, fmt="%.2f", fontsize=7)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("roll velocity (rad/s)")
    ax.set_title(title)
    return fig, ax


def fig7(policy, path, pitch_rate: float = FIG7_PITCH_RATE, params: RollParams = RollParams()):
    rolls, rates, z = slice_at_pitch_rate(policy, pitch_rate)
    fig, ax = _placement_contours(
        rolls, rates, z, "roll (rad, + hip right of the stance foot)",
        f"Fig. 7: lateral foot placement (rad, + right) at pitch velocity {pitch_rate} rad/s\n"
        f"policy v = {policy.v} m/s")
    a = params.alpha
    x = np.linspace(-params.max_roll, params.max_roll, 50)
    for alpha, style, lw, label in (
            (a, "k-", 2, f"alpha direction (1, -alpha), alpha = sqrt(mgl/I) = {a:.2f}"),
            (a * a, "k:", 1, f"alpha = mgl/I = {a * a:.2f} (as printed)")):
        m = np.abs(-alpha * x) <= params.max_roll_rate
        ax.plot(x[m], -alpha * x[m], style, lw=lw, label=label)
    ax.set_xlim(rolls[0], rolls[-1])
    ax.set_ylim(rates[0], rates[-1])
    ax.legend(loc="lower left", fontsize=7)
    return save_figure(fig, path, 110)


def fig8(policy, path):
    ax_ = policy.state_axes
    ws = np.linspace(ax_[0][0], ax_[0][-1], 61)
    rates = np.linspace(ax_[2][0], ax_[2][-1], 41)
    W, RR = np.meshgrid(ws, rates, indexing="ij")
    pts = np.stack([W.ravel(), np.zeros(W.size), RR.ravel()], axis=-1)
    z = policy.lookup(pts)["step_roll"].reshape(W.shape)
    fig, ax = _placement_contours(ws, rates, z, "pitch velocity at TOP (rad/s)",
                                  f"Fig. 8: lateral foot placement (rad, + right) at roll = 0\n"
                                  f"policy v = {policy.v} m/s")
    ax.axvline(1.0, color="0.6", lw=0.8)
    return save_figure(fig, path, 110)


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
    return save_figure(fig, path, 110)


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
    axes[0][0].set_ylabel("initial roll velocity (rad/s)")
    axes[0][0].legend(fontsize=7, loc="lower left")
    fig.suptitle(f"Closed loop from roll perturbations, policy v = {rec['policy_v']} m/s "
                 f"(equilibrium {rec['equilibrium_pitch_rate']:.2f} rad/s), 30 steps", fontsize=10)
    return save_figure(fig, path, 110)


def roll_figures(library, recovery, out_dir) -> list:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    pol = fig7_policy(library)
    files = [fig7(pol, out / "fig7_roll_slice.png"), fig8(pol, out / "fig8_roll_slice.png"),
             fig8_gain(library, out / "fig8_roll_gain.png")]
    if recovery is not None:
        files.append(fig7_recovery(recovery, out / "fig7_roll_recovery.png"))
    return files


# --- walker_dp plot / claims -----------------------------------------------------

def claims(lib, recovery=None) -> dict:
    """The paper's Section IV claims, measured on the library (and the recovery set when given)."""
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
    def final_range(r):
        return [float(np.nanmin(r["final_pitch_rate"])), float(np.nanmax(r["final_pitch_rate"]))]
    if recovery is not None:
        rec = recovery["recovered"]
        out["recovery"] = {"policy_v": recovery["policy_v"], "pitch_rate": recovery["pitch_rate"],
                           "recovered": int(rec.sum()), "of": int(rec.size),
                           "rolls": recovery["rolls"].tolist(), "roll_rates": recovery["roll_rates"].tolist(),
                           "map": rec.astype(int).tolist(),
                           "final_pitch_rate_range": final_range(recovery),
                           "equilibrium_pitch_rate": recovery["equilibrium_pitch_rate"],
                           "other_initial_pitch_rates": [
                               {"pitch_rate": o["pitch_rate"], "recovered": int(o["recovered"].sum()),
                                "of": int(o["recovered"].size), "map": o["recovered"].astype(int).tolist(),
                                "final_pitch_rate_range": final_range(o)}
                               for o in recovery.get("others", [])]}
    return out


def recovery(lib, n: int = 11, n_steps: int = 30, other_pitch_rates=(0.0, 0.5, 1.5), n_other: int = 7) -> dict:
    """Recovery set of the Fig. 7 policy from (roll, roll rate) over the whole state box.

    At the policy's equilibrium pitch rate on an ``n`` x ``n`` grid (drawn as a
    figure), and at each of ``other_pitch_rates`` on ``n_other`` x ``n_other``
    (stored under ``"others"``).
    """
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


def figures_and_claims(out_dir, policies=None) -> dict:
    """Figs. 7 and 8 (+ gain and recovery plots) as PNG in ``out_dir``; returns files and claims."""
    lib = load_library("roll", policies)
    rec = recovery(lib)
    files = roll_figures(lib, rec, out_dir)
    return {"files": [str(f) for f in files], "claims": claims(lib, rec)}


def plot(args) -> int:
    """``walker_dp plot --model roll``: the figures, then the claims as JSON."""
    res = figures_and_claims(args.out, args.policies)
    print(json.dumps(res["claims"], indent=2, default=float))
    for f in res["files"]:
        print(f"wrote {f}")
    return 0


def claims_command(args) -> int:
    """``walker_dp claims --model roll [--no-recovery]``: the Section IV claims only (JSON)."""
    lib = load_library("roll", args.policies)
    print(json.dumps(claims(lib, None if args.no_recovery else recovery(lib)), indent=1, default=float))
    return 0
