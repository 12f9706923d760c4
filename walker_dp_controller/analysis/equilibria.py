"""Figures of any walker from its policy library: the policy laws' equilibria against v and the schedule.

:func:`plot` is ``walker_dp plot --model MODEL`` for a walker whose problem
module names this module as its ``ANALYSIS``:
nothing here is written for one walker.  It draws

* ``<policy_dir>_equilibria.png`` (:func:`fig_equilibria`): each policy's
  equilibrium TOP pitch rate, step angle and ankle torque against its design
  velocity v, beside the paper's planar TOP rates (Section III); a benchmark's
  ``--figure`` draws it for several parameter sets with the same function;
* ``<policy_dir>_schedule.png``: the closed loop on the walker's 1 ms
  simulator over the velocity schedule (Fig. 6's by default), as the planar
  walker's Fig. 6 (:func:`.planar.fig_schedule`), and its settle table.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from walker_sim import walkers  # noqa: E402
from ..cli_support import CliError, load_library  # noqa: E402
from ..closed_loop import format_settle_table, run_schedule, settle_table  # noqa: E402
from ..problems.base import PAPER_VELOCITIES  # noqa: E402
from ..problems.planar import PAPER_PLANAR_EQUILIBRIA  # noqa: E402
from .planar import fig_schedule, save_figure  # noqa: E402

PANELS = (("top_pitch_rate", "equilibrium TOP pitch rate (rad/s)"), ("step_angle", "equilibrium step angle (rad)"),
          ("ankle_torque", "equilibrium ankle torque (N m)"))


def fig_equilibria(sets, path, dpi: int = 110):
    """The equilibria of one or more libraries against v: ``sets`` [(label, {v: equilibrium dict})].

    Three panels (TOP pitch rate, step angle, ankle torque), one line per
    set, the paper's planar TOP rates as black dots on the first.
    """
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8))
    ax[0].plot(PAPER_VELOCITIES, PAPER_PLANAR_EQUILIBRIA, "k.", label="paper (massless legs)")
    for label, eq in sets:
        vs = sorted(eq)
        for a, (key, _) in zip(ax, PANELS):
            a.plot(vs, [eq[v][key] for v in vs], "-o", ms=3, label=label)
    for a, (_, ylabel) in zip(ax, PANELS):
        a.set_xlabel("design velocity v (m/s)")
        a.set_ylabel(ylabel)
    ax[0].legend(fontsize=8)
    return save_figure(fig, path, dpi)


def plot(args) -> int:
    """``walker_dp plot --model MODEL``: the equilibria figure, the schedule figure and its settle table."""
    walker = walkers.get(args.model)
    lib = load_library(args.model, args.policies)
    try:
        run = run_schedule(lib, args.schedule, args.hold, initial_pitch_rate=args.initial_pitch_rate)
    except KeyError as e:
        raise CliError(f"{e.args[0]}; the schedule names policies by their design v") from None
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = walker.policy_dir
    written = [fig_equilibria([(args.model, {p.v: p.equilibrium for p in lib.policies})],
                              out / f"{stem}_equilibria.png"),
               fig_schedule(run, out / f"{stem}_schedule.png",
                            title=f"velocity switching, {walker.summary}")]
    table = format_settle_table(settle_table(run))
    (out / f"{stem}_settle_table.md").write_text(table + "\n")
    print(table)
    for w in written:
        print(f"wrote {w}")
    return 0
