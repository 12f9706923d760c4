"""Grid convergence of the policy libraries: every axis refined K times, the largest equilibrium shift.

For each walker and each state or action axis of its step-map contract this
re-solves the whole library with ``walker_dp solve --model M --refine AXIS=K``
(everything else as the reference grid), reads its equilibria with ``walker_dp
equilibria --json`` and compares them, velocity by velocity, with the
reference library's (default: the shipped ``policies/<walker>``; ``--ref-refine``
re-solves a reference with some axes already refined, to test a candidate
grid).  The shift reported per axis is the largest over the library's design
velocities of

* the equilibrium TOP pitch rate (rad/s), every walker;
* the equilibrium torso target ``torso_angle`` (rad), torso walkers;
* the equilibrium step roll (rad), roll walker;

with the velocity where it occurs.  The torso and torso-vertical libraries
solve together from one table (``--vertical-out``), as the shipped ones; the
vertical set has no torso_target axis (its target is held at 0).

Results go to ``--out`` (default ``out/convergence``): one solved library per
(walker, axis) and ``convergence.json`` / ``convergence.md``.  A cell whose
library exists is not solved again (rerun to resume; ``--force`` redoes).

    python benchmarks/convergence.py --walkers planar torso roll [--k 2] [--axes step_angle ...]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from walker_sim import walkers
from walker_dp_controller.problems import module_of

REPO = Path(__file__).resolve().parents[1]
#: the equilibrium keys compared per walker (besides top_pitch_rate), with their units
EXTRA_KEYS = {"torso": ("torso_angle",), "torso-vertical": (), "roll": ("step_roll",), "planar": (),
              "leg_mass": ()}


def walker_dp(*args, nice: int = 10) -> str:
    cmd = ["nice", "-n", str(nice), sys.executable, "-m", "walker_dp_controller.cli", *args]
    out = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} failed ({out.returncode}):\n{out.stderr[-2000:]}")
    return out.stdout


def equilibria(model: str, policies: Path) -> list:
    return json.loads(walker_dp("equilibria", "--model", model, "--policies", str(policies), "--json", nice=0))


def shifts(ref: list, new: list, keys) -> dict:
    """Largest |new - ref| per key over the velocities both have, and where: {key: (shift, v)}."""
    by_v = {round(r["v"], 6): r for r in ref}
    out = {}
    for key in keys:
        best = (0.0, None)
        for r in new:
            a = by_v.get(round(r["v"], 6))
            if a is None:
                continue
            d = abs(float(r[key]) - float(a[key]))
            if d > best[0] or best[1] is None:
                best = (d, r["v"])
        out[key] = best
    return out


def solve(model: str, refinements, out: Path, vertical_out: Path | None, velocities=None) -> float:
    """``walker_dp solve`` with ``--refine`` entries; returns wall seconds (0 when the library exists)."""
    if (out / "index.json").exists() and (vertical_out is None or (vertical_out / "index.json").exists()):
        return 0.0
    args = ["solve", "--model", model, "--out", str(out), "--quiet"]
    for name, k in refinements:
        args += ["--refine", f"{name}={k}"]
    if vertical_out is not None:
        args += ["--vertical-out", str(vertical_out)]
    if velocities:
        args += ["--velocities", ",".join(str(v) for v in velocities)]
    t = time.perf_counter()
    walker_dp(*args)
    return time.perf_counter() - t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--walkers", nargs="+", default=["planar", "torso", "roll"],
                    help="registry names (torso solves torso-vertical with it)")
    ap.add_argument("--axes", nargs="+", help="only these axes (default: every axis of each walker)")
    ap.add_argument("--k", type=int, default=2, help="refinement factor (default 2)")
    ap.add_argument("--ref-refine", nargs="*", default=[], metavar="AXIS=K",
                    help="the reference grid: the shipped grid with these refinements (solved, not shipped)")
    ap.add_argument("--out", default="out/convergence")
    ap.add_argument("--velocities", help="comma-separated subset of the design velocities (default: all)")
    ap.add_argument("--force", action="store_true", help="re-solve cells that exist")
    args = ap.parse_args(argv)
    vs = [float(x) for x in args.velocities.split(",")] if args.velocities else None
    ref_refs = [(a.partition("=")[0], int(a.partition("=")[2])) for a in args.ref_refine]
    tag = "_".join(f"{n}{k}" for n, k in ref_refs) or "shipped"
    root = REPO / args.out / tag
    root.mkdir(parents=True, exist_ok=True)
    report_path = root / "convergence.json"
    report = json.loads(report_path.read_text()) if report_path.exists() and not args.force else {}
    for model in args.walkers:
        w = walkers.get(model)
        pair = model == "torso"
        names = (model, "torso-vertical") if pair else (model,)
        # the reference libraries
        if ref_refs:
            ref_dirs = [root / n / "reference" for n in names]
            t = solve(model, ref_refs, ref_dirs[0], ref_dirs[1] if pair else None, vs)
            if t:
                print(f"{model} reference: {t:.1f} s", flush=True)
        else:
            ref_dirs = [REPO / "policies" / walkers.get(n).policy_dir for n in names]
        refs = [equilibria(n, d) for n, d in zip(names, ref_dirs)]
        problem = module_of(model).problem(model)
        for axis in (args.axes or problem.refinable_axes()):
            if axis not in problem.refinable_axes():
                continue
            dirs = [root / n / f"{axis}_x{args.k}" for n in names]
            if args.force:
                for d in dirs:
                    (d / "index.json").unlink(missing_ok=True)
            t = solve(model, ref_refs + [(axis, args.k)], dirs[0], dirs[1] if pair else None, vs)
            for n, d, ref in zip(names, dirs, refs):
                keys = ("top_pitch_rate",) + EXTRA_KEYS.get(n, ())
                rows = equilibria(n, d)
                cell = {"shift": {k: list(s) for k, s in shifts(ref, rows, keys).items()},
                        "per_v": {str(r["v"]): {k: float(r[k]) - float(next(a[k] for a in ref if abs(a["v"] - r["v"]) < 1e-9))
                                                for k in keys} for r in rows},
                        "refined": rows, "seconds": round(t, 1)}
                if not t and axis in report.get(n, {}):
                    cell["seconds"] = report[n][axis]["seconds"]
                if n == "torso-vertical" and axis == "torso_target":
                    cell["note"] = "not an action of the vertical set"
                report.setdefault(n, {})[axis] = cell
                s = cell["shift"]
                print(f"{n:15s} {axis:13s} x{args.k}: " + ", ".join(f"{k} {v[0]:.4f} (v={v[1]})" for k, v in s.items())
                      + (f"  [{t:.0f} s]" if t else ""), flush=True)
            on_disk = json.loads(report_path.read_text()) if report_path.exists() else {}
            for n_, cells in report.items():          # keep what another run wrote meanwhile
                on_disk.setdefault(n_, {}).update(cells)
            report = on_disk
            report_path.write_text(json.dumps(report, indent=1))
        del w
    (root / "convergence.md").write_text(markdown(report, args.k))
    print(markdown(report, args.k))
    return 0


HEADS = {"top_pitch_rate": "TOP rate shift (rad/s)", "torso_angle": "torso target shift (rad)",
         "step_roll": "step roll shift (rad)"}


def table(cells: dict, k: int) -> str:
    """The markdown table of one walker's cells: per axis the largest shift of each key and where (bold > 0.02)."""
    keys = list(next(iter(cells.values()))["shift"])
    lines = [f"| axis refined {k}x | " + " | ".join(HEADS[key] for key in keys) + " | solve (s, wall) |",
             "|---|" + "---:|" * (len(keys) + 1)]
    for axis, cell in cells.items():
        vals = []
        for key in keys:
            d, v = cell["shift"][key]
            txt = f"{d:.3f} (v = {v:g})" if cell.get("note") is None else f"0 ({cell['note']})"
            vals.append(f"**{txt}**" if d > 0.02 else txt)
        secs = f"{cell['seconds']:.0f}" if cell["seconds"] else "n/a"
        lines.append(f"| {axis} | " + " | ".join(vals) + f" | {secs} |")
    return "\n".join(lines)


def markdown(report: dict, k: int) -> str:
    return "\n\n".join(f"### {n}\n\n{table(cells, k)}" for n, cells in report.items()) + "\n"


if __name__ == "__main__":
    sys.exit(main())
