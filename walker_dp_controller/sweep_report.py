"""``walker_dp sweep-report DIR``: figures and a markdown summary of a finished sweep.

Reads ``DIR/results.csv`` and ``DIR/spec.json`` (written by
:func:`walker_dp_controller.sweep.run_sweep`) and writes

* ``sweep_fronts.png``: the trade-offs between the three objectives, each
  cell a point: speed range (m/s, larger is better), steps to settle summed
  over the schedule (fewer is better) and effort, the ankle work per metre
  over the schedule (J/m, less is better).  Non-dominated cells are ringed,
  the paper's weights are a red star.
* ``sweep_maps.png``: the metrics over the first two swept axes (other axes
  at the paper's value where swept, else their first value).
* ``sweep_speeds.png``: steady forward speed against design v for the cells
  at the paper's model parameters (all cells if the paper's are not swept).
* a markdown summary (``report.md``) saying where the paper's cell sits.

The same report serves every walker: its tables and maps add the walker's own
cell columns (:attr:`walker_dp_controller.sweep.SweepModel.report_columns`:
the torso walker's largest torso target, the roll walker's largest roll
eigenvalue, and the policies that end on a cycle).

A cell is *feasible* when none of its policies falls walking from standing
and the schedule run does not fall; only feasible cells enter the front.  A
schedule segment that never settles (within 0.03 rad/s of the equilibrium,
e.g. a small limit cycle) counts as its step count + 1 in the settle total.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .sweep import RESULTS_NAME, SPEC_NAME, SweepError, get_model, read_results

OBJECTIVES = (("speed_range", "speed range (m/s)", +1),
              ("settle_steps_penalised", "steps to settle, schedule total", -1),
              ("schedule_energy_per_metre", "effort: ankle work per metre (J/m)", -1))


def _f(x):
    return float(x) if x not in ("", None) else float("nan")


#: the per-velocity columns a cell keeps, as lists over its velocities, and how each is read
PER_V = {"v": float, "forward_speed": _f, "energy_per_metre": _f, "fell_from_standing": lambda x: int(x or 0)}


def load_cells(directory):
    """(spec, cells): one dict per cell with its settings, cell metrics and per-v arrays."""
    d = Path(directory)
    spec_path, res_path = d / SPEC_NAME, d / RESULTS_NAME
    if not spec_path.is_file() or not res_path.is_file():
        raise SweepError(f"{d} is not a sweep directory (needs {SPEC_NAME} and {RESULTS_NAME}); "
                         f"run `walker_dp sweep --spec SPEC.yaml --out {d}` first")
    spec = json.loads(spec_path.read_text())
    model = get_model(spec["model"])
    rows = read_results(res_path)
    if not rows:
        raise SweepError(f"{res_path} has no rows yet; let the sweep finish (or resume it) first")
    metric_names = spec.get("metrics", list(model.default_metrics))
    cell_cols = [c for n in metric_names for c in model.metric(n).cell_columns]
    needed = ["cell_id", "cell_index", *PER_V, *model.settings, *cell_cols]
    lacking = [c for c in needed if c not in rows[0]]
    if lacking:
        raise SweepError(f"{res_path} lacks the column(s) {', '.join(lacking)} (written by another build "
                         f"or with other metrics); rerun the sweep into a new --out directory")
    cells = {}
    for r in rows:
        c = cells.setdefault(r["cell_id"], {
            "cell_id": r["cell_id"], "cell_index": int(r["cell_index"]),
            **{s: _f(r[s]) for s in model.settings}, **{k: _f(r[k]) for k in cell_cols},
            **{k: [] for k in PER_V}})
        for k, read in PER_V.items():
            c[k].append(read(r[k]))
    out = sorted(cells.values(), key=lambda c: c["cell_index"])
    n_expected = math.prod(len(vals) for vals in spec["axes"].values())
    spec["_complete"] = len(out) == n_expected
    spec["_n_expected"] = n_expected
    return spec, out


def feasible(c) -> bool:
    """No policy falls from standing and the schedule run does not fall."""
    return c["falls"] == 0 and all(math.isfinite(c[k]) for k, _, _ in OBJECTIVES)


def dominates(a, b, objectives=OBJECTIVES) -> bool:
    """a is no worse than b in every objective and better in one."""
    better = False
    for k, _, sign in objectives:
        da, db = sign * a[k], sign * b[k]
        if da < db - 1e-12:
            return False
        if da > db + 1e-12:
            better = True
    return better


def pareto(cells) -> list:
    ok = [c for c in cells if feasible(c)]
    return [c for c in ok if not any(dominates(o, c) for o in ok if o is not c)]


def paper_cells(spec, cells) -> list:
    """Cells whose weights and model parameters are the paper's (the model's defaults)."""
    model = get_model(spec["model"])
    defaults = model.defaults()
    keys = [s.name for s in model.settings.values() if s.group in ("weights", "params")]
    return [c for c in cells if all(abs(c[k] - float(defaults[k])) <= 1e-12 * max(1.0, abs(defaults[k]))
                                    for k in keys)]


def peers(spec, cells, ref) -> list:
    """Feasible cells with the same model parameters and grid as ``ref``: only the weights differ."""
    model = get_model(spec["model"])
    keys = [s.name for s in model.settings.values() if s.group != "weights"]
    return [c for c in cells if feasible(c) and all(c[k] == ref[k] for k in keys)]


def _label(spec, c) -> str:
    return ", ".join(f"{k}={c[k]:g}" for k in spec["axes"])


def fig_fronts(spec, cells, path):
    import matplotlib.pyplot as plt
    front = pareto(cells)
    paper = {c["cell_id"] for c in paper_cells(spec, cells)}
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.8), layout="constrained")
    model = get_model(spec["model"])
    names = list(spec["axes"])
    param_axes = [n for n in names if model.settings[n].group != "weights" and len(spec["axes"][n]) > 1]
    colour_key = (param_axes or names or [None])[0]
    ok = [c for c in cells if feasible(c)]
    pp_cells = [c for c in ok if c["cell_id"] in paper]
    base = peers(spec, cells, pp_cells[0]) if pp_cells else ok
    cvals = np.array([c[colour_key] for c in ok]) if colour_key else np.zeros(len(ok))
    use_log = colour_key and np.all(cvals > 0) and cvals.max() / max(cvals.min(), 1e-300) > 8
    cnorm = np.log10(cvals) if use_log else cvals
    for ax, (i, j) in zip(axes, [(0, 2), (0, 1), (1, 2)]):
        ki, li, _ = OBJECTIVES[i]
        kj, lj, _ = OBJECTIVES[j]
        sc = ax.scatter([c[ki] for c in ok], [c[kj] for c in ok], c=cnorm, cmap="viridis", s=36, zorder=2)
        # the front of this pair of objectives alone (at the paper's model parameters), dashed
        two = sorted((c for c in base if not any(dominates(o, c, (OBJECTIVES[i], OBJECTIVES[j])) for o in base)),
                     key=lambda c: c[ki])
        if len(two) > 1:
            ax.step([c[ki] for c in two], [c[kj] for c in two], where="post", ls="--", color="0.4", lw=1,
                    zorder=1, label="front of this pair" + (" at the paper's model parameters"
                                                           if pp_cells and param_axes else ""))
        ax.scatter([c[ki] for c in front], [c[kj] for c in front], s=110, facecolors="none",
                   edgecolors="k", linewidths=1.2, zorder=3, label="non-dominated (3 objectives)")
        ax.scatter([c[ki] for c in pp_cells], [c[kj] for c in pp_cells], marker="*", s=320, c="red",
                   edgecolors="k", zorder=4, label="paper's weights")
        ax.set_xlabel(li)
        ax.set_ylabel(lj)
        ax.grid(alpha=0.3)
    n_bad = len(cells) - len(ok)
    axes[0].legend(loc="best", fontsize=8, title=f"{n_bad} infeasible cells not shown" if n_bad else None,
                   title_fontsize=8)
    if colour_key:
        cb = fig.colorbar(sc, ax=axes, shrink=0.9, pad=0.01)
        cb.set_label(f"log10 {colour_key}" if use_log else colour_key)
    fig.suptitle(f"{spec['model']} sweep, {len(cells)} cells: a wider speed range is better, "
                 f"fewer settle steps and less ankle work per metre are better")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _slice_axes(spec, cells):
    """(x axis, y axis, row axis or None, the other axes' values, cells on that slice).

    x and y are the first two multi-valued axes, rows the third (if any);
    every other axis is held at the paper's value where swept, else its first.
    """
    defaults = get_model(spec["model"]).defaults()
    multi = [k for k, v in spec["axes"].items() if len(v) > 1]
    if not multi:
        return None
    kx, ky, kr = (multi + [None, None])[:3]
    others = {k: float(defaults[k]) if float(defaults[k]) in vals else vals[0]
              for k, vals in spec["axes"].items() if k not in (kx, ky, kr)}
    sl = [c for c in cells if all(c[k] == v for k, v in others.items())]
    return kx, ky, kr, others, sl


MAP_METRICS = (("speed_range", "speed range (m/s)"), ("settle_steps_penalised", "settle steps (schedule total)"),
               ("schedule_energy_per_metre", "ankle work per metre (J/m)"), ("falls", "falls"))


def fig_maps(spec, cells, path):
    import matplotlib.pyplot as plt
    got = _slice_axes(spec, cells)
    if got is None:
        return None
    kx, ky, kr, others, sl = got
    xs = spec["axes"][kx]
    ys = spec["axes"][ky] if ky else [0.0]
    rs = spec["axes"][kr] if kr else [None]
    paper = {c["cell_id"] for c in paper_cells(spec, cells)}
    no_falls = all(c["falls"] == 0 for c in sl)
    metrics = [m for m in MAP_METRICS + _walker_columns(spec) if not (no_falls and m[0] == "falls")]
    nr, nc = len(rs), len(metrics)
    fig, axes = plt.subplots(nr, nc, figsize=(4.3 * nc, 3.6 * nr), layout="constrained", squeeze=False)
    for col, (k, title) in enumerate(metrics):
        vals = [c[k] for c in sl if math.isfinite(c[k])]
        vmin, vmax = (min(vals), max(vals)) if vals else (0.0, 1.0)
        if k == "falls":
            vmin, vmax = 0.0, max(1.0, vmax)
        for row, rv in enumerate(rs):
            ax = axes[row, col]
            grid = np.full((len(ys), len(xs)), np.nan)
            unsettled = np.zeros((len(ys), len(xs)), dtype=bool)
            for c in sl:
                if not kr or c[kr] == rv:
                    at = ys.index(c[ky]) if ky else 0, xs.index(c[kx])
                    grid[at], unsettled[at] = c[k], c["unsettled_segments"] > 0
            im = ax.imshow(grid, origin="lower", aspect="auto", cmap="magma" if k == "falls" else "viridis",
                           vmin=vmin, vmax=vmax)
            for (i, j), val in np.ndenumerate(grid):
                txt = f"{val:.3g}" if math.isfinite(val) else "-"
                if k == "settle_steps_penalised" and unsettled[i, j]:
                    txt += "+"
                light = math.isfinite(val) and (val - vmin) > 0.65 * (vmax - vmin)
                ax.text(j, i, txt, ha="center", va="center", fontsize=6.5, color="k" if light else "w")
            for c in sl:
                if c["cell_id"] in paper and (not kr or c[kr] == rv):
                    ax.add_patch(plt.Rectangle((xs.index(c[kx]) - 0.5, (ys.index(c[ky]) if ky else 0) - 0.5),
                                               1, 1, fill=False, ec="red", lw=2.5))
            ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs], fontsize=8)
            ax.set_yticks(range(len(ys)), [f"{y:g}" for y in ys] if ky else [""], fontsize=8)
            ax.set_xlabel(kx, fontsize=9)
            if ky:
                ax.set_ylabel(ky, fontsize=9)
            ax.set_title(title + (f", {kr} = {rv:g}" if kr else ""), fontsize=9)
        fig.colorbar(im, ax=list(axes[:, col]), shrink=0.6, aspect=30)
    where = ", ".join(f"{k}={v:g}" for k, v in others.items())
    fig.suptitle(f"metrics over {kx}{' x ' + ky if ky else ''}{' (rows: ' + kr + ')' if kr else ''}"
                 f"{' at ' + where if where else ''}; red box: the paper's weights; "
                 f"'+': a segment never settled" + ("; no cell fell" if no_falls else ""), fontsize=11)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def fig_speeds(spec, cells, path):
    """Steady speed vs design v for the cells at the paper's model parameters (all cells if absent),
    coloured by the swept weight that moves the top speed most."""
    import matplotlib.pyplot as plt
    from matplotlib import cm, colors
    model = get_model(spec["model"])
    paper = paper_cells(spec, cells)
    shown = peers(spec, cells, paper[0]) if paper else [c for c in cells if feasible(c)]
    weight_axes = [k for k, v in spec["axes"].items() if model.settings[k].group == "weights" and len(v) > 1]
    key = None
    if weight_axes:
        def spread(k):
            means = [np.mean([c["speed_max"] for c in shown if c[k] == v] or [np.nan]) for v in spec["axes"][k]]
            return np.nanmax(means) - np.nanmin(means)
        key = max(weight_axes, key=spread)
    fig, ax = plt.subplots(figsize=(7, 4.6), layout="constrained")
    if key:
        vals = np.array(spec["axes"][key], dtype=float)
        logc = np.all(vals > 0) and vals.max() / vals.min() > 8
        norm = colors.LogNorm(vals.min(), vals.max()) if logc else colors.Normalize(vals.min(), vals.max())
        cmap = plt.get_cmap("viridis")
    for c in shown:
        if paper and c["cell_id"] == paper[0]["cell_id"]:
            continue
        ax.plot(c["v"], c["forward_speed"], "-", lw=1, alpha=0.8,
                color=cmap(norm(c[key])) if key else "0.6")
    if paper:
        ax.plot(paper[0]["v"], paper[0]["forward_speed"], "o-", color="red", lw=2.2, zorder=3,
                label="paper's weights")
        ax.legend(fontsize=8, loc="upper left")
    if key:
        fig.colorbar(cm.ScalarMappable(norm=norm, cmap=cmap), ax=ax, label=f"{key} weight")
    ax.set_xlabel("design velocity v in the cost (m/s)")
    ax.set_ylabel("steady forward speed reached (m/s)")
    ax.grid(alpha=0.3)
    where = "at the paper's model parameters, " if paper else ""
    ax.set_title(f"steady speed of each cell's policies ({where}{len(shown)} cells)", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _walker_columns(spec) -> tuple:
    """The walker's own cell columns ((column, header), :attr:`SweepModel.report_columns`) this sweep has."""
    model = get_model(spec["model"])
    have = {c for n in spec.get("metrics", model.default_metrics) for c in model.metric(n).cell_columns}
    return tuple((k, h) for k, h in model.report_columns if k in have)


def _table_head(spec) -> list:
    extra = _walker_columns(spec)
    return ["| cell | steady speeds (m/s) | speed range (m/s) | settle steps | effort (J/m) | falls |"
            + "".join(f" {h} |" for _, h in extra),
            "|---|---:|---:|---:|---:|---:|" + "---:|" * len(extra)]


def _cell_row(spec, c, tag=""):
    st = f"{c['settle_steps_penalised']:.0f}"
    if c["unsettled_segments"] > 0:
        st = f">= {st} ({c['unsettled_segments']:.0f} unsettled)"
    extra = "".join(f" {c[k]:.3g} |" for k, _ in _walker_columns(spec))
    return (f"| {_label(spec, c)}{tag} | {c['speed_min']:.3f} - {c['speed_max']:.3f} | {c['speed_range']:.3f} | "
            f"{st} | {c['schedule_energy_per_metre']:.3f} | {c['falls']:.0f} |{extra}")


def summary(spec, cells, figures=()) -> str:
    """The markdown summary: what was swept, the front, and where the paper's weights sit."""
    front = pareto(cells)
    paper = paper_cells(spec, cells)
    ok = [c for c in cells if feasible(c)]
    lines = [f"# Sweep summary: {spec['model']} walker", ""]
    axes_txt = "; ".join(f"`{k}` in {{{', '.join(f'{v:g}' for v in vals)}}}" for k, vals in spec["axes"].items())
    fixed_txt = ", ".join(f"`{k}` = {v:g}" for k, v in spec["fixed"].items()) or "none"
    lines += [f"- cells: {len(cells)}" + ("" if spec.get("_complete", True)
                                          else f" of {spec['_n_expected']} (the sweep is not finished)"),
              f"- axes: {axes_txt}",
              f"- fixed: {fixed_txt} (everything else at the paper's value)",
              f"- velocities v solved per cell (m/s): {', '.join(f'{v:g}' for v in spec['velocities'])}",
              f"- settle schedule: v = {', '.join(f'{v:g}' for v in spec['schedule']['velocities'])}, "
              f"{spec['schedule']['hold']:g} s each, from standing",
              f"- feasible cells (no fall): {len(ok)} of {len(cells)}", ""]
    lines += ["Objectives: speed range = fastest minus slowest steady forward speed of the cell's "
              "policies (m/s, more is better); settle = steps to settle summed over the schedule's "
              "segments, a segment that never settles within 0.03 rad/s counting as its step count + 1 (fewer is better); effort = ankle work per metre walked over the schedule, "
              "sum |tau * dtheta| / distance with dtheta the stance-leg rotation over each step "
              "(J/m, less is better).", ""]
    head = _table_head(spec)
    if paper:
        p = paper[0]
        lines += ["## The paper's weights", "", *head, _cell_row(spec, p, " (paper)"), ""]
        if not feasible(p):
            lines.append("The paper's cell is infeasible here (a policy or the schedule run falls).")
        else:
            same = peers(spec, cells, p)
            if len(same) < len(ok):
                dom_same = [c for c in same if dominates(c, p)]
                lines.append(f"Among the {len(same)} feasible cells with the paper's model parameters and grid "
                             f"(only the weights differ), the paper's weights are "
                             + ("**on the front**." if not dom_same else
                                f"**dominated** by {len(dom_same)}: "
                                + "; ".join(_label(spec, c) for c in sorted(dom_same, key=lambda c: -c["speed_range"])[:8])
                                + "."))
                lines += ["", "Over all the cells (other model parameters too):", ""]
            dom = [c for c in ok if dominates(c, p)]
            ranks = [f"{label}: {sum(sign * c[k] > sign * p[k] + 1e-12 for c in ok)} of {len(ok)} feasible "
                     "cells do better" for k, label, sign in OBJECTIVES]
            lines.append(("The paper's cell is **on the front** (no feasible cell beats it in all three "
                          "objectives at once)." if not dom else
                          f"The paper's cell is **dominated** by {len(dom)} feasible cell(s) (better or "
                          f"equal in all three objectives, better in one)."))
            lines += ["", *[f"- {r}" for r in ranks], ""]
            if dom:
                lines += ["Cells that dominate it (up to 8, by speed range):", "", *head,
                          *(_cell_row(spec, c) for c in sorted(dom, key=lambda c: -c["speed_range"])[:8]), ""]
    else:
        lines += ["The paper's weights are not among the cells of this sweep.", ""]
    lines += [f"## Non-dominated cells ({len(front)})", "", *head,
              *(_cell_row(spec, c, " (paper)" if c in paper else "")
                for c in sorted(front, key=lambda c: -c["speed_range"])), ""]
    bad = [c for c in cells if not feasible(c)]
    if bad:
        lines += [f"## Infeasible cells ({len(bad)})", "", *head, *(_cell_row(spec, c) for c in bad[:20])]
        if len(bad) > 20:
            lines.append(f"| ... {len(bad) - 20} more |" + " |" * (len(head[1].split("|")) - 3))
        lines.append("")
    if figures:
        lines += ["## Figures", ""] + [f"![{Path(f).stem}]({Path(f).name})" for f in figures] + [""]
    return "\n".join(lines)


def write_report(directory, out_dir=None, md_name="report.md", prefix="sweep_") -> dict:
    """Write the three figures and the summary; returns {"figures": [...], "markdown": path, "text": str}."""
    spec, cells = load_cells(directory)
    out = Path(out_dir) if out_dir else Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    figs = [fig_fronts(spec, cells, out / f"{prefix}fronts.png"),
            fig_maps(spec, cells, out / f"{prefix}maps.png"),
            fig_speeds(spec, cells, out / f"{prefix}speeds.png")]
    figs = [f for f in figs if f is not None]
    text = summary(spec, cells, figs)
    md = out / md_name
    md.write_text(text)
    return {"figures": [str(f) for f in figs], "markdown": str(md), "text": text}
